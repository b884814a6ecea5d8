//! The offline dataset on disk: one CSV per cohort slot (pandas reads each in one line,
//! `pd.read_csv(path)`) and a JSON sidecar `dataset.json` describing patients, seeds,
//! config, columns and units. Transitions come in one at a time; files go out, written
//! under a `.partial` name and renamed when complete, so a crash never leaves a file that
//! looks finished.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::cohort::TransitionSink;
use crate::config::SimConfig;
use crate::controller::N_FEATURES;
use crate::csv_format::push_f64;
use crate::error::{Result, SimError};
use crate::features::feature_names;
use crate::virtual_patient::Transition;

pub use crate::atomic::{write_atomically, write_private_atomically};

/// How a generated dataset's random streams derive from its seed (the sidecar's
/// `seed_derivation`).
pub const SEED_DERIVATION: &str = "ChaCha8 per (run seed, patient row index 0-29, copy, episode, stream); streams: 1 scenario, 2 sensor, 3 bolus, 4 compression lows, 5 demonstrator; seed = splitmix64 chain (sim-server/src/rng.rs)";

/// Name of the sidecar file in a dataset folder.
pub const SIDECAR: &str = "dataset.json";
/// Write buffer per file, bytes: ~70 rows. Small enough that a cohort of thousands of
/// slots holds tens of MB rather than GB in buffers, and rows reach the file as the run
/// goes instead of all at the end.
const WRITE_BUFFER: usize = 64 << 10;
/// Version of the dataset layout; bump on any column change.
pub const FORMAT_VERSION: u32 = 1;

/// One column of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColumnInfo {
    /// Column name.
    pub name: String,
    /// Unit ("" for dimensionless or labels).
    pub unit: String,
    /// What it holds.
    pub description: String,
}

/// One slot's file in the sidecar.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PatientFile {
    /// Patient name, e.g. `adult#003`.
    pub patient: String,
    /// Copy number within the cohort.
    pub copy: u32,
    /// File name inside the dataset folder.
    pub file: String,
    /// Data rows (transitions).
    pub rows: u64,
    /// Episodes begun.
    pub episodes: u32,
    /// Episodes that ended by termination (BG out of bounds).
    pub terminated_episodes: u32,
    /// Body weight, kg.
    pub body_weight_kg: f64,
    /// Scheduled basal, U/min.
    pub basal_u_per_min: f64,
    /// Action range upper bound, U/min (the lower bound is 0).
    pub action_max_u_per_min: f64,
    /// Mean of the action column, U/min.
    pub mean_action_u_per_min: f64,
    /// Length and digest of the file, when it was written whole (`sim-server generate`):
    /// the sidecar then commits the folder (`crate::commit`), so rows are never read under
    /// another run's sidecar. Absent for a recorder's files, which grow as it runs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digest: Option<crate::commit::FileDigest>,
}

/// The sidecar: everything needed to interpret and reproduce the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// Always "paint-rs transitions".
    pub format: String,
    /// Layout version.
    pub format_version: u32,
    /// What wrote it.
    pub generator: String,
    /// Controller that chose the actions.
    pub controller: String,
    /// Run seed.
    pub seed: u64,
    /// How per-stream seeds derive from the run seed.
    pub seed_derivation: String,
    /// Requested transitions per slot.
    pub samples_per_patient: u64,
    /// Minutes per control step.
    pub step_minutes: u32,
    /// The files.
    pub patients: Vec<PatientFile>,
    /// State feature names (the `s_*` and `next_*` columns drop the prefix here).
    pub state_features: Vec<String>,
    /// Every column, in file order.
    pub columns: Vec<ColumnInfo>,
    /// Whether every transition of the run is in the files (false while recording, or
    /// when a recording was cut short; `rows` then say how far each file goes).
    pub complete: bool,
    /// The resolved simulation config.
    pub config: SimConfig,
    /// Where every value came from, for a dataset built from a person's records (`trainer
    /// dataset --nightscout`): the source files, the profile, the gaps; absent for
    /// simulated data (`config` says it all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<serde_json::Value>,
}

impl Sidecar {
    /// Reads `DIR/dataset.json`.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(SIDECAR);
        let text = std::fs::read_to_string(&path).map_err(|source| SimError::Io { path: path.clone(), source })?;
        serde_json::from_str(&text).map_err(|e| SimError::InvalidInput(format!("{}: {e}", path.display())))
    }

    /// Writes `DIR/dataset.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("sidecar serialises") + "\n";
        write_atomically(&dir.join(SIDECAR), text.as_bytes())
    }
}

/// File name of a slot's data: `adult_003.csv`, or `adult_003-copy1.csv` with copies.
pub fn slot_file_name(patient: &crate::params::PatientParams, copy: u32, copies: u32) -> String {
    if copies <= 1 {
        format!("{}.csv", patient.file_stem())
    } else {
        format!("{}-copy{copy}.csv", patient.file_stem())
    }
}

impl Sidecar {
    /// The sidecar of a run; `generator` names the writer, `controller` the policy.
    pub fn for_run(
        generator: String,
        controller: &str,
        seed: u64,
        samples_per_patient: u64,
        patients: Vec<PatientFile>,
        complete: bool,
        config: &SimConfig,
    ) -> Self {
        Self {
            format: "paint-rs transitions".into(),
            format_version: FORMAT_VERSION,
            generator,
            controller: controller.into(),
            seed,
            seed_derivation: SEED_DERIVATION.into(),
            samples_per_patient,
            step_minutes: crate::config::STEP_MINUTES,
            patients,
            state_features: feature_names().to_vec(),
            columns: columns(),
            complete,
            config: config.clone(),
            provenance: None,
        }
    }
}

fn partial_path(path: &Path) -> PathBuf {
    crate::atomic::with_suffix(path, ".partial")
}

/// The dataset's columns, in file order.
pub fn columns() -> Vec<ColumnInfo> {
    let c = |name: &str, unit: &str, description: &str| ColumnInfo {
        name: name.into(),
        unit: unit.into(),
        description: description.into(),
    };
    let unit_of = |f: &str| {
        if f.ends_with("mg_dl") {
            "mg/dL"
        } else if f.ends_with("u_per_min") {
            "U/min"
        } else if f.ends_with("_u") {
            "U"
        } else if f.ends_with("_g") {
            "g"
        } else {
            "kg"
        }
    };
    let mut out = vec![
        c("patient", "", "virtual patient name, e.g. adult#003"),
        c("episode", "", "episode number within this file, from 0"),
        c("step", "", "control step within the episode, from 0 (3 min each)"),
    ];
    for f in feature_names() {
        out.push(c(&format!("s_{f}"), unit_of(&f), "state feature before the step (SPEC §3)"));
    }
    out.push(c("action_u_per_min", "U/min", "basal action a_t held for the step"));
    out.push(c("reward", "", "Magni reward of the CGM reading after the step, -risk(CGM)"));
    for f in feature_names() {
        out.push(c(&format!("next_{f}"), unit_of(&f), "state feature after the step"));
    }
    out.extend([
        c("terminated", "", "1 if true BG left the termination bounds (no bootstrap)"),
        c("truncated", "", "1 if the episode hit its time limit or the data ends here (bootstrap)"),
        c("bg_mg_dl", "mg/dL", "true BG (Gsub = x12/Vg) after the step"),
        c("cgm_mg_dl", "mg/dL", "CGM reading after the step"),
        c("carbs_g", "g", "carbohydrate announced during the step"),
        c("insulin_u", "U", "insulin delivered during the step, basal + bolus"),
        c("bolus_u", "U", "of which meal bolus"),
    ]);
    out
}

/// Writes one slot's transitions as CSV rows.
#[derive(Debug)]
pub struct CsvTransitionWriter {
    path: PathBuf,
    /// Whether the file is written under `.partial` and renamed by `finish`.
    staged: bool,
    out: BufWriter<File>,
    patient: String,
    line: String,
    /// Rows written.
    pub rows: u64,
    /// Largest episode number seen plus one.
    pub episodes: u32,
    /// Episodes ended by termination.
    pub terminated_episodes: u32,
    /// Sum of the action column, U/min.
    pub action_sum: f64,
    /// Digest of the bytes written, for a staged file.
    hasher: Option<crate::commit::Hasher>,
}

impl CsvTransitionWriter {
    /// Creates `path` (as `path.partial` until `finish`) and writes the header.
    pub fn create(path: &Path, patient: &str) -> Result<Self> {
        Self::open(path, patient, true, WRITE_BUFFER)
    }

    /// Creates `path` under its final name, for a recorder that flushes as it goes so a
    /// crash keeps every row up to the last `flush`.
    pub fn create_streaming(path: &Path, patient: &str) -> Result<Self> {
        Self::open(path, patient, false, WRITE_BUFFER)
    }

    /// Like `create_streaming`, with a write buffer of `capacity` bytes. A writer fed whole
    /// chunks (`write_rows`) needs little: a chunk at least this large goes to the file
    /// straight from the caller's scratch buffer, which stays in cache, instead of being
    /// copied into one of thousands of buffers that do not.
    pub fn create_streaming_with_buffer(path: &Path, patient: &str, capacity: usize) -> Result<Self> {
        Self::open(path, patient, false, capacity)
    }

    fn open(path: &Path, patient: &str, staged: bool, capacity: usize) -> Result<Self> {
        let target = if staged { partial_path(path) } else { path.to_path_buf() };
        let file = File::create(&target).map_err(|source| SimError::Write { path: target.clone(), source })?;
        let mut w = Self {
            path: path.to_path_buf(),
            staged,
            out: BufWriter::with_capacity(capacity, file),
            patient: csv_field(patient),
            line: String::with_capacity(2048),
            rows: 0,
            episodes: 0,
            terminated_episodes: 0,
            action_sum: 0.0,
            hasher: staged.then(crate::commit::Hasher::default),
        };
        let header: Vec<String> = columns().into_iter().map(|c| c.name).collect();
        w.write_line(&(header.join(",") + "\n"))?;
        Ok(w)
    }

    fn target(&self) -> PathBuf {
        if self.staged {
            partial_path(&self.path)
        } else {
            self.path.clone()
        }
    }

    fn write_line(&mut self, text: &str) -> Result<()> {
        if let Some(h) = &mut self.hasher {
            h.update(text.as_bytes());
        }
        self.out.write_all(text.as_bytes()).map_err(|source| SimError::Write { path: self.target(), source })
    }

    /// Pushes every row written so far to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.out.flush().map_err(|source| SimError::Write { path: self.target(), source })
    }

    /// Flushes; a file written under its final name is done, a staged one is renamed to
    /// its commit stage (`NAME.next`, `crate::commit`) and its digest returned: the caller
    /// records it in the sidecar, writes the sidecar, then calls `crate::commit::finish`.
    pub fn finish(mut self) -> Result<Option<crate::commit::FileDigest>> {
        self.flush()?;
        let err = |source| SimError::Write { path: self.path.clone(), source };
        if self.staged {
            self.out.get_ref().sync_all().map_err(err)?;
            std::fs::rename(self.target(), crate::commit::staged_path(&self.path)).map_err(err)?;
        }
        Ok(self.hasher.map(|h| h.digest()))
    }

    /// The sidecar entry of this file.
    pub fn patient_file(
        &self,
        patient: &crate::params::PatientParams,
        copy: u32,
        action_max_u_per_min: f64,
    ) -> PatientFile {
        PatientFile {
            patient: patient.name.clone(),
            copy,
            file: self.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
            rows: self.rows,
            episodes: self.episodes,
            terminated_episodes: self.terminated_episodes,
            body_weight_kg: patient.model.body_weight_kg,
            basal_u_per_min: patient.basal_u_per_min(),
            action_max_u_per_min,
            mean_action_u_per_min: if self.rows == 0 { 0.0 } else { self.action_sum / self.rows as f64 },
            digest: None,
        }
    }
}

fn push_features(line: &mut String, features: &[f64; N_FEATURES]) {
    for &v in features {
        line.push(',');
        push_f64(line, v);
    }
}

/// One dataset row, borrowed from the engine's `Transition` or from a shared-memory
/// record (`ipc_convert::row_of_record`), so the recorder formats a record in place.
#[derive(Debug, Clone, Copy)]
pub struct Row<'a> {
    /// Episode number.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// State before the step.
    pub state: &'a [f64; N_FEATURES],
    /// Basal action applied, U/min.
    pub action_u_per_min: f64,
    /// Magni reward.
    pub reward: f64,
    /// State after the step.
    pub next_state: &'a [f64; N_FEATURES],
    /// The episode ended here.
    pub terminated: bool,
    /// The episode (or the data) was cut here.
    pub truncated: bool,
    /// The raw columns, in the dataset's order: true BG and CGM after the step (mg/dL),
    /// carbs announced (g), insulin delivered and of which bolus (U).
    pub raw: [f64; 5],
}

impl<'a> From<&'a Transition> for Row<'a> {
    fn from(t: &'a Transition) -> Self {
        Row {
            episode: t.episode,
            step: t.step,
            state: &t.state,
            action_u_per_min: t.action_u_per_min,
            reward: t.reward,
            next_state: &t.next_state,
            terminated: t.terminated,
            truncated: t.truncated,
            raw: [t.bg_mg_dl, t.cgm_mg_dl, t.carbs_g, t.insulin_u, t.bolus_u],
        }
    }
}

impl CsvTransitionWriter {
    /// Appends one row.
    pub fn write_row(&mut self, t: Row<'_>) -> Result<()> {
        let mut line = std::mem::take(&mut self.line);
        let result = self.write_rows([t], &mut line);
        self.line = line;
        result
    }

    /// Appends `rows`, formatted into `scratch` and written in one go. A caller that
    /// writes many files passes the same scratch to each, so the text is formatted into
    /// memory that stays in cache.
    pub fn write_rows<'a>(&mut self, rows: impl IntoIterator<Item = Row<'a>>, scratch: &mut String) -> Result<()> {
        scratch.clear();
        // the action sum accumulates row by row, in the same order as ever (a float sum
        // taken per chunk would round differently from the in-process dataset's)
        let (mut written, mut episodes, mut terminated, mut action) = (0, self.episodes, 0, self.action_sum);
        for t in rows {
            push_row(scratch, &self.patient, t);
            written += 1;
            episodes = episodes.max(t.episode + 1);
            terminated += u32::from(t.terminated);
            action += t.action_u_per_min;
        }
        self.write_line(scratch)?;
        // counted once written, so a sidecar never claims rows that failed to reach the file
        self.rows += written;
        self.episodes = episodes;
        self.terminated_episodes += terminated;
        self.action_sum = action;
        Ok(())
    }
}

/// `text` as one CSV field, quoted by the `csv` crate's rules where it must be (a comma, a
/// quote or a line break in it); unchanged otherwise.
pub fn csv_field(text: &str) -> String {
    let mut w =
        csv::WriterBuilder::new().has_headers(false).terminator(csv::Terminator::Any(b'\n')).from_writer(vec![]);
    w.write_field(text).and_then(|()| w.write_record(None::<&[u8]>)).expect("a write to memory");
    let bytes = w.into_inner().expect("a flush to memory");
    let field = String::from_utf8(bytes).expect("UTF-8 in, UTF-8 out");
    field.strip_suffix('\n').unwrap_or(&field).to_owned()
}

/// Formats `t` of `patient` (a CSV field, quoted where it must be) onto `line`.
fn push_row(line: &mut String, patient: &str, t: Row<'_>) {
    line.push_str(patient);
    line.push(',');
    line.push_str(&t.episode.to_string());
    line.push(',');
    line.push_str(&t.step.to_string());
    push_features(line, t.state);
    for v in [t.action_u_per_min, t.reward] {
        line.push(',');
        push_f64(line, v);
    }
    push_features(line, t.next_state);
    line.push_str(if t.terminated { ",1" } else { ",0" });
    line.push_str(if t.truncated { ",1" } else { ",0" });
    for v in t.raw {
        line.push(',');
        push_f64(line, v);
    }
    line.push('\n');
}

impl TransitionSink for CsvTransitionWriter {
    fn record(&mut self, t: &Transition) -> Result<()> {
        self.write_row(Row::from(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patient_name_is_quoted_where_csv_needs_it_and_reads_back() {
        assert_eq!(csv_field("adult#003"), "adult#003");
        assert_eq!(csv_field("Doe, J"), "\"Doe, J\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        let tmp = tempfile::tempdir().expect("tmp");
        let path = tmp.path().join("doe.csv");
        let mut w = CsvTransitionWriter::create_streaming(&path, "Doe, J").expect("create");
        let state = [0.0f64; crate::controller::N_FEATURES];
        let row = Row {
            episode: 0,
            step: 0,
            state: &state,
            action_u_per_min: 0.01,
            reward: -1.5,
            next_state: &state,
            terminated: false,
            truncated: true,
            raw: [120.0, 121.0, 0.0, 0.01, 0.0],
        };
        w.write_row(row).expect("row");
        w.finish().expect("finish");
        let mut r = csv::Reader::from_path(&path).expect("read");
        let record = r.records().next().expect("a row").expect("csv");
        assert_eq!(&record[0], "Doe, J");
        assert_eq!(record.len(), columns().len());
    }

    #[test]
    fn a_write_removes_only_its_own_paths_stale_partials() {
        let tmp = tempfile::tempdir().expect("tmp");
        let path = tmp.path().join("a.json");
        let days_ago = std::time::SystemTime::now() - std::time::Duration::from_secs(2 * 24 * 3600);
        let hours_ago = std::time::SystemTime::now() - std::time::Duration::from_secs(2 * 3600);
        let make = |name: &str, modified: Option<std::time::SystemTime>| {
            let p = tmp.path().join(name);
            let f = std::fs::File::create(&p).expect("partial");
            if let Some(t) = modified {
                f.set_modified(t).expect("mtime");
            }
            p
        };
        let stale = make("a.json.123-4-000000005.partial", Some(days_ago));
        let live = make("a.json.123-5-000000006.partial", None);
        let paused = make("a.json.123-6-000000007.partial", Some(hours_ago));
        let not_ours = make("a.json.notes.partial", Some(days_ago));
        let other_path = make("b.json.123-4-000000005.partial", Some(days_ago));
        write_atomically(&path, b"{}").expect("write");
        assert_eq!(std::fs::read(&path).expect("written"), b"{}");
        assert!(!stale.exists(), "a killed writer's day-old temporary file goes");
        for kept in [&live, &paused, &not_ours, &other_path] {
            assert!(kept.exists(), "{} stays", kept.display());
        }
    }
}
