//! z-score normalisation of the state (SPEC §3) with the training data's mean and
//! standard deviation; a constant feature (sd = 0) is centred and not divided. The
//! statistics are saved beside every checkpoint.

use sim_server::controller::N_FEATURES;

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
}
