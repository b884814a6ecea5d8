//! The in-process controller interface of the cohort engine: an observation of one
//! patient comes in, a basal dose in U/min goes out. The PID demonstrator implements it;
//! the controller crate's policies wrap it for IPC.

/// Observation flag: a meal was announced during the step that led here.
pub const FLAG_MEAL: u8 = 1;
/// Observation flag: the CGM reading is lowered by a compression artefact.
pub const FLAG_COMPRESSION: u8 = 2;
/// Observation flag: first observation of an episode.
pub const FLAG_EPISODE_START: u8 = 4;

/// Number of state features (SPEC §3); one constant with the shared-memory records.
pub use ipc_types::N_FEATURES;

/// What a controller sees of one patient before a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Cohort slot.
    pub slot: u32,
    /// Episode number of this slot (0, 1, …).
    pub episode: u32,
    /// Control step within the episode.
    pub step: u32,
    /// Minutes since the episode start (00:00 of day 1).
    pub minute: u64,
    /// The 21 state features (SPEC §3).
    pub state: [f64; N_FEATURES],
    /// Latest CGM reading, mg/dL (= `state[0]`).
    pub cgm_mg_dl: f64,
    /// `FLAG_*` bits.
    pub flags: u8,
}

/// A basal-insulin controller driven in-process by the cohort engine.
pub trait BasalController: Send {
    /// The basal dose for this observation, U/min. The engine replaces a non-finite or
    /// negative dose by the scheduled basal and counts it.
    fn act(&mut self, observation: &Observation) -> f64;

    /// A short name for reports.
    fn name(&self) -> &'static str;
}
