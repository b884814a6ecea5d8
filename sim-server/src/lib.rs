//! sim-server: a faithful Rust port of the UVA/Padova T1D simulator of simglucose 0.2.11,
//! PAINT's virtual patients (meals, bolus calculator, sensor artefacts), the PID
//! demonstrator, state features, risk and metrics, and the parallel cohort engine.

pub mod atomic;
pub mod bench;
pub mod bolus;
pub mod cohort;
pub mod commit;
pub mod compression;
pub mod config;
pub mod controller;
pub mod csv_format;
pub mod dataset;
pub mod demonstrator;
pub mod dopri5;
pub mod error;
pub mod features;
pub mod generate;
pub mod glucose_trace;
pub mod ipc_convert;
pub mod logging;
pub mod metrics;
pub mod nightscout_export;
pub mod params;
pub mod patient;
pub mod patient_params;
pub mod pump;
pub mod replay;
pub mod risk;
pub mod rng;
pub mod run_config;
pub mod scenario;
pub mod sensor;
pub mod serve;
pub mod twin;
pub mod virtual_patient;

pub use cohort::Cohort;
pub use config::SimConfig;
pub use error::{Result, SimError};
pub use params::{Catalog, PatientParams};
pub use patient::{Integrator, PatientModel};
pub use virtual_patient::{Transition, VirtualPatient};
