//! `sim-server generate`: the demonstrator's offline dataset (SPEC §2). Patients,
//! sample count, seed and config come in; a dataset folder (CSV per patient + sidecar)
//! goes out. Every slot runs in parallel with its own streams, so the bytes do not
//! depend on the thread count.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::cohort::Cohort;
use crate::config::SimConfig;
use crate::dataset::{slot_file_name, CsvTransitionWriter, Sidecar, SIDECAR};
use crate::error::{Result, SimError};
use crate::params::{Catalog, PatientParams};

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenerateRequest {
    /// Patients, one slot each.
    pub patients: Vec<Arc<PatientParams>>,
    /// Copies of each patient (independent draws; files `<patient>-copy<k>.csv` when > 1).
    pub copies: u32,
    /// Transitions per patient.
    pub samples: u64,
    /// Run seed.
    pub seed: u64,
    /// Output folder (created; must not hold a dataset unless `overwrite`).
    pub out_dir: PathBuf,
    /// Replace an existing dataset.
    pub overwrite: bool,
    /// Simulation config.
    pub config: SimConfig,
}

/// The sidecar's name for the demonstrator policy.
pub const DEMONSTRATOR: &str = "pid-demonstrator (SPEC §2)";

/// Runs the demonstrator and writes the dataset; returns the sidecar written.
pub fn generate(catalog: &Catalog, request: &GenerateRequest, progress: &(dyn Fn(u64) + Sync)) -> Result<Sidecar> {
    if request.samples == 0 {
        return Err(SimError::InvalidInput("--samples must be at least 1".into()));
    }
    prepare_out_dir(&request.out_dir, request.overwrite)?;
    let mut cohort =
        Cohort::new(catalog, request.config.clone(), &request.patients, request.copies.max(1), request.seed)?;
    let mut controllers = cohort.demonstrators();
    let mut writers = cohort
        .slots()
        .iter()
        .map(|slot| {
            let p = slot.params();
            CsvTransitionWriter::create(&request.out_dir.join(slot_file_name(p, slot.copy(), request.copies)), &p.name)
        })
        .collect::<Result<Vec<_>>>()?;
    cohort.run(request.samples, &mut controllers, &mut writers, progress)?;
    // the CSVs are staged, the sidecar (with their digests) commits them, then they are
    // renamed into place: a kill at any moment leaves the old dataset or the new one
    let mut files = Vec::new();
    let mut staged = Vec::new();
    for (slot, writer) in cohort.slots().iter().zip(writers) {
        let mut file = writer.patient_file(slot.params(), slot.copy(), slot.action_max_u_per_min());
        file.digest = writer.finish()?;
        staged.push(request.out_dir.join(&file.file));
        files.push(file);
    }
    let sidecar = Sidecar::for_run(
        format!("sim-server {} generate", env!("CARGO_PKG_VERSION")),
        DEMONSTRATOR,
        request.seed,
        request.samples,
        files,
        true,
        &request.config,
    );
    sidecar.write(&request.out_dir)?;
    crate::commit::finish(&staged)?;
    Ok(sidecar)
}

/// Creates `dir`; refuses one that holds a dataset unless `overwrite`.
pub fn prepare_out_dir(dir: &Path, overwrite: bool) -> Result<()> {
    if dir.join(SIDECAR).exists() && !overwrite {
        return Err(SimError::InvalidInput(format!(
            "{} already holds a dataset ({SIDECAR}); choose another --out or pass --force to replace it",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(|source| SimError::Write { path: dir.to_path_buf(), source })
}

/// Runs `f` on a rayon pool of `threads` threads (`None` = rayon's default).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        None => Ok(f()),
        Some(0) => Err(SimError::InvalidInput("--threads must be at least 1".into())),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| SimError::InvalidInput(format!("cannot start {n} threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}
