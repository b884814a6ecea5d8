//! The virtual patient's own meal bolus (SPEC §1, paper appendix): B = f·ĉ/CR +
//! 1{no carbs in the last 3 h}·(CGM − target)/CF with ĉ = c·(1 + e·U(−1, 1)), never
//! negative. By default (SPEC §1) CR and CF come from `Quest.csv`, the full carb part is
//! delivered (f = 1) in the meal's minute. The authors' earlier code, which the paper's
//! numbers came from, differs in three config values: CR = 500/TDI and CF = 1800/TDI,
//! f = 1/3 (it fed the step's mean carbs, grams/3, to the calculator and divided the
//! result by 3 again to get U/min), given over the control step after the meal's.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{BolusConfig, BolusRatios, BolusTiming};
use crate::params::PatientParams;

/// A meal whose bolus is still to be given (timing `next-step`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Meal {
    estimated_g: f64,
    correct: bool,
}

/// The patient's bolus calculator for one episode.
#[derive(Debug, Clone)]
pub struct BolusCalculator {
    config: BolusConfig,
    carb_ratio_g_per_u: f64,
    correction_factor_mg_dl_per_u: f64,
    rng: ChaCha8Rng,
    last_meal_minute: Option<u64>,
    pending: Option<Meal>,
}

impl BolusCalculator {
    /// A calculator with the patient's CR and CF (from `Quest.csv` or its TDI, as
    /// `config.ratios` says).
    pub fn new(config: &BolusConfig, patient: &PatientParams, rng: ChaCha8Rng) -> Self {
        let (carb_ratio_g_per_u, correction_factor_mg_dl_per_u) = match config.ratios {
            BolusRatios::Quest => (patient.carb_ratio_g_per_u, patient.correction_factor_mg_dl_per_u),
            BolusRatios::Tdi => (500.0 / patient.total_daily_insulin_u, 1800.0 / patient.total_daily_insulin_u),
        };
        Self {
            config: config.clone(),
            carb_ratio_g_per_u,
            correction_factor_mg_dl_per_u,
            rng,
            last_meal_minute: None,
            pending: None,
        }
    }

    /// The carb ratio (g/U) and correction factor (mg/dL/U) in use.
    pub fn ratios(&self) -> (f64, f64) {
        (self.carb_ratio_g_per_u, self.correction_factor_mg_dl_per_u)
    }

    /// Units to bolus in this minute for `carbs_g` announced at `minute`, seeing
    /// `cgm_mg_dl`; with timing `next-step` the meal is remembered for
    /// [`Self::delayed_bolus_u`] and 0 is returned.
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
        let meal = Meal { estimated_g: carbs_g * (1.0 + c.carb_estimate_error * error), correct: !recent_carbs };
        match c.timing {
            BolusTiming::MealMinute => self.units(meal, cgm_mg_dl),
            BolusTiming::NextStep => {
                // two meals in one step make one bolus, corrected if the first was
                let held = self.pending.get_or_insert(Meal { estimated_g: 0.0, correct: meal.correct });
                held.estimated_g += meal.estimated_g;
                0.0
            }
        }
    }

    /// Units due at the start of a control step for the meals of the step before
    /// (timing `next-step`; always 0 with `meal-minute`), seeing `cgm_mg_dl`.
    pub fn delayed_bolus_u(&mut self, cgm_mg_dl: f64) -> f64 {
        self.pending.take().map_or(0.0, |meal| self.units(meal, cgm_mg_dl))
    }

    fn units(&self, meal: Meal, cgm_mg_dl: f64) -> f64 {
        let c = &self.config;
        let correction_u = if meal.correct && c.correction {
            (cgm_mg_dl - c.target_mg_dl) / self.correction_factor_mg_dl_per_u
        } else {
            0.0
        };
        (c.carb_fraction * meal.estimated_g / self.carb_ratio_g_per_u + correction_u).max(0.0)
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
        assert_eq!(b.delayed_bolus_u(300.0), 0.0, "nothing is held back in the meal's minute");
        // without the correction term: the carb part alone, high or low
        let carbs_only = BolusConfig { correction: false, ..exact };
        let mut b = BolusCalculator::new(&carbs_only, &p, ChaCha8Rng::seed_from_u64(0));
        assert!((b.meal_bolus_u(480, 45.0, 200.0) - 5.0).abs() < 1e-12);
        assert!((b.meal_bolus_u(840, 45.0, 60.0) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn the_authors_calculator_gives_a_third_of_the_carbs_a_step_later() {
        let p = Catalog::embedded().patient("adult#003").expect("p");
        let authors = BolusConfig {
            carb_estimate_error: 0.0,
            ratios: BolusRatios::Tdi,
            carb_fraction: 1.0 / 3.0,
            timing: BolusTiming::NextStep,
            ..BolusConfig::default()
        };
        let mut b = BolusCalculator::new(&authors, &p, ChaCha8Rng::seed_from_u64(0));
        let (cr, cf) = b.ratios();
        // the authors' utils/parameters.py lists adult#3 with CR 8.86057935797141, CF 31.8980856886971
        assert!((cr - 8.86057935797141).abs() < 1e-9 && (cf - 31.8980856886971).abs() < 1e-9, "{cr} {cf}");
        assert_eq!(b.meal_bolus_u(480, 45.0, 200.0), 0.0, "held for the next step");
        assert_eq!(b.meal_bolus_u(481, 15.0, 200.0), 0.0, "a second meal in the step joins the first");
        let got = b.delayed_bolus_u(210.0);
        let want = 60.0 / 3.0 / cr + (210.0 - 144.0) / cf;
        assert!((got - want).abs() < 1e-12, "{got} vs {want}: the CGM at delivery sets the correction");
        assert_eq!(b.delayed_bolus_u(210.0), 0.0, "given once");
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
