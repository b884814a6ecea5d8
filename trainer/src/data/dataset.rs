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
    #[error("{path}: {problem}; the columns differ from this build's state layout; regenerate the dataset")]
    Columns {
        /// The sidecar.
        path: PathBuf,
        /// Which column is missing, repeated or unknown.
        problem: String,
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
    /// The file is not the one its sidecar describes (or cannot be read).
    #[error("{path}: {problem}")]
    Committed {
        /// The file.
        path: PathBuf,
        /// What does not match.
        problem: String,
    },
    /// The header is not the sidecar's columns.
    #[error("{path}, line 1: {problem}; the header must name each of the sidecar's columns once (in any order)")]
    Header {
        /// The file.
        path: PathBuf,
        /// Which column is missing, repeated or unknown.
        problem: String,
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
    #[error("{path}: its sidecar ({SIDECAR}) promises {promised} rows but the file holds {found}; the file is truncated, or the sidecar is not its own")]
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
    /// UTC epoch ms of each row's state, for a dataset built from real records (`trainer
    /// dataset`: its sidecar lists each episode's start); empty for simulated data.
    pub state_time_utc_ms: Vec<i64>,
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

    /// The rows in `range` (a time-ordered split: the stretch learnt from, the stretch judged
    /// on), with the same patient and file.
    pub fn rows(&self, range: std::ops::Range<usize>) -> Self {
        let cut = |v: &[f32]| v[range.clone()].to_vec();
        Self {
            patient: self.patient.clone(),
            file: self.file.clone(),
            episode: self.episode[range.clone()].to_vec(),
            step: self.step[range.clone()].to_vec(),
            state: self.state[range.clone()].to_vec(),
            action: cut(&self.action),
            reward: cut(&self.reward),
            next_state: self.next_state[range.clone()].to_vec(),
            terminated: self.terminated[range.clone()].to_vec(),
            truncated: self.truncated[range.clone()].to_vec(),
            cgm_mg_dl: cut(&self.cgm_mg_dl),
            carbs_g: cut(&self.carbs_g),
            bolus_u: cut(&self.bolus_u),
            state_time_utc_ms: self.state_time_utc_ms.get(range).map(<[i64]>::to_vec).unwrap_or_default(),
        }
    }
}

/// A dataset's transitions for one patient with what its sidecar says about them: the
/// action range, the run seed and the simulation config (what every learning stage needs).
pub struct PatientData {
    /// The transitions.
    pub transitions: Transitions,
    /// Action range.
    pub action: ActionRange,
    /// The patient's scheduled basal, U/min (the sidecar's; for records, the daily mean of
    /// the profile in force at the first reading).
    pub basal_u_per_min: f64,
    /// For a dataset built from records, the scheduled basal over time (the profile in
    /// force, its switches and time zone); `None` for simulated data, whose scheduled basal
    /// is `basal_u_per_min` at every step.
    pub basal_schedule: Option<BasalSchedule>,
    /// The dataset's run seed.
    pub data_seed: u64,
    /// The data's simulation config.
    pub sim: sim_server::SimConfig,
    /// Folder.
    pub dir: PathBuf,
}

impl PatientData {
    /// The same patient's facts with only the transitions in `range` (a held-out split).
    pub fn rows(&self, range: std::ops::Range<usize>) -> PatientData {
        PatientData {
            transitions: self.transitions.rows(range),
            action: self.action,
            basal_u_per_min: self.basal_u_per_min,
            basal_schedule: self.basal_schedule.clone(),
            data_seed: self.data_seed,
            sim: self.sim.clone(),
            dir: self.dir.clone(),
        }
    }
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
        basal_u_per_min: entry.basal_u_per_min,
        basal_schedule: basal_schedule(dir, &sidecar)?,
        data_seed: sidecar.seed,
        sim: sidecar.config,
        dir: dir.to_path_buf(),
        transitions,
    })
}

/// The provenance key of a records dataset's scheduled basal: `[[UTC ms, U/min], …]`.
pub const BASAL_SCHEDULE_KEY: &str = "scheduled_basal_changes_utc_ms_u_per_min";

/// A scheduled basal over time: the rate of each change point holds until the next (before
/// the first, the first's rate), U/min.
#[derive(Debug, Clone, PartialEq)]
pub struct BasalSchedule {
    changes: Vec<(i64, f64)>,
}

impl BasalSchedule {
    /// A schedule from its change points: at least one, times strictly ascending, rates
    /// finite and ≥ 0.
    pub fn new(changes: Vec<(i64, f64)>) -> std::result::Result<Self, String> {
        if changes.is_empty() {
            return Err("a basal schedule needs at least one rate".into());
        }
        if let Some(w) = changes.windows(2).find(|w| w[1].0 <= w[0].0) {
            return Err(format!("its change times are not ascending ({} then {})", w[0].0, w[1].0));
        }
        if let Some(&(ms, rate)) = changes.iter().find(|(_, r)| !(r.is_finite() && *r >= 0.0)) {
            return Err(format!("its rate at {ms} ms is {rate}, not a basal rate"));
        }
        Ok(Self { changes })
    }

    /// The change points, (UTC ms, U/min).
    pub fn changes(&self) -> &[(i64, f64)] {
        &self.changes
    }

    /// The scheduled basal at `ms`, U/min.
    pub fn at(&self, ms: i64) -> f64 {
        let k = self.changes.partition_point(|&(t, _)| t <= ms);
        self.changes[k.saturating_sub(1)].1
    }
}

/// The scheduled basal a records dataset's sidecar lists ([`BASAL_SCHEDULE_KEY`]); `None`
/// for simulated data and for records datasets written before it was listed.
fn basal_schedule(dir: &Path, sidecar: &Sidecar) -> Result<Option<BasalSchedule>> {
    let Some(list) = sidecar.provenance.as_ref().and_then(|p| p.get(BASAL_SCHEDULE_KEY)) else {
        return Ok(None);
    };
    let bad = |problem: String| DatasetError::Committed {
        path: dir.join(SIDECAR),
        problem: format!("its provenance's {BASAL_SCHEDULE_KEY} {problem}"),
    };
    let changes = list
        .as_array()
        .ok_or_else(|| bad("is not a list".into()))?
        .iter()
        .map(|pair| match pair.as_array().map(Vec::as_slice) {
            Some([t, r]) => t.as_i64().zip(r.as_f64()),
            _ => None,
        })
        .collect::<Option<Vec<(i64, f64)>>>()
        .ok_or_else(|| bad("holds an entry that is not [UTC ms, U/min]".into()))?;
    BasalSchedule::new(changes).map(Some).map_err(bad)
}

/// The UTC start of each episode, for a dataset built from real records.
fn episode_starts_utc_ms(sidecar: &Sidecar) -> Option<Vec<i64>> {
    let list = sidecar.provenance.as_ref()?.get("episode_starts_utc_ms")?.as_array()?;
    list.iter().map(serde_json::Value::as_i64).collect()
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
    let found: Vec<&str> = sidecar.columns.iter().map(|c| c.name.as_str()).collect();
    if let Err(problem) = column_positions(&found) {
        return Err(DatasetError::Columns { path, problem });
    }
    Ok(sidecar)
}

/// Where each of this build's columns ([`columns`]) sits in `names` (a header or the
/// sidecar's list), in any order; a missing, repeated or unknown column is named.
fn column_positions(names: &[&str]) -> std::result::Result<Vec<usize>, String> {
    let expected = columns();
    let mut at = vec![usize::MAX; expected.len()];
    for (i, name) in names.iter().enumerate() {
        let k = expected.iter().position(|c| c.name == *name).ok_or_else(|| {
            format!("column '{}' is not one this build reads", name.chars().take(60).collect::<String>())
        })?;
        if at[k] != usize::MAX {
            return Err(format!("column '{name}' appears twice"));
        }
        at[k] = i;
    }
    match at.iter().position(|&i| i == usize::MAX) {
        Some(k) => Err(format!("column '{}' is missing", expected[k].name)),
        None => Ok(at),
    }
}

/// A CGM reading's physical range, mg/dL: SPEC's episodes end outside [10, 1000] mg/dL,
/// and sensors report 39–500.
const CGM_RANGE: (f64, f64, &str) = (10.0, 1000.0, "mg/dL");
/// A step's carbohydrate, g (no meal is larger).
const CARBS_RANGE: (f64, f64, &str) = (0.0, 1000.0, "g");
/// A step's bolus, U (pumps stop at 25–35 U a bolus).
const BOLUS_RANGE: (f64, f64, &str) = (0.0, 100.0, "U");
/// An insulin rate, U/min (a whole bolus's range delivered in one minute).
const RATE_RANGE: (f64, f64, &str) = (0.0, 100.0, "U/min");
/// Insulin on board, U.
const IOB_RANGE: (f64, f64, &str) = (0.0, 1000.0, "U");
/// A body weight, kg (as `--weight-kg` takes it).
const WEIGHT_RANGE: (f64, f64, &str) = (10.0, 300.0, "kg");

/// The physical range of the state feature `name` (one of
/// `sim_server::features::feature_names`), read from its unit: the CGM and its window
/// means in mg/dL, the insulin window means and the scheduled basal in U/min, insulin and
/// carbohydrate on board, the body weight.
fn feature_range(name: &str) -> (f64, f64, &'static str) {
    match name {
        "iob_u" => IOB_RANGE,
        "cob_g" => CARBS_RANGE,
        "body_weight_kg" => WEIGHT_RANGE,
        n if n.ends_with("_mg_dl") => CGM_RANGE,
        n if n.ends_with("_u_per_min") => RATE_RANGE,
        n => panic!("the state feature {n} of this build has no physical range"),
    }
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
    // a whole-written file is the one its sidecar committed (or its staged next version)
    let bytes = sim_server::commit::read_verified(&file, entry.digest.as_ref()).map_err(|problem| {
        let problem = if file.is_file() {
            problem
        } else {
            format!("listed for {} in {}, {problem}", entry.patient, dir.join(SIDECAR).display())
        };
        DatasetError::Committed { path: file.clone(), problem }
    })?;
    let (mut t, terminated_episodes) = read_rows(&bytes, entry, &file, wanted)?;
    if (t.len() as u64) < entry.rows {
        return Err(DatasetError::Truncated { path: file, promised: entry.rows, found: t.len() });
    }
    if let Some(starts) = episode_starts_utc_ms(sidecar) {
        t.state_time_utc_ms =
            state_times(&t, &starts, sidecar.step_minutes).ok_or_else(|| DatasetError::Committed {
                path: dir.join(SIDECAR),
                problem: format!(
                    "its provenance lists {} episode starts, fewer than the file's episodes",
                    starts.len()
                ),
            })?;
    }
    let episodes = t.episode.last().map_or(0, |e| e + 1);
    if !t.is_empty() && (episodes, terminated_episodes) != (entry.episodes, entry.terminated_episodes) {
        return Err(DatasetError::Cell {
            path: file,
            line: t.len() as u64 + 1,
            problem: format!(
                "the file's {} rows hold {episodes} episodes, {terminated_episodes} of them terminated, but the sidecar says {} and {}; the file or its sidecar was changed",
                t.len(),
                entry.episodes,
                entry.terminated_episodes
            ),
        });
    }
    Ok((entry, t))
}

/// Each state's time (UTC ms) from its episode's start in `starts` and its step; `None`
/// when `starts` lists fewer episodes than `t` holds.
fn state_times(t: &Transitions, starts: &[i64], step_minutes: u32) -> Option<Vec<i64>> {
    let step_ms = i64::from(step_minutes) * 60_000;
    t.episode.iter().zip(&t.step).map(|(&e, &s)| starts.get(e as usize).map(|t0| t0 + i64::from(s) * step_ms)).collect()
}

/// Where each column the reader needs sits in a dataset file's header.
struct Columns {
    state: Vec<usize>,
    next: Vec<usize>,
    /// The physical range of each state feature, in their order.
    ranges: Vec<(f64, f64, &'static str)>,
    patient: usize,
    episode: usize,
    step: usize,
    action: usize,
    reward: usize,
    terminated: usize,
    truncated: usize,
    cgm: usize,
    carbs: usize,
    bolus: usize,
}

impl Columns {
    /// The positions in the header `names` of `file`.
    fn find(names: &[&str], file: &Path) -> Result<Self> {
        let at =
            column_positions(names).map_err(|problem| DatasetError::Header { path: file.to_path_buf(), problem })?;
        let ours = columns();
        let col = |name: &str| at[ours.iter().position(|c| c.name == name).expect("a column of this build")];
        let features = sim_server::features::feature_names();
        Ok(Self {
            state: features.iter().map(|f| col(&format!("s_{f}"))).collect(),
            next: features.iter().map(|f| col(&format!("next_{f}"))).collect(),
            ranges: features.iter().map(|f| feature_range(f)).collect(),
            patient: col("patient"),
            episode: col("episode"),
            step: col("step"),
            action: col("action_u_per_min"),
            reward: col("reward"),
            terminated: col("terminated"),
            truncated: col("truncated"),
            cgm: col("cgm_mg_dl"),
            carbs: col("carbs_g"),
            bolus: col("bolus_u"),
        })
    }
}

/// One row of a dataset file being read: its cells as the types the columns hold, each
/// error naming the file, the line and the column.
struct Cells<'r> {
    record: &'r csv::StringRecord,
    names: &'r [&'r str],
    file: &'r Path,
    line: u64,
}

impl Cells<'_> {
    fn error(&self, problem: String) -> DatasetError {
        DatasetError::Cell { path: self.file.to_path_buf(), line: self.line, problem }
    }

    /// A finite number.
    fn num(&self, i: usize) -> Result<f64> {
        let text = &self.record[i];
        let v: f64 = text
            .parse()
            .map_err(|e| self.error(format!("'{text}' in column {} is not a number: {e}", self.names[i])))?;
        if !v.is_finite() {
            return Err(self.error(format!(
                "column {} is {text}; the dataset must hold finite numbers (regenerate it)",
                self.names[i]
            )));
        }
        Ok(v)
    }

    /// A whole number ≥ 0.
    fn count(&self, i: usize) -> Result<u32> {
        let text = &self.record[i];
        text.parse().map_err(|_| self.error(format!("'{text}' in column {} is not a whole number ≥ 0", self.names[i])))
    }

    /// 0 or 1.
    fn flag(&self, i: usize) -> Result<bool> {
        match &self.record[i] {
            "0" => Ok(false),
            "1" => Ok(true),
            text => Err(self.error(format!("'{text}' in column {} is not 0 or 1", self.names[i]))),
        }
    }

    /// The state features in columns `at`, each within its physical range in `ranges`.
    fn features(&self, at: &[usize], ranges: &[(f64, f64, &str)]) -> Result<[f32; N_FEATURES]> {
        let mut f = [0.0f32; N_FEATURES];
        for ((v, &i), &range) in f.iter_mut().zip(at).zip(ranges) {
            *v = self.within(i, range)? as f32;
        }
        Ok(f)
    }

    /// A number within its physical range `(low, high, unit)`.
    fn within(&self, i: usize, (low, high, unit): (f64, f64, &str)) -> Result<f64> {
        let v = self.num(i)?;
        if !(low..=high).contains(&v) {
            return Err(self.error(format!(
                "column {} is {v} {unit}, outside its physical range [{low}, {high}]; fix the row or regenerate the dataset",
                self.names[i]
            )));
        }
        Ok(v)
    }
}

/// The first `entry.rows` rows of the CSV `bytes` (the file `file`, patient `patient`),
/// checked cell by cell and for the episodes' order; and how many episodes terminated.
fn read_rows(
    bytes: &[u8],
    entry: &sim_server::dataset::PatientFile,
    file: &Path,
    patient: String,
) -> Result<(Transitions, u32)> {
    let csv_error = |what, source| DatasetError::Csv { what, path: file.to_path_buf(), source };
    let mut rdr = csv::Reader::from_reader(bytes);
    let headers = rdr.headers().map_err(|e| csv_error("reading the header of", e))?.clone();
    let names: Vec<&str> = headers.iter().collect();
    let col = Columns::find(&names, file)?;
    let mut t = Transitions { patient, file: file.to_path_buf(), ..Default::default() };
    let mut ended = true; // whether the previous row ended its episode
    let mut terminated_episodes = 0u32;
    for (row, record) in rdr.records().take(entry.rows as usize).enumerate() {
        let record = record.map_err(|e| csv_error("reading", e))?;
        let line = record.position().map_or(row as u64 + 2, |p| p.line());
        let cells = Cells { record: &record, names: &names, file, line };
        if record[col.patient] != t.patient {
            return Err(cells.error(format!(
                "the row is patient '{}', but the sidecar lists this file as {}'s",
                &record[col.patient], t.patient
            )));
        }
        let (episode, step) = (cells.count(col.episode)?, cells.count(col.step)?);
        let expected = match (t.episode.last(), t.step.last()) {
            (None, _) | (_, None) => (0, 0),
            (Some(&e), Some(_)) if ended => (e + 1, 0),
            (Some(&e), Some(&s)) => (e, s + 1),
        };
        if (episode, step) != expected {
            let why = if ended && !t.is_empty() { "the previous row ended its episode" } else { "rows are in order" };
            return Err(cells.error(format!(
                "episode {episode} step {step}, but episode {} step {} comes next ({why}); rows missing, repeated or out of order",
                expected.0, expected.1
            )));
        }
        let action = cells.num(col.action)?;
        if !(0.0..=entry.action_max_u_per_min * (1.0 + 1e-6)).contains(&action) {
            return Err(cells.error(format!(
                "action_u_per_min {action} is outside the dataset's action range [0, {}] (its sidecar)",
                entry.action_max_u_per_min
            )));
        }
        let (terminated, truncated) = (cells.flag(col.terminated)?, cells.flag(col.truncated)?);
        ended = terminated || truncated;
        terminated_episodes += u32::from(terminated);
        t.episode.push(episode);
        t.step.push(step);
        t.state.push(cells.features(&col.state, &col.ranges)?);
        t.action.push(action as f32);
        t.reward.push(cells.num(col.reward)? as f32);
        t.next_state.push(cells.features(&col.next, &col.ranges)?);
        t.terminated.push(terminated);
        t.truncated.push(truncated);
        t.cgm_mg_dl.push(cells.within(col.cgm, CGM_RANGE)? as f32);
        t.carbs_g.push(cells.within(col.carbs, CARBS_RANGE)? as f32);
        t.bolus_u.push(cells.within(col.bolus, BOLUS_RANGE)? as f32);
    }
    Ok((t, terminated_episodes))
}

#[cfg(test)]
mod tests {
    use super::BasalSchedule;

    #[test]
    fn each_feature_has_the_range_of_its_unit() {
        use super::{feature_range, CARBS_RANGE, CGM_RANGE, IOB_RANGE, RATE_RANGE, WEIGHT_RANGE};
        let names = sim_server::features::feature_names();
        assert_eq!(names.len(), sim_server::controller::N_FEATURES);
        // every feature of this build has one (a new one without a unit would panic here)
        let ranges: Vec<_> = names.iter().map(|n| feature_range(n)).collect();
        let count = |r| ranges.iter().filter(|&&x| x == r).count();
        assert_eq!(count(CGM_RANGE), 9, "the CGM now and its eight window means");
        assert_eq!(count(RATE_RANGE), 9, "the eight insulin window means and the scheduled basal");
        assert_eq!([count(IOB_RANGE), count(CARBS_RANGE), count(WEIGHT_RANGE)], [1, 1, 1]);
        assert_eq!(feature_range("body_weight_kg"), WEIGHT_RANGE);
        assert_eq!(feature_range("cob_g"), CARBS_RANGE);
    }

    #[test]
    fn a_basal_schedule_holds_each_rate_until_the_next_change() {
        let s = BasalSchedule::new(vec![(1_000, 0.01), (2_000, 0.02), (3_000, 0.0)]).expect("schedule");
        let rates: Vec<f64> = [0, 999, 1_000, 1_999, 2_000, 2_999, 3_000, i64::MAX].map(|ms| s.at(ms)).to_vec();
        assert_eq!(rates, [0.01, 0.01, 0.01, 0.01, 0.02, 0.02, 0.0, 0.0]);
        assert!(BasalSchedule::new(vec![]).is_err());
        let e = BasalSchedule::new(vec![(2_000, 0.01), (2_000, 0.02)]).expect_err("not ascending");
        assert!(e.contains("ascending"), "{e}");
        let e = BasalSchedule::new(vec![(0, f64::NAN)]).expect_err("NaN");
        assert!(e.contains("not a basal rate"), "{e}");
        assert!(BasalSchedule::new(vec![(0, -0.01)]).is_err());
    }
}
