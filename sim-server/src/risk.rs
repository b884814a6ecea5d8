//! Glucose risk functions: the Magni risk (PAINT's safety reward, SPEC §3) and the
//! Kovatchev risk behind LBGI/HBGI.

/// Magni risk of a glucose value, g clamped to ≥ 1 mg/dL:
/// 10·(3.5506·((ln g)^0.8353 − 3.7932))². Minimum ≈ 0 near 139 mg/dL.
pub fn magni_risk(glucose_mg_dl: f64) -> f64 {
    let g = glucose_mg_dl.max(1.0);
    let f = 3.5506 * (g.ln().powf(0.8353) - 3.7932);
    10.0 * f * f
}

/// The Magni reward of a CGM reading: −risk.
pub fn magni_reward(cgm_mg_dl: f64) -> f64 {
    -magni_risk(cgm_mg_dl)
}

/// Kovatchev's symmetrised glucose, f = 1.509·((ln g)^1.084 − 5.381), g clamped to ≥ 1.
pub fn kovatchev_f(glucose_mg_dl: f64) -> f64 {
    let g = glucose_mg_dl.max(1.0);
    1.509 * (g.ln().powf(1.084) - 5.381)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magni_values_from_the_spec() {
        assert!((magni_risk(70.0) - 25.0).abs() < 1.0, "{}", magni_risk(70.0));
        assert!((magni_risk(180.0) - 3.5).abs() < 0.3, "{}", magni_risk(180.0));
        // minimum near 139
        let (mut best, mut at) = (f64::MAX, 0.0);
        for k in 1000..2000 {
            let g = k as f64 / 10.0;
            if magni_risk(g) < best {
                best = magni_risk(g);
                at = g;
            }
        }
        assert!((at - 139.0).abs() < 1.5 && best < 1e-3, "{at} {best}");
        assert_eq!(magni_risk(0.0), magni_risk(1.0));
        assert_eq!(magni_reward(120.0), -magni_risk(120.0));
    }

    #[test]
    fn kovatchev_zero_near_112() {
        assert!(kovatchev_f(112.5).abs() < 0.01);
        assert!(kovatchev_f(50.0) < 0.0 && kovatchev_f(250.0) > 0.0);
    }
}
