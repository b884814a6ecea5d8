//! PAINT's slider as a policy (docs/decisions/0033-the-slider.md): one actor conditioned on λ that
//! moves away from a frozen π_priori by a bounded, λ-proportional departure. What comes in:
//! π_priori's normalised action p(s), the conditioned actor's tanh output t(s, λ) ∈ (−1, 1),
//! λ and the raw CGM features; what goes out: the normalised action
//!
//!   a(s, λ) = clip(p(s) + ρ(λ)·t(s, λ), −1, 1),   ρ(λ) = radius_per_lambda · λ,
//!
//! with more insulin than π_priori refused while glucose is low or heading low (the
//! low-glucose guard, as commercial pumps' predictive low-glucose suspend), and less
//! refused while it is and stays high (the high guard, when set: a cut there feeds a
//! hyperglycaemic runaway, docs/decisions/0044-the-high-guard.md). So λ = 0 is
//! π_priori exactly, and at any state and any λ the policy is within ρ(λ) of π_priori in
//! normalised action units (half the pump's basal range is one unit). The trainer and the
//! controller call the same functions, so training and serving cannot disagree.

use serde::{Deserialize, Serialize};

/// Minutes between the current reading and the centre of the state's most recent 30-minute
/// CGM window (readings at t−30 … t−3 min, SPEC §3): the trend's baseline.
const TREND_BASELINE_MINUTES: f64 = 16.5;

/// How far ahead the guard extrapolates the CGM trend, minutes (Basal-IQ's horizon).
const GUARD_HORIZON_MINUTES: f64 = 30.0;

/// When the guard refuses more insulin than π_priori.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuardRule {
    /// Below the guard's threshold now or extrapolated [`GUARD_HORIZON_MINUTES`] ahead
    /// (predictive low-glucose suspend; every slider before this rule existed).
    #[default]
    PredictiveLow,
    /// As `predictive-low`, and also while the CGM is falling at any level (the reading
    /// below the mean of the last 30-minute window): insulin added on a fall arrives as the
    /// glucose comes down (docs/decisions/0040-the-guard-on-a-fall.md).
    Falling,
    /// As `predictive-low`, and while it holds no departure either way: π_priori's dose,
    /// not a cut (the cuts below the threshold rebound into highs at large λ,
    /// docs/decisions/0040-the-guard-on-a-fall.md).
    Hold,
}

/// Which guard holds at a state ([`SliderSpec::guard_at`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guard {
    /// Neither: the departure goes either way.
    Off,
    /// The low guard: no more insulin than π_priori (under [`GuardRule::Hold`], π_priori's dose).
    Low,
    /// The high guard: no less insulin than π_priori.
    High,
}

impl GuardRule {
    /// The rule every checkpoint had before there was a choice (left out of its file).
    pub fn is_predictive_low(&self) -> bool {
        *self == Self::PredictiveLow
    }
}

/// The slider's description in a checkpoint (`checkpoint.json`, `slider`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SliderSpec {
    /// ρ per unit λ: the largest departure from π_priori at any state, normalised action
    /// units per unit of λ.
    pub radius_per_lambda: f64,
    /// The largest λ the actor was tuned for (λ is drawn over (0, this] per batch row); the
    /// actor reads λ / this as its last input.
    pub lambda_max: f64,
    /// Below this CGM, mg/dL, now or extrapolated 30 minutes ahead, the policy gives no more
    /// insulin than π_priori.
    pub low_guard_mg_dl: f64,
    /// When the guard holds beside the low threshold (left out of the file at its default,
    /// `predictive-low`, so earlier checkpoints read and hash as before).
    #[serde(default, skip_serializing_if = "GuardRule::is_predictive_low")]
    pub guard: GuardRule,
    /// At or above this CGM, mg/dL, now and extrapolated 30 minutes ahead, the policy gives
    /// no less insulin than π_priori (the high guard: a cut while glucose stays high feeds
    /// a runaway into states the data never reached, docs/decisions/0044-the-high-guard.md).
    /// `None` (left out of the file, so earlier checkpoints read and hash as before): no
    /// high guard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high_guard_mg_dl: Option<f64>,
    /// The largest λ found safe in closed loop on this patient's simulator (no failed
    /// episode and a TBR no higher than the reference's at every λ up to it; `trainer
    /// lambda-curve`). `None`: not checked yet, and nothing but λ = 0 is served.
    #[serde(default)]
    pub safe_lambda_max: Option<f64>,
    /// π_priori's actor layer shapes (`prior_actor.bin`).
    pub prior_layers: Vec<[usize; 2]>,
}

/// What is wrong with a λ asked of a slider policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LambdaError {
    /// Not a number ≥ 0.
    #[error("λ = {0} is not a number >= 0 (0 is π_priori)")]
    Invalid(f64),
    /// Beyond the range found safe.
    #[error("λ = {asked} is beyond this policy's safe range 0..={safe} (found in closed loop on the patient's simulator); choose λ <= {safe}")]
    BeyondSafe {
        /// Asked.
        asked: f64,
        /// The range's end.
        safe: f64,
    },
    /// The checkpoint has no slider (π_priori or a paper-method tuned actor).
    #[error("this is a '{0}' checkpoint without a slider: its λ is fixed by its training; tune with the slider (`tuning = \"slider\"`) to move λ")]
    NotASlider(String),
    /// The safe range has not been found.
    #[error("λ = {0}: this policy's safe range has not been checked in closed loop, so only λ = 0 (π_priori) is served; run `trainer lambda-curve --policy DIR` first")]
    Unchecked(f64),
}

/// The CGM's slope (mg/dL per minute, from the last 30-minute window's mean to the reading)
/// and the reading extrapolated [`GUARD_HORIZON_MINUTES`] ahead.
fn trend(cgm_mg_dl: f64, cgm_mean_0_30min_mg_dl: f64) -> (f64, f64) {
    let slope = (cgm_mg_dl - cgm_mean_0_30min_mg_dl) / TREND_BASELINE_MINUTES;
    (slope, cgm_mg_dl + GUARD_HORIZON_MINUTES * slope)
}

impl SliderSpec {
    /// ρ(λ), normalised action units.
    pub fn radius(&self, lambda: f64) -> f64 {
        self.radius_per_lambda * lambda
    }

    /// The actor's λ input.
    pub fn lambda_input(&self, lambda: f64) -> f32 {
        (lambda / self.lambda_max) as f32
    }

    /// Whether `lambda` may be served: within the safe range found in closed loop.
    pub fn check_servable(&self, lambda: f64) -> Result<(), LambdaError> {
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(LambdaError::Invalid(lambda));
        }
        match self.safe_lambda_max {
            _ if lambda == 0.0 => Ok(()),
            None => Err(LambdaError::Unchecked(lambda)),
            Some(safe) if lambda > safe + 1e-12 => Err(LambdaError::BeyondSafe { asked: lambda, safe }),
            Some(_) => Ok(()),
        }
    }

    /// Whether the low guard holds at a state with this CGM and this mean CGM over the last
    /// 30-minute window (features 0 and 1): the reading, or its trend extrapolated
    /// [`GUARD_HORIZON_MINUTES`] ahead, is below the guard's threshold; under
    /// [`GuardRule::Falling`] also any fall.
    pub fn guarded(&self, cgm_mg_dl: f64, cgm_mean_0_30min_mg_dl: f64) -> bool {
        let (slope, ahead) = trend(cgm_mg_dl, cgm_mean_0_30min_mg_dl);
        let low = cgm_mg_dl < self.low_guard_mg_dl || ahead < self.low_guard_mg_dl;
        low || (self.guard == GuardRule::Falling && slope < 0.0)
    }

    /// Whether the high guard holds: the reading and its trend extrapolated
    /// [`GUARD_HORIZON_MINUTES`] ahead are both at or above its threshold.
    pub fn high_guarded(&self, cgm_mg_dl: f64, cgm_mean_0_30min_mg_dl: f64) -> bool {
        let (_, ahead) = trend(cgm_mg_dl, cgm_mean_0_30min_mg_dl);
        self.high_guard_mg_dl.is_some_and(|h| cgm_mg_dl >= h && ahead >= h)
    }

    /// The guard at a state (features 0 and 1 in mg/dL): the low one first.
    pub fn guard_at(&self, cgm_mg_dl: f64, cgm_mean_0_30min_mg_dl: f64) -> Guard {
        if self.guarded(cgm_mg_dl, cgm_mean_0_30min_mg_dl) {
            Guard::Low
        } else if self.high_guarded(cgm_mg_dl, cgm_mean_0_30min_mg_dl) {
            Guard::High
        } else {
            Guard::Off
        }
    }

    /// The normalised action from π_priori's `prior`, the actor's tanh output `t`, λ and
    /// the guard; and whether `t` moved it (false where the clip or the guard decided).
    pub fn compose(&self, prior: f32, t: f32, lambda: f64, guard: Guard) -> (f32, bool) {
        let a = prior + self.radius(lambda) as f32 * t;
        let refused = match guard {
            Guard::Off => false,
            Guard::Low => a > prior || self.guard == GuardRule::Hold,
            Guard::High => a < prior,
        };
        if refused {
            return (prior, false);
        }
        if !(-1.0..=1.0).contains(&a) {
            return (a.clamp(-1.0, 1.0), false);
        }
        (a, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SliderSpec {
        SliderSpec {
            radius_per_lambda: 0.1,
            lambda_max: 5.0,
            low_guard_mg_dl: 100.0,
            guard: GuardRule::PredictiveLow,
            high_guard_mg_dl: None,
            safe_lambda_max: Some(2.0),
            prior_layers: vec![],
        }
    }

    #[test]
    fn the_falling_rule_also_refuses_more_insulin_on_any_fall_and_is_left_out_of_the_file_by_default() {
        let predictive = spec();
        let falling = SliderSpec { guard: GuardRule::Falling, ..spec() };
        assert!(!predictive.guarded(250.0, 260.0), "a slow fall from 250 is not low 30 min ahead");
        assert!(falling.guarded(250.0, 260.0), "but it is a fall");
        assert!(!falling.guarded(250.0, 240.0), "rising");
        assert!(!falling.guarded(250.0, 250.0), "flat");
        assert!(falling.guarded(95.0, 90.0), "low now, rising");
        let text = serde_json::to_string(&predictive).unwrap();
        assert!(!text.contains("guard\""), "the default rule is not written: {text}");
        let back: SliderSpec = serde_json::from_str(&serde_json::to_string(&falling).unwrap()).unwrap();
        assert_eq!(back, falling);
    }

    #[test]
    fn the_hold_rule_serves_the_prior_while_guarded_and_departs_both_ways_otherwise() {
        let hold = SliderSpec { guard: GuardRule::Hold, ..spec() };
        assert!(hold.guarded(95.0, 95.0) && !hold.guarded(250.0, 260.0), "predictive-low's states");
        assert_eq!(hold.compose(-0.4, -0.8, 2.0, Guard::Low), (-0.4, false), "no cut while guarded");
        assert_eq!(hold.compose(-0.4, 0.8, 2.0, Guard::Low), (-0.4, false), "no more insulin either");
        assert_eq!(spec().compose(-0.4, -0.5, 2.0, Guard::Low), (-0.5, true), "predictive-low cuts");
        assert_eq!(hold.compose(-0.4, -0.5, 2.0, Guard::Off), (-0.5, true), "unguarded: both ways");
    }

    #[test]
    fn lambda_zero_is_the_prior_and_the_departure_is_bounded_by_the_radius() {
        let s = spec();
        for t in [-1.0f32, -0.3, 0.0, 0.7, 1.0] {
            assert_eq!(s.compose(-0.4, t, 0.0, Guard::Off).0, -0.4);
            let (a, _) = s.compose(-0.4, t, 3.0, Guard::Off);
            assert!((a + 0.4).abs() <= 0.3 + 1e-6, "t {t}: a {a}");
        }
        // the clip keeps the pump's range
        assert_eq!(s.compose(0.95, 1.0, 5.0, Guard::Off), (1.0, false));
    }

    #[test]
    fn the_guard_refuses_more_insulin_than_the_prior_when_low_or_heading_low() {
        let s = spec();
        assert!(s.guarded(95.0, 95.0), "low now");
        // 130 now, 150 a quarter of an hour ago: 30 min ahead it reads about 94
        assert!(s.guarded(130.0, 150.0), "heading low");
        assert!(!s.guarded(130.0, 120.0), "high and rising");
        assert_eq!(s.compose(-0.4, 0.8, 2.0, Guard::Low), (-0.4, false), "no more insulin while guarded");
        let (less, moved) = s.compose(-0.4, -0.8, 2.0, Guard::Low);
        assert!(moved && less < -0.4, "less insulin is always allowed");
    }

    #[test]
    fn the_high_guard_refuses_less_insulin_than_the_prior_while_glucose_stays_high() {
        let s = SliderSpec { high_guard_mg_dl: Some(250.0), ..spec() };
        assert_eq!(s.guard_at(300.0, 290.0), Guard::High, "high and rising");
        assert_eq!(s.guard_at(300.0, 300.0), Guard::High, "high and flat");
        // 260 now, 300 a quarter of an hour ago: 30 min ahead it reads about 187
        assert_eq!(s.guard_at(260.0, 300.0), Guard::Off, "high but coming down fast");
        assert_eq!(s.guard_at(240.0, 230.0), Guard::Off, "below the threshold");
        assert_eq!(s.guard_at(95.0, 95.0), Guard::Low, "the low guard as before");
        assert_eq!(spec().guard_at(300.0, 290.0), Guard::Off, "no high guard unless set");
        assert_eq!(s.compose(-0.4, -0.8, 2.0, Guard::High), (-0.4, false), "no cut while high");
        let (more, moved) = s.compose(-0.4, 0.8, 2.0, Guard::High);
        assert!(moved && more > -0.4, "more insulin is always allowed while high");
        let text = serde_json::to_string(&spec()).unwrap();
        assert!(!text.contains("high_guard"), "no high guard is not written: {text}");
        let back: SliderSpec = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn only_the_safe_range_is_served() {
        let mut s = spec();
        assert_eq!(s.check_servable(2.0), Ok(()));
        assert_eq!(s.check_servable(0.0), Ok(()));
        assert!(matches!(s.check_servable(2.5), Err(LambdaError::BeyondSafe { .. })));
        assert!(matches!(s.check_servable(f64::NAN), Err(LambdaError::Invalid(_))));
        s.safe_lambda_max = None;
        assert_eq!(s.check_servable(0.0), Ok(()));
        let e = s.check_servable(1.0).expect_err("unchecked").to_string();
        assert!(e.contains("trainer lambda-curve"), "{e}");
    }
}
