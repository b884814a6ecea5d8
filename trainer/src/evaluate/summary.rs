//! What an evaluation reports: the consensus metrics of an episode (one type, also the
//! per-policy medians), the per-episode result, and the per-policy summary over episodes.

use serde::{Deserialize, Serialize};
use sim_server::metrics::glycemic_metrics;

use crate::evaluate::case::{pool_profiles, CaseMetrics};

/// The consensus glucose metrics and the mean basal of one episode (or, in a
/// [`PolicySummary`], their medians over episodes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// TIR 70–180, %.
    pub tir_pct: f64,
    /// TBR < 70, %.
    pub tbr_pct: f64,
    /// TAR > 180, %.
    pub tar_pct: f64,
    /// CoV, %.
    pub cov_pct: f64,
    /// Mean CGM, mg/dL (the evaluator sees the sensor, not the true BG).
    #[serde(alias = "mean_bg_mg_dl")]
    pub mean_cgm_mg_dl: f64,
    /// Mean basal action, U/min.
    pub mean_basal_u_per_min: f64,
}

impl EpisodeMetrics {
    /// The CSV columns, as evaluation.csv and trials.csv write them.
    pub const CSV_COLUMNS: [&'static str; 6] =
        ["tir_pct", "tbr_pct", "tar_pct", "cov_pct", "mean_cgm_mg_dl", "mean_basal_u_per_min"];

    /// The metrics of an episode's CGM readings and basal actions (`None` without readings).
    pub fn of(cgm_mg_dl: &[f64], basal_u_per_min: &[f64]) -> Option<Self> {
        let m = glycemic_metrics(cgm_mg_dl)?;
        Some(Self {
            tir_pct: m.tir_70_180_pct,
            tbr_pct: m.tbr_below_70_pct,
            tar_pct: m.tar_above_180_pct,
            cov_pct: m.cov_pct,
            mean_cgm_mg_dl: m.mean_mg_dl,
            mean_basal_u_per_min: basal_u_per_min.iter().sum::<f64>() / basal_u_per_min.len().max(1) as f64,
        })
    }

    /// The cells of `CSV_COLUMNS`.
    pub fn csv_cells(&self) -> [String; 6] {
        [
            self.tir_pct.to_string(),
            self.tbr_pct.to_string(),
            self.tar_pct.to_string(),
            self.cov_pct.to_string(),
            self.mean_cgm_mg_dl.to_string(),
            self.mean_basal_u_per_min.to_string(),
        ]
    }

    /// The median of each metric over `items`.
    pub fn median_of<'a>(items: impl Iterator<Item = &'a EpisodeMetrics> + Clone) -> Self {
        let col = |f: fn(&EpisodeMetrics) -> f64| median(&mut items.clone().map(f).collect::<Vec<_>>());
        Self {
            tir_pct: col(|m| m.tir_pct),
            tbr_pct: col(|m| m.tbr_pct),
            tar_pct: col(|m| m.tar_pct),
            cov_pct: col(|m| m.cov_pct),
            mean_cgm_mg_dl: col(|m| m.mean_cgm_mg_dl),
            mean_basal_u_per_min: col(|m| m.mean_basal_u_per_min),
        }
    }
}

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Policy name.
    pub policy: String,
    /// Patient.
    pub patient: String,
    /// Evaluation run seed.
    pub eval_seed: u64,
    /// Episode.
    pub episode: u32,
    /// Steps run.
    pub steps: u32,
    /// Ended early (BG out of bounds).
    pub failed: bool,
    /// The paper's reward.
    pub reward: f64,
    /// Glucose metrics and mean basal.
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
    /// Case-study metrics around meals and compression lows.
    pub case: CaseMetrics,
}

/// One policy's summary over its episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySummary {
    /// Policy.
    pub policy: String,
    /// Episodes.
    pub episodes: usize,
    /// Failed episodes.
    pub failures: usize,
    /// Median reward.
    pub reward_median: f64,
    /// Lowest reward.
    pub reward_min: f64,
    /// Highest reward.
    pub reward_max: f64,
    /// Median of each metric over the episodes.
    #[serde(flatten)]
    pub metrics: EpisodeMetrics,
    /// Medians over the episodes that have the events (counts: totals).
    #[serde(flatten)]
    pub case: CaseMetrics,
}

/// Median of `v` (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Summaries per policy, in first-seen order.
pub fn summarize(results: &[EpisodeResult]) -> Vec<PolicySummary> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.policy.as_str()) {
            names.push(&r.policy);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let rs: Vec<&EpisodeResult> = results.iter().filter(|r| r.policy == name).collect();
            PolicySummary {
                policy: name.to_string(),
                episodes: rs.len(),
                failures: rs.iter().filter(|r| r.failed).count(),
                reward_median: median(&mut rs.iter().map(|r| r.reward).collect::<Vec<_>>()),
                reward_min: rs.iter().map(|r| r.reward).fold(f64::INFINITY, f64::min),
                reward_max: rs.iter().map(|r| r.reward).fold(f64::NEG_INFINITY, f64::max),
                metrics: EpisodeMetrics::median_of(rs.iter().map(|r| &r.metrics)),
                case: summarize_case(&rs),
            }
        })
        .collect()
}

fn summarize_case(rs: &[&EpisodeResult]) -> CaseMetrics {
    let col = |f: fn(&CaseMetrics) -> Option<f64>| {
        let mut v: Vec<f64> = rs.iter().filter_map(|r| f(&r.case)).collect();
        (!v.is_empty()).then(|| median(&mut v))
    };
    CaseMetrics {
        meals: rs.iter().map(|r| r.case.meals).sum(),
        post_meal_tir_pct: col(|c| c.post_meal_tir_pct),
        pre_meal_basal_u_per_min: col(|c| c.pre_meal_basal_u_per_min),
        post_meal_basal_u_per_min: col(|c| c.post_meal_basal_u_per_min),
        compressions: rs.iter().map(|r| r.case.compressions).sum(),
        post_compression_basal_u_per_min: col(|c| c.post_compression_basal_u_per_min),
        post_compression_cov_pct: col(|c| c.post_compression_cov_pct),
        meal_profile: pool_profiles(rs.iter().filter_map(|r| r.case.meal_profile.as_ref())),
        compression_profile: pool_profiles(rs.iter().filter_map(|r| r.case.compression_profile.as_ref())),
    }
}

/// Ranks (1-based), ties given their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        for &k in &order[i..=j] {
            r[k] = (i + j) as f64 / 2.0 + 1.0;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (Pearson's on the ranks; NaN when either side is constant).
pub fn spearman(a: &[f64], b: &[f64]) -> f64 {
    let (ra, rb) = (ranks(a), ranks(b));
    let n = ra.len() as f64;
    let (ma, mb) = (ra.iter().sum::<f64>() / n, rb.iter().sum::<f64>() / n);
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_ranks_with_ties() {
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[10.0, 20.0, 30.0, 40.0, 50.0]) - 1.0).abs() < 1e-12);
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[5.0, 4.0, 3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        // one swap of five: 1 − 6·2/(5·24) = 0.9
        assert!((spearman(&[1.0, 2.0, 3.0, 4.0, 5.0], &[1.0, 2.0, 3.0, 5.0, 4.0]) - 0.9).abs() < 1e-12);
        assert_eq!(ranks(&[3.0, 1.0, 3.0]), vec![2.5, 1.0, 2.5]);
        assert!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_nan());
    }
}
