//! Loading a dataset folder written by `sim-server generate` or `trainer record`: the
//! sidecar is checked (format, version, columns), then one patient's CSV is read up to the
//! rows the sidecar vouches for. A malformed file, a NaN or a missing sidecar is a
//! [`DatasetError`] naming the file and line.

use std::path::{Path, PathBuf};

use controller::checkpoint::ActionRange;
use sim_server::controller::N_FEATURES;
use sim_server::dataset::{columns, Sidecar, FORMAT_VERSION, SIDECAR};

/// What can be wrong with a dataset folder; each message names the file and the fix.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// No sidecar.
    #[error("{dir} has no {SIDECAR}: not a dataset folder (write one with `sim-server generate` or `trainer record`)")]
    NotADataset {
        /// The folder.
        dir: PathBuf,
    },
    /// The sidecar could not be read.
    #[error("{0}")]
    Sidecar(#[from] sim_server::SimError),
    /// Another format or version.
    #[error("{path}: format '{format}' version {version}, this build reads 'paint-rs transitions' version {FORMAT_VERSION}; regenerate the dataset")]
    Format {
        /// The sidecar.
        path: PathBuf,
        /// Its format.
        format: String,
        /// Its version.
        version: u32,
    },
    /// The sidecar's columns are another state layout.
    #[error("{path}: the columns differ from this build's state layout; regenerate the dataset")]
    Columns {
        /// The sidecar.
        path: PathBuf,
    },
    /// The patient is not in the dataset.
    #[error("{dir} holds no data for patient '{patient}'; it has: {available}")]
    UnknownPatient {
        /// The folder.
        dir: PathBuf,
        /// The name asked for.
        patient: String,
        /// The patients it holds.
        available: String,
    },
    /// A CSV file that cannot be opened or read.
    #[error("{what} {path}: {source}")]
    Csv {
        /// What was being done.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The CSV error.
        source: csv::Error,
    },
    /// The header is not the sidecar's columns.
    #[error("{path}: the header does not match the sidecar's columns")]
    Header {
        /// The file.
        path: PathBuf,
    },
    /// A cell that is not a finite number.
    #[error("{path}, line {line}: {problem}")]
    Cell {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong, naming the column.
        problem: String,
    },
    /// Fewer rows than the sidecar promises.
    #[error("{path}: the sidecar promises {promised} rows but the file holds {found}; the file is truncated")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Rows the sidecar promises.
        promised: u64,
        /// Rows read.
        found: usize,
    },
    /// No rows at all for the patient.
    #[error("{path}: no transitions for {patient}")]
    Empty {
        /// The file.
        path: PathBuf,
        /// The patient.
        patient: String,
    },
}

/// Result of the dataset readers.
pub type Result<T> = std::result::Result<T, DatasetError>;

/// One patient's transitions, column by column.
#[derive(Debug, Clone, Default)]
pub struct Transitions {
    /// Patient name.
    pub patient: String,
    /// File read.
    pub file: PathBuf,
    /// Episode of each row.
    pub episode: Vec<u32>,
    /// Step of each row.
    pub step: Vec<u32>,
    /// State before the step.
    pub state: Vec<[f32; N_FEATURES]>,
    /// Basal action, U/min.
    pub action: Vec<f32>,
    /// Magni reward.
    pub reward: Vec<f32>,
    /// State after the step.
    pub next_state: Vec<[f32; N_FEATURES]>,
    /// Episode ended by termination.
    pub terminated: Vec<bool>,
    /// Episode truncated (time limit or end of data).
    pub truncated: Vec<bool>,
    /// CGM after the step, mg/dL.
    pub cgm_mg_dl: Vec<f32>,
    /// Carbohydrate announced during the step, g.
    pub carbs_g: Vec<f32>,
    /// Meal bolus given during the step, U.
    pub bolus_u: Vec<f32>,
}

impl Transitions {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.action.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.action.is_empty()
    }
}

/// A dataset's transitions for one patient with what its sidecar says about them: the
/// action range, the run seed and the simulation config (what every learning stage needs).
pub struct PatientData {
    /// The transitions.
    pub transitions: Transitions,
    /// Action range.
    pub action: ActionRange,
    /// The dataset's run seed.
    pub data_seed: u64,
    /// The data's simulation config.
    pub sim: sim_server::SimConfig,
    /// Folder.
    pub dir: PathBuf,
}

/// Loads `patient` from dataset `dir` with its sidecar's facts; an empty file is an error.
pub fn load_data(dir: &Path, patient: &str) -> Result<PatientData> {
    let sidecar = load_sidecar(dir)?;
    let (entry, transitions) = read_patient(dir, &sidecar, patient)?;
    if transitions.is_empty() {
        return Err(DatasetError::Empty { path: transitions.file, patient: transitions.patient });
    }
    Ok(PatientData {
        action: ActionRange { min_u_per_min: 0.0, max_u_per_min: entry.action_max_u_per_min },
        data_seed: sidecar.seed,
        sim: sidecar.config,
        dir: dir.to_path_buf(),
        transitions,
    })
}

/// Reads the sidecar of `dir`, checking it describes a dataset this build can read.
pub fn load_sidecar(dir: &Path) -> Result<Sidecar> {
    let path = dir.join(SIDECAR);
    if !path.is_file() {
        return Err(DatasetError::NotADataset { dir: dir.to_path_buf() });
    }
    let sidecar = Sidecar::load(dir)?;
    if sidecar.format != "paint-rs transitions" || sidecar.format_version != FORMAT_VERSION {
        return Err(DatasetError::Format { path, format: sidecar.format, version: sidecar.format_version });
    }
    let expected: Vec<String> = columns().into_iter().map(|c| c.name).collect();
    let found: Vec<String> = sidecar.columns.iter().map(|c| c.name.clone()).collect();
    if expected != found {
        return Err(DatasetError::Columns { path });
    }
    Ok(sidecar)
}

/// Loads `patient`'s transitions from dataset folder `dir`.
pub fn load_patient(dir: &Path, patient: &str) -> Result<Transitions> {
    let sidecar = load_sidecar(dir)?;
    Ok(read_patient(dir, &sidecar, patient)?.1)
}

fn read_patient<'s>(
    dir: &Path,
    sidecar: &'s Sidecar,
    patient: &str,
) -> Result<(&'s sim_server::dataset::PatientFile, Transitions)> {
    let wanted = patient.replace('_', "#");
    let entry = sidecar.patients.iter().find(|p| p.patient == wanted).ok_or_else(|| DatasetError::UnknownPatient {
        dir: dir.to_path_buf(),
        patient: patient.to_owned(),
        available: sidecar.patients.iter().map(|p| p.patient.as_str()).collect::<Vec<_>>().join(", "),
    })?;
    let file = dir.join(&entry.file);
    let csv_error = |what, source| DatasetError::Csv { what, path: file.clone(), source };
    let mut rdr = csv::Reader::from_path(&file).map_err(|e| csv_error("opening", e))?;
    let headers = rdr.headers().map_err(|e| csv_error("reading the header of", e))?.clone();
    let expected = columns();
    if headers.len() != expected.len() || headers.iter().zip(&expected).any(|(h, c)| h != c.name) {
        return Err(DatasetError::Header { path: file });
    }
    let mut t = Transitions { patient: wanted, file: file.clone(), ..Default::default() };
    let state_at = 3;
    let action_at = state_at + N_FEATURES;
    let next_at = action_at + 2;
    let flags_at = next_at + N_FEATURES;
    for (row, record) in rdr.records().take(entry.rows as usize).enumerate() {
        let record = record.map_err(|e| csv_error("reading", e))?;
        let line = record.position().map_or(row as u64 + 2, |p| p.line());
        let num = |i: usize| -> Result<f64> {
            let text = &record[i];
            let cell = |problem: String| DatasetError::Cell { path: file.clone(), line, problem };
            let v: f64 = text
                .parse()
                .map_err(|e| cell(format!("'{text}' in column {} is not a number: {e}", expected[i].name)))?;
            if !v.is_finite() {
                return Err(cell(format!(
                    "column {} is {text}; the dataset must hold finite numbers (regenerate it)",
                    expected[i].name
                )));
            }
            Ok(v)
        };
        let features = |start: usize| -> Result<[f32; N_FEATURES]> {
            let mut f = [0.0f32; N_FEATURES];
            for (k, v) in f.iter_mut().enumerate() {
                *v = num(start + k)? as f32;
            }
            Ok(f)
        };
        t.episode.push(num(1)? as u32);
        t.step.push(num(2)? as u32);
        t.state.push(features(state_at)?);
        t.action.push(num(action_at)? as f32);
        t.reward.push(num(action_at + 1)? as f32);
        t.next_state.push(features(next_at)?);
        t.terminated.push(num(flags_at)? != 0.0);
        t.truncated.push(num(flags_at + 1)? != 0.0);
        t.cgm_mg_dl.push(num(flags_at + 3)? as f32);
        t.carbs_g.push(num(flags_at + 4)? as f32);
        t.bolus_u.push(num(flags_at + 6)? as f32);
    }
    if (t.len() as u64) < entry.rows {
        return Err(DatasetError::Truncated { path: file, promised: entry.rows, found: t.len() });
    }
    Ok((entry, t))
}
