//! `sim-server bench`: closed-loop throughput of the in-process cohort engine under the
//! PID demonstrator. Patients, days and threads come in; patient-minutes per second and
//! solver counters go out as one JSON object.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::cohort::{Cohort, CountingSink};
use crate::config::{SimConfig, STEPS_PER_DAY, STEP_MINUTES};
use crate::demonstrator::PidDemonstrator;
use crate::error::Result;
use crate::params::{Catalog, PatientParams};

/// Result of one benchmark run.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Patients simulated in parallel.
    pub patients: usize,
    /// Simulated days per patient.
    pub days: u32,
    /// Worker threads.
    pub threads: usize,
    /// Integrator name.
    pub integrator: &'static str,
    /// Patient-minutes simulated.
    pub patient_minutes: u64,
    /// Wall time of the stepping loop, s (setup excluded).
    pub wall_s: f64,
    /// Throughput.
    pub patient_minutes_per_s: f64,
    /// Episodes terminated (BG out of bounds) during the run.
    pub terminated: u64,
}

/// A cohort of `patients` (one copy each) under `config` with the PID demonstrator of each
/// slot: the set-up `bench` and the criterion benches share.
pub fn demonstrator_cohort(
    catalog: &Catalog,
    config: SimConfig,
    patients: &[Arc<PatientParams>],
    seed: u64,
) -> Result<(Cohort, Vec<PidDemonstrator>)> {
    let cohort = Cohort::new(catalog, config, patients, 1, seed)?;
    let controllers = cohort.demonstrators();
    Ok((cohort, controllers))
}

/// Simulates `days` of every patient with the PID demonstrator on the current rayon pool.
pub fn bench(
    catalog: &Catalog,
    config: SimConfig,
    patients: &[Arc<PatientParams>],
    days: u32,
    seed: u64,
) -> Result<BenchReport> {
    let (mut cohort, mut controllers) = demonstrator_cohort(catalog, config.clone(), patients, seed)?;
    let mut sinks = vec![CountingSink::default(); patients.len()];
    let ticks = u64::from(days * STEPS_PER_DAY);
    let start = Instant::now();
    cohort.run(ticks, &mut controllers, &mut sinks, &|_| {})?;
    let wall_s = start.elapsed().as_secs_f64();
    let patient_minutes = ticks * u64::from(STEP_MINUTES) * patients.len() as u64;
    Ok(BenchReport {
        patients: patients.len(),
        days,
        threads: rayon::current_num_threads(),
        integrator: config.model.integrator.name(),
        patient_minutes,
        wall_s,
        patient_minutes_per_s: patient_minutes as f64 / wall_s,
        terminated: sinks.iter().map(|s| s.terminated).sum(),
    })
}
