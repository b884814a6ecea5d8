//! ipc-types: the shared-memory messages between the sim-server, controller and trainer
//! processes, and the names of the services that carry them. Plain `#[repr(C)]` scalars
//! with a versioned type name each, no heap, layout asserted at compile time. One message
//! per tick carries the whole cohort as a slice; the batch header carries the tick.
//! `channel` opens the run's services with the quality of service every process must
//! agree on; `check` is the check every receiver makes of a batch before reading it.

pub mod channel;
pub mod check;

pub use check::{check_batch, Batch, BatchError, Slotted};

use iceoryx2::prelude::ZeroCopySend;

/// Version of every message layout below; peers with another version refuse to connect
/// (the type names differ, so iceoryx2 will not open the service).
pub const MESSAGE_VERSION: u32 = 1;

/// Number of state features (SPEC §3).
pub const N_FEATURES: usize = 21;

/// What a batch is.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BatchKind {
    /// A tick's data.
    Data = 0,
    /// The run is over; no more batches follow.
    EndOfRun = 1,
}

/// Header of every batch (the iceoryx2 user header).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::BatchHeader.v1")]
pub struct BatchHeader {
    /// `MESSAGE_VERSION` of the sender.
    pub version: u32,
    /// `BatchKind` as u32.
    pub kind: u32,
    /// Tick (control step of the cohort), from 0.
    pub tick: u64,
    /// Number of patients in the cohort; every slice has this length.
    pub cohort_size: u32,
    /// Reserved, 0.
    pub reserved: u32,
}

/// One patient's observation before a tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::ObservationRecord.v1")]
pub struct ObservationRecord {
    /// Cohort slot.
    pub slot: u32,
    /// `FLAG_*` bits of sim-server's observation.
    pub flags: u32,
    /// Episode of this slot.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// Minutes since the episode start.
    pub minute: u64,
    /// Latest CGM reading, mg/dL.
    pub cgm_mg_dl: f64,
    /// The 21 state features.
    pub state: [f64; N_FEATURES],
}

/// One patient's dose for a tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::DoseRecord.v1")]
pub struct DoseRecord {
    /// Cohort slot.
    pub slot: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// Basal rate, U/min.
    pub basal_u_per_min: f64,
}

/// A new λ for the controller's slider policy (operator → controller), effective from
/// the next tick it answers; the controller refuses a λ beyond the policy's safe range and
/// keeps the λ it had.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::LambdaCommand.v1")]
pub struct LambdaCommand {
    /// `MESSAGE_VERSION` of the sender.
    pub version: u32,
    /// Reserved, 0.
    pub reserved: u32,
    /// The sender's count of its commands (for the log).
    pub sequence: u64,
    /// λ asked.
    pub lambda: f64,
}

/// The controller's answer to a [`LambdaCommand`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::LambdaReply.v1")]
pub struct LambdaReply {
    /// `MESSAGE_VERSION` of the controller.
    pub version: u32,
    /// 1: taken; 0: refused (beyond the safe range, not a slider, another version).
    pub taken: u32,
    /// The command's sequence.
    pub sequence: u64,
    /// The λ served from now on (NaN: the policy has no slider).
    pub lambda: f64,
    /// The tick whose doses are the first at that λ.
    pub from_tick: u64,
}

/// Transition flag: the episode terminated.
pub const TRANSITION_TERMINATED: u32 = 1;
/// Transition flag: the episode was truncated.
pub const TRANSITION_TRUNCATED: u32 = 2;
/// Transition flag: the dose was replaced by the scheduled basal.
pub const TRANSITION_DOSE_FALLBACK: u32 = 4;

/// One patient's transition of a tick.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("paint_rs::TransitionRecord.v1")]
pub struct TransitionRecord {
    /// Cohort slot.
    pub slot: u32,
    /// Episode.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// `TRANSITION_*` bits.
    pub flags: u32,
    /// State before the step.
    pub state: [f64; N_FEATURES],
    /// Basal action applied, U/min.
    pub action_u_per_min: f64,
    /// Magni reward.
    pub reward: f64,
    /// State after the step.
    pub next_state: [f64; N_FEATURES],
    /// True BG after the step, mg/dL.
    pub bg_mg_dl: f64,
    /// CGM after the step, mg/dL.
    pub cgm_mg_dl: f64,
    /// Carbs announced during the step, g.
    pub carbs_g: f64,
    /// Insulin delivered during the step, U.
    pub insulin_u: f64,
    /// Of which bolus, U.
    pub bolus_u: f64,
}

impl Default for TransitionRecord {
    fn default() -> Self {
        Self {
            slot: 0,
            episode: 0,
            step: 0,
            flags: 0,
            state: [0.0; N_FEATURES],
            action_u_per_min: 0.0,
            reward: 0.0,
            next_state: [0.0; N_FEATURES],
            bg_mg_dl: 0.0,
            cgm_mg_dl: 0.0,
            carbs_g: 0.0,
            insulin_u: 0.0,
            bolus_u: 0.0,
        }
    }
}

// Layouts are part of the protocol: a change must bump MESSAGE_VERSION and the type names.
const _: () = assert!(core::mem::size_of::<BatchHeader>() == 24);
const _: () = assert!(core::mem::size_of::<ObservationRecord>() == 32 + 8 * N_FEATURES);
const _: () = assert!(core::mem::size_of::<DoseRecord>() == 16);
const _: () = assert!(core::mem::size_of::<LambdaCommand>() == 24);
const _: () = assert!(core::mem::size_of::<LambdaReply>() == 32);
const _: () = assert!(core::mem::size_of::<TransitionRecord>() == 16 + 8 * (2 * N_FEATURES + 7));
const _: () = assert!(core::mem::align_of::<TransitionRecord>() == 8);

/// The service names of one run; `run` keeps parallel runs (and tests) apart.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// Observation batches, sim-server → controller.
    pub observations: String,
    /// Dose batches, controller → sim-server.
    pub doses: String,
    /// Transition batches, sim-server → trainer.
    pub transitions: String,
    /// λ commands, operator (`controller set-lambda`, the sketch page) → controller.
    pub control: String,
}

impl ServiceNames {
    /// The names for run `run` (letters, digits, '-' and '_').
    pub fn new(run: &str) -> Self {
        Self {
            observations: format!("paint-rs/{run}/observations.v{MESSAGE_VERSION}"),
            doses: format!("paint-rs/{run}/doses.v{MESSAGE_VERSION}"),
            transitions: format!("paint-rs/{run}/transitions.v{MESSAGE_VERSION}"),
            control: format!("paint-rs/{run}/control.v{MESSAGE_VERSION}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_run_and_version() {
        let n = ServiceNames::new("test-1");
        assert_eq!(n.observations, "paint-rs/test-1/observations.v1");
        assert_ne!(n.doses, n.transitions);
    }

    #[test]
    fn header_default_is_a_data_batch_of_version_zero() {
        let h = BatchHeader::default();
        assert_eq!(h.kind, BatchKind::Data as u32);
        assert_eq!(h.version, 0, "a sender must set the version explicitly");
    }
}
