//! Glycaemic metrics of a glucose trace (2019 international consensus; SPEC §3): TIR,
//! TBR, TAR, mean, SD, CoV, GMI, LBGI/HBGI (Kovatchev) and the Magni risk. A trace in
//! mg/dL comes in; a serialisable summary goes out.

use serde::Serialize;

use crate::risk::{kovatchev_f, magni_risk};

/// The metrics of one trace; percentages are of the readings given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GlycemicMetrics {
    /// Number of readings.
    pub n: usize,
    /// Time in range, 70–180 mg/dL inclusive, %.
    pub tir_70_180_pct: f64,
    /// Time below 70 mg/dL, %.
    pub tbr_below_70_pct: f64,
    /// Time below 54 mg/dL, %.
    pub tbr_below_54_pct: f64,
    /// Time above 180 mg/dL, %.
    pub tar_above_180_pct: f64,
    /// Time above 250 mg/dL, %.
    pub tar_above_250_pct: f64,
    /// Mean glucose, mg/dL.
    pub mean_mg_dl: f64,
    /// Population standard deviation, mg/dL.
    pub sd_mg_dl: f64,
    /// Coefficient of variation, SD/mean, %.
    pub cov_pct: f64,
    /// Glucose management indicator, 3.31 + 0.02392·mean, %.
    pub gmi_pct: f64,
    /// Low blood glucose index (Kovatchev; mean over all readings).
    pub lbgi: f64,
    /// High blood glucose index (Kovatchev; mean over all readings).
    pub hbgi: f64,
    /// Sum of the Magni risk over the readings.
    pub magni_risk_sum: f64,
    /// Mean Magni risk.
    pub magni_risk_mean: f64,
}

/// Metrics of `glucose_mg_dl`; `None` for an empty trace.
pub fn glycemic_metrics(glucose_mg_dl: &[f64]) -> Option<GlycemicMetrics> {
    let n = glucose_mg_dl.len();
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    let pct = |pred: &dyn Fn(f64) -> bool| 100.0 * glucose_mg_dl.iter().filter(|&&g| pred(g)).count() as f64 / nf;
    let mean = glucose_mg_dl.iter().sum::<f64>() / nf;
    let sd = (glucose_mg_dl.iter().map(|g| (g - mean) * (g - mean)).sum::<f64>() / nf).sqrt();
    let (mut rl, mut rh) = (0.0, 0.0);
    for &g in glucose_mg_dl {
        let f = kovatchev_f(g);
        let r = 10.0 * f * f;
        if f < 0.0 {
            rl += r;
        } else {
            rh += r;
        }
    }
    let magni_sum: f64 = glucose_mg_dl.iter().map(|&g| magni_risk(g)).sum();
    Some(GlycemicMetrics {
        n,
        tir_70_180_pct: pct(&|g| (70.0..=180.0).contains(&g)),
        tbr_below_70_pct: pct(&|g| g < 70.0),
        tbr_below_54_pct: pct(&|g| g < 54.0),
        tar_above_180_pct: pct(&|g| g > 180.0),
        tar_above_250_pct: pct(&|g| g > 250.0),
        mean_mg_dl: mean,
        sd_mg_dl: sd,
        cov_pct: 100.0 * sd / mean,
        gmi_pct: 3.31 + 0.02392 * mean,
        lbgi: rl / nf,
        hbgi: rh / nf,
        magni_risk_sum: magni_sum,
        magni_risk_mean: magni_sum / nf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_trace() {
        // Ten readings, worked out by hand.
        let g = [50.0, 60.0, 70.0, 100.0, 140.0, 180.0, 181.0, 200.0, 260.0, 300.0];
        let m = glycemic_metrics(&g).expect("metrics");
        assert_eq!(m.n, 10);
        assert_eq!(m.tir_70_180_pct, 40.0); // 70, 100, 140, 180
        assert_eq!(m.tbr_below_70_pct, 20.0); // 50, 60
        assert_eq!(m.tbr_below_54_pct, 10.0); // 50
        assert_eq!(m.tar_above_180_pct, 40.0); // 181, 200, 260, 300
        assert_eq!(m.tar_above_250_pct, 20.0); // 260, 300
        assert!((m.mean_mg_dl - 154.1).abs() < 1e-12);
        // Σ(g − 154.1)² = 65,892.9 → population SD = √6,589.29 = 81.1744, CoV 52.6765 %
        assert!((m.sd_mg_dl - 81.174_4).abs() < 1e-3, "{}", m.sd_mg_dl);
        assert!((m.cov_pct - 52.676_5).abs() < 1e-3, "{}", m.cov_pct);
        assert!((m.gmi_pct - (3.31 + 0.02392 * 154.1)).abs() < 1e-12);
        // Kovatchev f(50) = 1.509·((ln 50)^1.084 − 5.381) = −1.50001, r = 22.5004.
        let f50 = kovatchev_f(50.0);
        assert!((f50 + 1.500_01).abs() < 1e-4, "{f50}");
        assert!(m.lbgi > 3.0 && m.hbgi > 3.0);
        assert!((m.magni_risk_mean * 10.0 - m.magni_risk_sum).abs() < 1e-9);
    }

    #[test]
    fn empty_and_constant() {
        assert!(glycemic_metrics(&[]).is_none());
        let m = glycemic_metrics(&[120.0; 5]).expect("m");
        assert_eq!((m.tir_70_180_pct, m.sd_mg_dl, m.cov_pct), (100.0, 0.0, 0.0));
    }
}
