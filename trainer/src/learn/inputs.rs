//! What the networks see (SPEC §3, §5): the state z-scored with the training data's mean
//! and standard deviation (a constant feature, sd = 0, is centred and not divided) and the
//! basal action mapped from its range onto [−1, 1]. The statistics are saved beside every
//! checkpoint and reward model; TD3+BC's replay and the reward model build their inputs
//! here and nowhere else.

use controller::checkpoint::ActionRange;
use sim_server::controller::N_FEATURES;

use crate::data::Transitions;

/// Per-feature mean and standard deviation (the checkpoint's type, applied by the
/// controller with the same code).
pub use controller::checkpoint::StateNormalization as Normalization;

/// Statistics of `states` (at least one row): mean and population standard deviation.
pub fn fit(states: &[[f32; N_FEATURES]]) -> Normalization {
    assert!(!states.is_empty(), "no states to fit");
    let n = states.len() as f64;
    let mut mean = [0.0f64; N_FEATURES];
    for s in states {
        for (m, &v) in mean.iter_mut().zip(s) {
            *m += f64::from(v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = [0.0f64; N_FEATURES];
    for s in states {
        for ((q, &v), m) in var.iter_mut().zip(s).zip(&mean) {
            let d = f64::from(v) - m;
            *q += d * d;
        }
    }
    Normalization {
        mean: mean.iter().map(|&m| m as f32).collect(),
        std: var.iter().map(|&q| (q / n).sqrt() as f32).collect(),
    }
}

/// Whether `norm` was fitted on another dataset than `t`: for one dataset both are the same
/// numbers (to rounding), so a difference means the network saved with `norm` was trained on
/// other states (another demonstrator, seed or stretch of records). Names the first
/// statistic that differs, e.g. "mean cgm_mg_dl 160.0 there, 150.0 here", for the message;
/// `None` where they agree, or where `t` is empty or the feature counts differ (the
/// loaders refuse those).
pub fn fitted_elsewhere(norm: &Normalization, t: &Transitions) -> Option<String> {
    if t.is_empty() || norm.mean.len() != N_FEATURES || norm.std.len() != N_FEATURES {
        return None;
    }
    let here = fit(&t.state);
    let names = sim_server::features::feature_names();
    let differs = |a: f32, b: f32| (a - b).abs() > 1e-4 * a.abs().max(b.abs()).max(1e-3);
    for (stat, theirs, ours) in [("mean", &norm.mean, &here.mean), ("sd", &norm.std, &here.std)] {
        if let Some(k) = (0..N_FEATURES).find(|&k| differs(theirs[k], ours[k])) {
            return Some(format!("{stat} {} {:.4} there, {:.4} here", names[k], theirs[k], ours[k]));
        }
    }
    None
}

/// A basal action (U/min) in the networks' units: its range mapped onto [−1, 1], clipped.
pub fn normalized_action(range: ActionRange, action_u_per_min: f32) -> f32 {
    range.normalize(f64::from(action_u_per_min)).clamp(-1.0, 1.0) as f32
}

/// Every row's normalised state (row-major `[len, N_FEATURES]`) and normalised action.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInputs {
    /// Normalised states, row-major.
    pub states: Vec<f32>,
    /// Normalised actions.
    pub actions: Vec<f32>,
}

impl ModelInputs {
    /// The inputs of every row of `t`.
    pub fn of(t: &Transitions, norm: &Normalization, range: ActionRange) -> Self {
        let mut states = Vec::with_capacity(t.len() * N_FEATURES);
        for s in &t.state {
            states.extend_from_slice(&norm.apply(s));
        }
        let actions = t.action.iter().map(|&a| normalized_action(range, a)).collect();
        Self { states, actions }
    }

    /// The state of row `i`.
    pub fn state(&self, i: usize) -> &[f32] {
        &self.states[i * N_FEATURES..(i + 1) * N_FEATURES]
    }

    /// (state, action) rows, row-major `[len, N_FEATURES + 1]` (the reward model's input).
    pub fn state_action_rows(&self) -> Vec<f32> {
        let mut x = Vec::with_capacity(self.actions.len() * (N_FEATURES + 1));
        for (i, &a) in self.actions.iter().enumerate() {
            x.extend_from_slice(self.state(i));
            x.push(a);
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_features_are_centred_only() {
        let mut a = [0.0f32; N_FEATURES];
        let mut b = [0.0f32; N_FEATURES];
        a[0] = 100.0;
        b[0] = 200.0;
        a[19] = 80.0;
        b[19] = 80.0;
        let n = fit(&[a, b]);
        assert_eq!((n.mean[0], n.std[0]), (150.0, 50.0));
        assert_eq!((n.mean[19], n.std[19]), (80.0, 0.0));
        let z = n.apply(&a);
        assert_eq!(z[0], -1.0);
        assert_eq!(z[19], 0.0);
    }

    #[test]
    fn statistics_of_other_states_are_told_apart_from_a_refit() {
        let mut t = Transitions::default();
        let mut s = [1.0f32; N_FEATURES];
        for g in [120.0, 150.0, 180.0] {
            s[0] = g;
            t.state.push(s);
            t.action.push(0.02);
        }
        let own = fit(&t.state);
        assert_eq!(fitted_elsewhere(&own, &t), None, "the dataset's own statistics");
        assert_eq!(fitted_elsewhere(&own, &Transitions::default()), None, "nothing to compare");
        let mut other = own.clone();
        other.std[0] *= 1.01;
        let sd = fitted_elsewhere(&other, &t).expect("one feature's spread differs");
        assert!(sd.starts_with("sd cgm_mg_dl 24.7") && sd.ends_with(", 24.4949 here"), "{sd}");
        other = own.clone();
        other.mean[0] = 160.0;
        assert_eq!(fitted_elsewhere(&other, &t).as_deref(), Some("mean cgm_mg_dl 160.0000 there, 150.0000 here"));
    }

    #[test]
    fn inputs_are_the_normalised_state_and_the_clipped_action() {
        let mut t = Transitions::default();
        let mut s = [1.0f32; N_FEATURES];
        t.state.push(s);
        s[0] = 3.0;
        t.state.push(s);
        t.action = vec![0.25, 5.0];
        let norm = fit(&t.state);
        let range = ActionRange { min_u_per_min: 0.0, max_u_per_min: 0.5 };
        let x = ModelInputs::of(&t, &norm, range);
        assert_eq!((x.state(0)[0], x.state(1)[0], x.state(1)[1]), (-1.0, 1.0, 0.0));
        assert_eq!(x.actions, [0.0, 1.0], "0.25 is mid-range; 5 is clipped to the top");
        let rows = x.state_action_rows();
        assert_eq!(rows.len(), 2 * (N_FEATURES + 1));
        assert_eq!((rows[0], rows[N_FEATURES], rows[N_FEATURES + 1]), (-1.0, 0.0, 1.0));
    }
}
