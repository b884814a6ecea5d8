//! The UVA/Padova T1D patient of simglucose 0.2.11 (`T1DPatient`): 13 ODE states, the
//! meal-absorption memory, and one exactly-1-minute step. Inputs come in per minute
//! (announced carbohydrate in g, insulin in U/min); the state and Gsub go out.
//! Equations and operation order follow PORTING.md §3–4.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::dopri5::{self, Dopri5Failure, Dopri5Settings, Dopri5Stats, State};
use crate::error::{Result, SimError};
use crate::params::{ModelParams, PatientParams};

/// Rate at which the patient eats an announced meal, g/min (`T1DPatient.EAT_RATE`).
pub const EAT_RATE_G_PER_MIN: f64 = 5.0;

/// Names of the 13 states as in the reference files.
pub const STATE_NAMES: [&str; 13] = [
    "x0_Qsto1_mg",
    "x1_Qsto2_mg",
    "x2_Qgut_mg",
    "x3_Gp_mgkg",
    "x4_Gt_mgkg",
    "x5_Ip_pmolkg",
    "x6_X_pmolL",
    "x7_I1_pmolL",
    "x8_Id_pmolL",
    "x9_Il_pmolkg",
    "x10_Isc1_pmolkg",
    "x11_Isc2_pmolkg",
    "x12_Gs_mgkg",
];

/// How the ODE is advanced over each minute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// simglucose's own solver: scipy DOPRI5 (rtol 1e-6, atol 1e-12), restarted every
    /// minute with a fresh initial-step estimate. Reproduces the reference files.
    #[default]
    Exact,
}

impl Integrator {
    /// The name used in configs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Exact => "exact",
        }
    }
}

/// The meal-absorption memory of `T1DPatient` (PORTING.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MealMemory {
    /// Announced grams not yet eaten.
    pub planned_meal_g: f64,
    /// Grams eaten in the previous minute (`_last_action.CHO`).
    pub last_eaten_g_per_min: f64,
    /// Stomach content at the start of the current meal, mg.
    pub last_qsto_mg: f64,
    /// Grams eaten since the start of the current meal.
    pub last_foodtaken_g: f64,
    /// Whether a meal is in progress.
    pub is_eating: bool,
}

/// What happened during one model minute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinuteOutcome {
    /// Grams eaten in the minute.
    pub eaten_g: f64,
    /// Solver counters.
    pub stats: Dopri5Stats,
}

/// One virtual patient's physiology.
#[derive(Debug, Clone)]
pub struct PatientModel {
    params: Arc<PatientParams>,
    integrator: Integrator,
    settings: Dopri5Settings,
    state: State,
    meal: MealMemory,
    minute: u64,
}

impl PatientModel {
    /// A patient at its initial (steady) state at minute 0.
    pub fn new(params: Arc<PatientParams>, integrator: Integrator) -> Self {
        let state = params.initial_state;
        Self { params, integrator, settings: Dopri5Settings::default(), state, meal: MealMemory::default(), minute: 0 }
    }

    /// Back to the initial state at minute 0, as `T1DPatient.reset()`.
    pub fn reset(&mut self) {
        self.state = self.params.initial_state;
        self.meal = MealMemory::default();
        self.minute = 0;
    }

    /// Parameters of this patient.
    pub fn params(&self) -> &Arc<PatientParams> {
        &self.params
    }

    /// The 13 states.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Replaces the 13 states (the meal memory and the clock stay): the twin's fit
    /// (`trainer twin`) re-anchors a replay's glucose to the records at each window.
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }

    /// The meal memory.
    pub fn meal_memory(&self) -> &MealMemory {
        &self.meal
    }

    /// Minutes simulated since the start.
    pub fn minute(&self) -> u64 {
        self.minute
    }

    /// Subcutaneous glucose Gsub = x12/Vg, mg/dL: what simglucose calls BG ("true BG").
    pub fn gsub_mg_dl(&self) -> f64 {
        self.state[12] / self.params.model.vg
    }

    /// Plasma glucose x3/Vg, mg/dL.
    pub fn plasma_glucose_mg_dl(&self) -> f64 {
        self.state[3] / self.params.model.vg
    }

    /// One model minute: `announced_carbs_g` is added to the meal queue (eaten at 5 g/min),
    /// `insulin_u_per_min` is held for the minute.
    pub fn step_minute(&mut self, announced_carbs_g: f64, insulin_u_per_min: f64) -> Result<MinuteOutcome> {
        if !(announced_carbs_g.is_finite() && announced_carbs_g >= 0.0) {
            return Err(SimError::InvalidInput(format!(
                "{} minute {}: carbohydrate must be finite and >= 0 g, got {announced_carbs_g}",
                self.params.name, self.minute
            )));
        }
        if !(insulin_u_per_min.is_finite() && insulin_u_per_min >= 0.0) {
            return Err(SimError::InvalidInput(format!(
                "{} minute {}: insulin must be finite and >= 0 U/min, got {insulin_u_per_min}",
                self.params.name, self.minute
            )));
        }
        let eaten_g = self.update_meal_memory(announced_carbs_g);
        let p = &self.params.model;
        let inputs =
            MinuteInputs::new(p, eaten_g, insulin_u_per_min, self.meal.last_qsto_mg, self.meal.last_foodtaken_g);
        let t0 = self.minute as f64;
        let rhs = |x: &State, dx: &mut State| model_rhs(p, &inputs, x, dx);
        let result = match self.integrator {
            Integrator::Exact => dopri5::integrate(&self.settings, rhs, &mut self.state, t0, t0 + 1.0),
        };
        let stats = result.map_err(|failure| SimError::Integrator {
            patient: self.params.name.clone(),
            minute: self.minute,
            reason: match failure {
                Dopri5Failure::TooManySteps => "more than 500 steps in one minute".into(),
                Dopri5Failure::StepTooSmall => "step size underflow".into(),
            },
        })?;
        self.minute += 1;
        Ok(MinuteOutcome { eaten_g, stats })
    }

    /// PORTING.md §3: announce, eat at most 5 g/min, and track the meal start edge.
    fn update_meal_memory(&mut self, announced_carbs_g: f64) -> f64 {
        let m = &mut self.meal;
        m.planned_meal_g += announced_carbs_g;
        let to_eat = if m.planned_meal_g > 0.0 {
            let to_eat = EAT_RATE_G_PER_MIN.min(m.planned_meal_g);
            m.planned_meal_g = (m.planned_meal_g - to_eat).max(0.0);
            to_eat
        } else {
            0.0
        };
        if to_eat > 0.0 && m.last_eaten_g_per_min <= 0.0 {
            m.last_qsto_mg = self.state[0] + self.state[1];
            m.last_foodtaken_g = 0.0;
            m.is_eating = true;
        }
        if m.is_eating {
            m.last_foodtaken_g += to_eat;
        }
        if to_eat <= 0.0 && m.last_eaten_g_per_min > 0.0 {
            m.is_eating = false;
        }
        m.last_eaten_g_per_min = to_eat;
        to_eat
    }
}

/// Inputs held constant over one minute, with the terms of the right-hand side that do
/// not depend on the state computed once (same operations, so the same bits).
#[derive(Debug, Clone, Copy)]
struct MinuteInputs {
    /// Meal input D, mg/min.
    d_mg_per_min: f64,
    /// Insulin input, pmol/kg/min.
    insulin_pmol_kg_min: f64,
    /// Dbar, mg.
    dbar_mg: f64,
    /// 5/(2·Dbar·(1−b)).
    aa: f64,
    /// 5/(2·Dbar·d).
    cc: f64,
}

impl MinuteInputs {
    fn new(
        p: &ModelParams,
        eaten_g_per_min: f64,
        insulin_u_per_min: f64,
        last_qsto_mg: f64,
        last_foodtaken_g: f64,
    ) -> Self {
        let dbar_mg = last_qsto_mg + last_foodtaken_g * 1000.0;
        Self {
            d_mg_per_min: eaten_g_per_min * 1000.0,
            insulin_pmol_kg_min: insulin_u_per_min * 6000.0 / p.body_weight_kg,
            dbar_mg,
            aa: 5.0 / (2.0 * dbar_mg * (1.0 - p.b)),
            cc: 5.0 / (2.0 * dbar_mg * p.d),
        }
    }
}

/// tanh through `exp`: 1 − 2/(e^{2x} + 1). Its absolute error is about one ulp of 1, as
/// libm's; only absolute error matters in kgut (a difference of two tanh plus 2), and it
/// costs a third of glibc's `tanh` (which goes through `expm1`).
#[inline]
fn tanh_fast(x: f64) -> f64 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

/// `T1DPatient.model`, in its operation order (PORTING.md §4).
#[inline]
fn model_rhs(p: &ModelParams, u: &MinuteInputs, x: &State, dx: &mut State) {
    let qsto = x[0] + x[1];
    let dbar = u.dbar_mg;

    dx[0] = -p.kmax * x[0] + u.d_mg_per_min;
    let kgut = if dbar > 0.0 {
        p.kmin
            + (p.kmax - p.kmin) / 2.0
                * (tanh_fast(u.aa * (qsto - p.b * dbar)) - tanh_fast(u.cc * (qsto - p.d * dbar)) + 2.0)
    } else {
        p.kmax
    };
    dx[1] = p.kmax * x[0] - x[1] * kgut;
    dx[2] = kgut * x[1] - p.kabs * x[2];

    let ra = p.f * p.kabs * x[2] / p.body_weight_kg;
    let egpt = p.kp1 - p.kp2 * x[3] - p.kp3 * x[8];
    let uiit = p.fsnc;
    let et = if x[3] > p.ke2 { p.ke1 * (x[3] - p.ke2) } else { 0.0 };
    dx[3] = egpt.max(0.0) + ra - uiit - et - p.k1 * x[3] + p.k2 * x[4];
    clamp_if_negative(x, dx, 3);

    let vmt = p.vm0 + p.vmx * x[6];
    let kmt = p.km0;
    let uidt = vmt * x[4] / (kmt + x[4]);
    dx[4] = -uidt + p.k1 * x[3] - p.k2 * x[4];
    clamp_if_negative(x, dx, 4);

    dx[5] = -(p.m2 + p.m4) * x[5] + p.m1 * x[9] + p.ka1 * x[10] + p.ka2 * x[11];
    clamp_if_negative(x, dx, 5);
    let it = x[5] / p.vi;
    dx[6] = -p.p2u * x[6] + p.p2u * (it - p.ib);
    dx[7] = -p.ki * (x[7] - it);
    dx[8] = -p.ki * (x[8] - x[7]);
    dx[9] = -(p.m1 + p.m30) * x[9] + p.m2 * x[5];
    clamp_if_negative(x, dx, 9);
    dx[10] = u.insulin_pmol_kg_min - (p.ka1 + p.kd) * x[10];
    clamp_if_negative(x, dx, 10);
    dx[11] = p.kd * x[10] - p.ka2 * x[11];
    clamp_if_negative(x, dx, 11);
    dx[12] = -p.ksc * x[12] + p.ksc * x[3];
    clamp_if_negative(x, dx, 12);
}

/// simglucose's `dxdt[i] = (x[i] >= 0) * dxdt[i]`.
#[inline]
fn clamp_if_negative(x: &State, dx: &mut State, i: usize) {
    if x[i] < 0.0 {
        dx[i] = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Catalog;

    fn adult() -> PatientModel {
        let p = Catalog::embedded().patient("adult#003").expect("patient");
        PatientModel::new(p, Integrator::Exact)
    }

    #[test]
    fn steady_state_under_basal_holds() {
        let mut m = adult();
        let basal = m.params().basal_u_per_min();
        let g0 = m.gsub_mg_dl();
        for _ in 0..480 {
            m.step_minute(0.0, basal).expect("step");
        }
        assert!((m.gsub_mg_dl() - g0).abs() < 1e-6, "{} vs {g0}", m.gsub_mg_dl());
    }

    #[test]
    fn meal_is_eaten_at_five_grams_a_minute_and_raises_glucose() {
        let mut m = adult();
        let basal = m.params().basal_u_per_min();
        let first = m.step_minute(12.0, basal).expect("step");
        assert_eq!(first.eaten_g, 5.0);
        assert_eq!(m.step_minute(0.0, basal).expect("step").eaten_g, 5.0);
        assert_eq!(m.step_minute(0.0, basal).expect("step").eaten_g, 2.0);
        assert_eq!(m.step_minute(0.0, basal).expect("step").eaten_g, 0.0);
        assert_eq!(m.meal_memory().last_foodtaken_g, 12.0);
        assert!(!m.meal_memory().is_eating);
        let g0 = m.gsub_mg_dl();
        for _ in 0..90 {
            m.step_minute(0.0, basal).expect("step");
        }
        assert!(m.gsub_mg_dl() > g0 + 5.0);
    }

    #[test]
    fn fast_tanh_agrees_with_libm() {
        for k in -4000..=4000 {
            let x = k as f64 / 100.0;
            assert!((tanh_fast(x) - x.tanh()).abs() <= 4.0 * f64::EPSILON, "{x}");
        }
        assert_eq!(tanh_fast(1e6), 1.0);
        assert_eq!(tanh_fast(-1e6), -1.0);
    }

    #[test]
    fn invalid_inputs_are_rejected() {
        let mut m = adult();
        assert!(m.step_minute(f64::NAN, 0.0).is_err());
        assert!(m.step_minute(0.0, -0.1).is_err());
        assert!(m.step_minute(0.0, f64::INFINITY).is_err());
        assert_eq!(m.minute(), 0);
    }
}
