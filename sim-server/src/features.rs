//! The 21 state features of SPEC §3, built by the simulator so the trainer and controller
//! never rebuild them: [g_t, 8 × mean CGM over the 30-minute windows of the last 4 h,
//! 8 × mean delivered insulin (U/min) over the same windows, IOB (U), COB (g), body weight
//! (kg), ā (U/min)]. History comes in one step at a time; the feature vector goes out.
//!
//! Windows hold the readings strictly before t: window k (k = 1…8) averages the 10
//! readings at t−30k, …, t−30k+27 min, and the insulin delivered during those 10 steps.
//! Before 4 h of history exists the CGM is padded with the first reading and insulin with
//! the scheduled basal (the steady state the patient starts in), which also gives the
//! basal IOB at t = 0; carbs are padded with 0.

use crate::config::STEP_MINUTES;
use crate::controller::N_FEATURES;

/// Steps in a 30-minute window.
const WINDOW_STEPS: usize = 10;
/// Windows in the 4-hour history.
const WINDOWS: usize = 8;
/// Steps of history kept.
const HISTORY_STEPS: usize = WINDOW_STEPS * WINDOWS;

/// Loop's exponential insulin model: peak 55 min, duration 240 min (SPEC §3).
pub const INSULIN_CURVE: (f64, f64) = (55.0, 240.0);
/// The same model for carbohydrate on board: peak 40 min, duration 210 min (SPEC §3).
pub const CARB_CURVE: (f64, f64) = (40.0, 210.0);

/// Fraction still on board `t` minutes after a dose, Loop's exponential model with peak
/// `t_p` and duration `t_d` (SPEC §3).
pub fn fraction_on_board(t: f64, t_p: f64, t_d: f64) -> f64 {
    if !(0.0..t_d).contains(&t) {
        return if t < 0.0 { 1.0 } else { 0.0 };
    }
    let tau = t_p * (1.0 - t_p / t_d) / (1.0 - 2.0 * t_p / t_d);
    let a = 2.0 * tau / t_d;
    let s = 1.0 / (1.0 - a + (1.0 + a) * (-t_d / tau).exp());
    1.0 - s * (1.0 - a) * ((t * t / (tau * t_d * (1.0 - a)) - t / tau - 1.0) * (-t / tau).exp() + 1.0)
}

/// Feature names, with units, in order.
pub fn feature_names() -> [String; N_FEATURES] {
    let mut names: Vec<String> = vec!["cgm_mg_dl".into()];
    for k in 0..WINDOWS {
        names.push(format!("cgm_mean_{}_{}min_mg_dl", 30 * k, 30 * (k + 1)));
    }
    for k in 0..WINDOWS {
        names.push(format!("insulin_mean_{}_{}min_u_per_min", 30 * k, 30 * (k + 1)));
    }
    names.extend(["iob_u".into(), "cob_g".into(), "body_weight_kg".into(), "mean_basal_u_per_min".into()]);
    names.try_into().expect("21 names")
}

/// A fixed ring of the last `HISTORY_STEPS` values; index 0 of `ordered` is the oldest.
#[derive(Debug, Clone)]
struct Ring {
    values: [f64; HISTORY_STEPS],
    /// Position of the oldest value.
    head: usize,
}

impl Ring {
    fn filled(v: f64) -> Self {
        Self { values: [v; HISTORY_STEPS], head: 0 }
    }

    fn push(&mut self, v: f64) {
        self.values[self.head] = v;
        self.head = (self.head + 1) % HISTORY_STEPS;
    }

    /// The values oldest first.
    fn ordered(&self) -> [f64; HISTORY_STEPS] {
        let mut out = [0.0; HISTORY_STEPS];
        let (newer, older) = self.values.split_at(self.head);
        out[..older.len()].copy_from_slice(older);
        out[older.len()..].copy_from_slice(newer);
        out
    }
}

/// Rolling history of one patient's episode; the features are recomputed once per push.
#[derive(Debug, Clone)]
pub struct FeatureHistory {
    /// Past CGM readings (the current reading is not in it).
    past_cgm: Ring,
    /// Insulin delivered per past step, U.
    past_insulin_u: Ring,
    /// Carbs announced per past step, g.
    past_carbs_g: Ring,
    current_cgm: f64,
    /// Weight of the dose delivered `HISTORY_STEPS − i` steps ago, oldest first.
    insulin_weights: [f64; HISTORY_STEPS],
    carb_weights: [f64; HISTORY_STEPS],
    body_weight_kg: f64,
    mean_basal_u_per_min: f64,
    features: [f64; N_FEATURES],
}

impl FeatureHistory {
    /// A history starting at the first reading, with the patient on `basal_u_per_min`.
    pub fn new(first_cgm_mg_dl: f64, basal_u_per_min: f64, body_weight_kg: f64, mean_basal_u_per_min: f64) -> Self {
        let weights = |(t_p, t_d): (f64, f64)| {
            let mut w = [0.0; HISTORY_STEPS];
            for (i, wi) in w.iter_mut().enumerate() {
                let lag = HISTORY_STEPS - i; // the newest value (i = 79) was delivered 1 step ago
                *wi = fraction_on_board((lag as u32 * STEP_MINUTES) as f64, t_p, t_d);
            }
            w
        };
        let mut h = Self {
            past_cgm: Ring::filled(first_cgm_mg_dl),
            past_insulin_u: Ring::filled(basal_u_per_min * f64::from(STEP_MINUTES)),
            past_carbs_g: Ring::filled(0.0),
            current_cgm: first_cgm_mg_dl,
            insulin_weights: weights(INSULIN_CURVE),
            carb_weights: weights(CARB_CURVE),
            body_weight_kg,
            mean_basal_u_per_min,
            features: [0.0; N_FEATURES],
        };
        h.features = h.compute();
        h
    }

    /// Records a finished step: the insulin delivered (U) and carbs announced (g) during
    /// it, and the reading taken at its end.
    pub fn push(&mut self, insulin_u: f64, carbs_g: f64, cgm_mg_dl: f64) {
        self.past_cgm.push(self.current_cgm);
        self.current_cgm = cgm_mg_dl;
        self.past_insulin_u.push(insulin_u);
        self.past_carbs_g.push(carbs_g);
        self.features = self.compute();
    }

    /// The 21 features now.
    pub fn features(&self) -> [f64; N_FEATURES] {
        self.features
    }

    fn compute(&self) -> [f64; N_FEATURES] {
        let mut out = [0.0; N_FEATURES];
        out[0] = self.current_cgm;
        let cgm = self.past_cgm.ordered();
        let insulin = self.past_insulin_u.ordered();
        let carbs = self.past_carbs_g.ordered();
        let per_min = 1.0 / f64::from(STEP_MINUTES);
        for k in 0..WINDOWS {
            // window k = 0 is the most recent 10 steps
            let end = HISTORY_STEPS - k * WINDOW_STEPS;
            let mean = |v: &[f64; HISTORY_STEPS]| v[end - WINDOW_STEPS..end].iter().sum::<f64>() / WINDOW_STEPS as f64;
            out[1 + k] = mean(&cgm);
            out[1 + WINDOWS + k] = mean(&insulin) * per_min;
        }
        let on_board =
            |v: &[f64; HISTORY_STEPS], w: &[f64; HISTORY_STEPS]| v.iter().zip(w).map(|(d, f)| d * f).sum::<f64>();
        out[17] = on_board(&insulin, &self.insulin_weights);
        out[18] = on_board(&carbs, &self.carb_weights);
        out[19] = self.body_weight_kg;
        out[20] = self.mean_basal_u_per_min;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_board_curve_endpoints_and_shape() {
        let (tp, td) = INSULIN_CURVE;
        assert!((fraction_on_board(0.0, tp, td) - 1.0).abs() < 1e-12);
        assert!(fraction_on_board(td - 1e-9, tp, td).abs() < 1e-6);
        assert_eq!(fraction_on_board(td, tp, td), 0.0);
        let mut last = 1.0;
        for t in 1..240 {
            let f = fraction_on_board(t as f64, tp, td);
            assert!(f <= last + 1e-12 && f >= 0.0);
            last = f;
        }
        // Hand-computed: τ = 55·(1−55/240)/(1−110/240) = 78.2692, a = 2τ/240 = 0.652244,
        // S = 1/(1 − a + (1+a)e^{−240/τ}) = 2.354399; at t = 60 min: 0.643606.
        let f60 = fraction_on_board(60.0, tp, td);
        assert!((f60 - 0.643_606).abs() < 1e-6, "{f60}");
    }

    #[test]
    fn windows_padding_and_on_board() {
        let mut h = FeatureHistory::new(100.0, 0.02, 80.0, 0.025);
        let f = h.features();
        assert_eq!(f[0], 100.0);
        assert!(f[1..9].iter().all(|&g| g == 100.0));
        assert!(f[9..17].iter().all(|&u| (u - 0.02).abs() < 1e-15));
        let basal_iob: f64 = (1..=80).map(|lag| 0.06 * fraction_on_board(lag as f64 * 3.0, 55.0, 240.0)).sum();
        assert!((f[17] - basal_iob).abs() < 1e-12);
        assert_eq!((f[18], f[19], f[20]), (0.0, 80.0, 0.025));
        // ten steps ending at 200 mg/dL, 50 g in the first: the last 10 past readings are
        // the first one (100) and nine of 200; the window before is all padding.
        h.push(0.06 + 5.0, 50.0, 200.0);
        for _ in 0..9 {
            h.push(0.06, 0.0, 200.0);
        }
        let f = h.features();
        assert_eq!(f[0], 200.0);
        assert_eq!(f[1], (100.0 + 9.0 * 200.0) / 10.0);
        assert_eq!(f[2], 100.0);
        assert!((f[9] - (5.06 + 9.0 * 0.06) / 30.0).abs() < 1e-15);
        let cob = 50.0 * fraction_on_board(30.0, 40.0, 210.0);
        assert!((f[18] - cob).abs() < 1e-12);
    }
}
