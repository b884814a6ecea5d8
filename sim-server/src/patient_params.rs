//! The parameters of one virtual patient: the UVA/Padova model's (names as in simglucose's
//! table), its initial state and therapy settings. Below the parameter tables
//! (`params.rs`) and the virtual twins (`twin.rs`), which both make them.

/// Number of ODE states of the UVA/Padova model.
pub const N_STATES: usize = 13;

/// Model parameters of one virtual patient (names as in simglucose's table).
#[allow(missing_docs)] // the names are the model's; PORTING.md §4 gives each its role
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParams {
    pub body_weight_kg: f64,
    pub kabs: f64,
    pub kmax: f64,
    pub kmin: f64,
    pub b: f64,
    pub d: f64,
    pub f: f64,
    pub kp1: f64,
    pub kp2: f64,
    pub kp3: f64,
    pub fsnc: f64,
    pub ke1: f64,
    pub ke2: f64,
    pub k1: f64,
    pub k2: f64,
    pub vm0: f64,
    pub vmx: f64,
    pub km0: f64,
    pub m1: f64,
    pub m2: f64,
    pub m4: f64,
    pub m30: f64,
    pub vi: f64,
    pub p2u: f64,
    pub ib: f64,
    pub ki: f64,
    pub kd: f64,
    pub ka1: f64,
    pub ka2: f64,
    pub ksc: f64,
    pub vg: f64,
    /// Steady-state basal insulin, pmol/kg/min.
    pub u2ss: f64,
}

/// One virtual patient: name, model parameters, initial state and therapy settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PatientParams {
    /// Name as in simglucose, e.g. `adult#003`.
    pub name: String,
    /// Row index in the table (0-based): adolescents 0–9, adults 10–19, children 20–29.
    pub index: usize,
    /// Model parameters.
    pub model: ModelParams,
    /// Initial state (the steady state under the scheduled basal).
    pub initial_state: [f64; N_STATES],
    /// Carb ratio, g of carbohydrate per U.
    pub carb_ratio_g_per_u: f64,
    /// Correction factor, mg/dL per U.
    pub correction_factor_mg_dl_per_u: f64,
    /// Age, years.
    pub age_years: f64,
    /// Total daily insulin, U/day.
    pub total_daily_insulin_u: f64,
}

impl PatientParams {
    /// Scheduled basal rate, `u2ss·BW/6000` U/min (SPEC §2).
    pub fn basal_u_per_min(&self) -> f64 {
        self.model.u2ss * self.model.body_weight_kg / 6000.0
    }

    /// File-name-safe form of the name (`adult#003` → `adult_003`).
    pub fn file_stem(&self) -> String {
        self.name.replace('#', "_")
    }
}
