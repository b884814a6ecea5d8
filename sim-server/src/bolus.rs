//! The virtual patient's own meal bolus (SPEC §1, paper appendix): B = ĉ/CR +
//! 1{no carbs in the last 3 h}·(CGM − target)/CF with ĉ = c·(1 + e·U(−1, 1)), never
//! negative, delivered in the meal's minute. The full ĉ/CR is delivered (the authors'
//! earlier code delivered a third by an averaging slip; SPEC says not to copy that).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::BolusConfig;
use crate::params::PatientParams;

/// The patient's bolus calculator for one episode.
#[derive(Debug, Clone)]
pub struct BolusCalculator {
    config: BolusConfig,
    carb_ratio_g_per_u: f64,
    correction_factor_mg_dl_per_u: f64,
    rng: ChaCha8Rng,
    last_meal_minute: Option<u64>,
}

impl BolusCalculator {
    /// A calculator with the patient's CR and CF (Quest.csv).
    pub fn new(config: &BolusConfig, patient: &PatientParams, rng: ChaCha8Rng) -> Self {
        Self {
            config: config.clone(),
            carb_ratio_g_per_u: patient.carb_ratio_g_per_u,
            correction_factor_mg_dl_per_u: patient.correction_factor_mg_dl_per_u,
            rng,
            last_meal_minute: None,
        }
    }

    /// Units to bolus for `carbs_g` announced at `minute`, seeing `cgm_mg_dl`.
    pub fn meal_bolus_u(&mut self, minute: u64, carbs_g: f64, cgm_mg_dl: f64) -> f64 {
        let c = &self.config;
        // Draw even when disabled so the other streams' use does not depend on it.
        let error: f64 = self.rng.random_range(-1.0..=1.0);
        let recent_carbs =
            self.last_meal_minute.is_some_and(|m| minute.saturating_sub(m) < u64::from(c.correction_lockout_min));
        self.last_meal_minute = Some(minute);
        if !c.enabled || carbs_g <= 0.0 {
            return 0.0;
        }
        let estimated_g = carbs_g * (1.0 + c.carb_estimate_error * error);
        let correction_u =
            if recent_carbs { 0.0 } else { (cgm_mg_dl - c.target_mg_dl) / self.correction_factor_mg_dl_per_u };
        (estimated_g / self.carb_ratio_g_per_u + correction_u).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;
    use rand::SeedableRng;

    #[test]
    fn bolus_follows_the_formula() {
        let p = Catalog::embedded().patient("adult#003").expect("p");
        let exact = BolusConfig { carb_estimate_error: 0.0, ..BolusConfig::default() };
        let mut b = BolusCalculator::new(&exact, &p, ChaCha8Rng::seed_from_u64(0));
        let cf = p.correction_factor_mg_dl_per_u;
        // first meal: carbs/CR + correction
        let got = b.meal_bolus_u(480, 45.0, 200.0);
        assert!((got - (45.0 / 9.0 + 56.0 / cf)).abs() < 1e-12);
        // 2 h later: no correction
        assert!((b.meal_bolus_u(600, 18.0, 250.0) - 2.0).abs() < 1e-12);
        // 4 h later, low: the negative correction reduces the bolus but never below 0
        assert_eq!(b.meal_bolus_u(840, 1.0, 40.0), 0.0);
    }

    #[test]
    fn carb_error_is_within_ten_percent() {
        let p = Catalog::embedded().patient("adult#003").expect("p");
        let mut b = BolusCalculator::new(&BolusConfig::default(), &p, ChaCha8Rng::seed_from_u64(1));
        for k in 0..1000 {
            let u = b.meal_bolus_u(k * 60, 90.0, 144.0);
            assert!((9.0..=11.0).contains(&u), "{u}");
        }
    }
}
