//! Loading a dataset folder written by `sim-server generate` or `trainer record`: the
//! sidecar is checked (format, version, columns), then one patient's CSV is read up to the
//! rows the sidecar vouches for. A malformed file, a NaN or a missing sidecar is an error
//! naming the file and line.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use sim_server::controller::N_FEATURES;
use sim_server::dataset::{columns, Sidecar, FORMAT_VERSION, SIDECAR};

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

/// Reads the sidecar of `dir`, checking it describes a dataset this build can read.
pub fn load_sidecar(dir: &Path) -> anyhow::Result<Sidecar> {
    let path = dir.join(SIDECAR);
    if !path.is_file() {
        bail!(
            "{} has no {SIDECAR}: not a dataset folder (write one with `sim-server generate` or `trainer record`)",
            dir.display()
        );
    }
    let sidecar = Sidecar::load(dir)?;
    if sidecar.format != "paint-rs transitions" || sidecar.format_version != FORMAT_VERSION {
        bail!(
            "{}: format '{}' version {}, this build reads 'paint-rs transitions' version {FORMAT_VERSION}; regenerate the dataset",
            path.display(),
            sidecar.format,
            sidecar.format_version
        );
    }
    let expected: Vec<String> = columns().into_iter().map(|c| c.name).collect();
    let found: Vec<String> = sidecar.columns.iter().map(|c| c.name.clone()).collect();
    if expected != found {
        bail!("{}: the columns differ from this build's state layout; regenerate the dataset", path.display());
    }
    Ok(sidecar)
}

/// Loads `patient`'s transitions from dataset folder `dir`.
pub fn load_patient(dir: &Path, patient: &str) -> anyhow::Result<Transitions> {
    let sidecar = load_sidecar(dir)?;
    let wanted = patient.replace('_', "#");
    let entry = sidecar.patients.iter().find(|p| p.patient == wanted).with_context(|| {
        format!(
            "{} holds no data for patient '{patient}'; it has: {}",
            dir.display(),
            sidecar.patients.iter().map(|p| p.patient.as_str()).collect::<Vec<_>>().join(", ")
        )
    })?;
    let file = dir.join(&entry.file);
    let mut rdr = csv::Reader::from_path(&file).with_context(|| format!("opening {}", file.display()))?;
    let headers = rdr.headers().with_context(|| format!("reading the header of {}", file.display()))?.clone();
    let expected = columns();
    if headers.len() != expected.len() || headers.iter().zip(&expected).any(|(h, c)| h != c.name) {
        bail!("{}: the header does not match the sidecar's columns", file.display());
    }
    let mut t = Transitions { patient: wanted, file: file.clone(), ..Default::default() };
    let state_at = 3;
    let action_at = state_at + N_FEATURES;
    let next_at = action_at + 2;
    let flags_at = next_at + N_FEATURES;
    for (row, record) in rdr.records().take(entry.rows as usize).enumerate() {
        let record = record.with_context(|| format!("{}: row {}", file.display(), row + 2))?;
        let line = record.position().map_or(row as u64 + 2, |p| p.line());
        let num = |i: usize| -> anyhow::Result<f64> {
            let text = &record[i];
            let v: f64 = text.parse().with_context(|| {
                format!("{}, line {line}: '{text}' in column {} is not a number", file.display(), expected[i].name)
            })?;
            if !v.is_finite() {
                bail!(
                    "{}, line {line}: column {} is {text}; the dataset must hold finite numbers (regenerate it)",
                    file.display(),
                    expected[i].name
                );
            }
            Ok(v)
        };
        let features = |start: usize| -> anyhow::Result<[f32; N_FEATURES]> {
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
        bail!(
            "{}: the sidecar promises {} rows but the file holds {}; the file is truncated",
            file.display(),
            entry.rows,
            t.len()
        );
    }
    Ok(t)
}
