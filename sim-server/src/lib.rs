//! sim-server: a faithful Rust port of the UVA/Padova T1D simulator of simglucose 0.2.11,
//! PAINT's virtual patients (meals, bolus calculator, sensor artefacts), the PID
//! demonstrator, state features, risk and metrics, and the parallel cohort engine.

pub mod csv_format;
pub mod dopri5;
pub mod error;
pub mod params;
pub mod patient;
pub mod replay;

pub use error::{Result, SimError};
pub use params::{Catalog, PatientParams};
pub use patient::{Integrator, PatientModel};
