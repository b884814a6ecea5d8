//! controller: insulin policies behind one batched `Policy` trait, the safety limits every
//! dose passes, and the controller service that answers observation batches with dose
//! batches over iceoryx2.

pub mod checkpoint;
pub mod dense;
pub mod policy;
pub mod safety;
#[cfg(feature = "service")]
pub mod service;
pub mod slider;
pub mod torch;

pub use policy::{Policy, PolicySpec};
pub use safety::SafetyLimits;
