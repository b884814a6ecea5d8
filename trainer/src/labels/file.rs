//! The labels file: one row per labelled sample (`patient,episode,step,reward`, and a UTC
//! `time` column before `reward` for imported records), the unlabelled samples absent.
//! Written by `trainer label` (simulated feedback) and by the sketch tool; read back with
//! every value checked, errors naming the file and line; joined to a dataset's rows for the
//! reward model.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use sim_server::dataset::write_private_atomically;

use crate::data::Transitions;

/// What can be wrong with a labels file; each message names the file (and line) and the fix.
#[derive(Debug, thiserror::Error)]
pub enum LabelsError {
    /// The file cannot be opened or read as CSV.
    #[error("{what} {path}: {source}")]
    Csv {
        /// What was being done.
        what: String,
        /// The file.
        path: PathBuf,
        /// The CSV error.
        source: csv::Error,
    },
    /// A required column is missing.
    #[error("{path}: missing column '{column}'; a labels file has patient,episode,step,reward")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: &'static str,
    },
    /// A bad value on a line.
    #[error("{path}, line {line}: {problem}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        problem: String,
    },
    /// A column named twice in the header.
    #[error("{path}: {problem}")]
    Header {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// Only a header.
    #[error("{path}: no labels after the header")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// Labels of another patient than the dataset's.
    #[error("{path}: labels for patient {found}, but the dataset is {expected}'s; label this patient's data")]
    OtherPatient {
        /// The file.
        path: PathBuf,
        /// The patient in the file.
        found: String,
        /// The dataset's patient.
        expected: String,
    },
    /// A label for a step the dataset does not hold.
    #[error("{path}: a label for episode {episode} step {step}, which {dataset} does not hold; the labels belong to another dataset")]
    NotInDataset {
        /// The file.
        path: PathBuf,
        /// Episode.
        episode: u32,
        /// Step.
        step: u32,
        /// The dataset file.
        dataset: PathBuf,
    },
    /// A labelling request that cannot be met (counts, faults, more labels than rows).
    #[error("{0}")]
    Request(String),
    /// The file cannot be written.
    #[error("saving the labels to {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The error.
        source: sim_server::SimError,
    },
}

/// Result of the labels-file functions.
pub type Result<T> = std::result::Result<T, LabelsError>;

/// One label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// Patient name.
    pub patient: String,
    /// Episode.
    pub episode: u32,
    /// Step within the episode.
    pub step: u32,
    /// UTC time of the sample (ISO 8601) for imported records; `None` for simulated ones.
    pub time: Option<String>,
    /// Reward label in [−1, 1] (label noise may push simulated labels beyond).
    pub reward: f32,
}

/// Writes `rows` to `path` atomically; `with_time` adds the `time` column (imported records).
pub fn write_labels(path: &Path, with_time: bool, rows: &[LabelRow]) -> Result<()> {
    let mut text =
        String::from(if with_time { "patient,episode,step,time,reward\n" } else { "patient,episode,step,reward\n" });
    for l in rows {
        // with the column, a row without a time keeps an empty cell (read back as no time)
        let time = if with_time { format!("{},", l.time.as_deref().unwrap_or("")) } else { String::new() };
        let patient = sim_server::dataset::csv_field(&l.patient);
        text.push_str(&format!("{patient},{},{},{time}{}\n", l.episode, l.step, l.reward));
    }
    write_private_atomically(path, text.as_bytes())
        .map_err(|source| LabelsError::Write { path: path.to_path_buf(), source })
}

/// Reads a labels file (with or without its `time` column); `allow_outside_unit` accepts
/// values beyond [−1, 1] (simulated label noise), otherwise they are an error.
pub fn read_labels(path: &Path, allow_outside_unit: bool) -> Result<Vec<LabelRow>> {
    let csv_error = |what: String| move |source| LabelsError::Csv { what, path: path.to_path_buf(), source };
    let mut rdr = csv::Reader::from_path(path).map_err(csv_error("opening".into()))?;
    let headers = rdr.headers().map_err(csv_error("reading the header of".into()))?.clone();
    let find = |column: &str| {
        sim_server::csv_format::column_position(&headers, column)
            .map_err(|problem| LabelsError::Header { path: path.to_path_buf(), problem })
    };
    let col = |column: &'static str| {
        find(column)?.ok_or_else(|| LabelsError::MissingColumn { path: path.to_path_buf(), column })
    };
    let (cp, ce, cs, cr) = (col("patient")?, col("episode")?, col("step")?, col("reward")?);
    let ct = find("time")?;
    // the line of each (patient, episode, step) labelled so far: a second label for a step
    // would leave which one the reward model learns from to the order of the rows
    let mut seen: HashMap<(String, u32, u32), u64> = HashMap::new();
    let mut out = Vec::new();
    for (i, record) in rdr.records().enumerate() {
        let record = record.map_err(csv_error(format!("row {} of", i + 2)))?;
        let line = record.position().map_or(i as u64 + 2, |p| p.line());
        let bad = |problem: String| LabelsError::Line { path: path.to_path_buf(), line, problem };
        let field = |c: usize| record.get(c).unwrap_or("").trim();
        let int = |c: usize, what: &str| -> Result<u32> {
            field(c).parse().map_err(|e| bad(format!("{what} '{}' is not a whole number: {e}", field(c))))
        };
        let reward: f32 = field(cr).parse().map_err(|e| bad(format!("reward '{}' is not a number: {e}", field(cr))))?;
        if !reward.is_finite() || (!allow_outside_unit && !(-1.0..=1.0).contains(&reward)) {
            return Err(bad(format!("reward {reward} is outside [-1, 1]; labels must lie in [-1, 1]")));
        }
        let row = LabelRow {
            patient: field(cp).to_owned(),
            episode: int(ce, "episode")?,
            step: int(cs, "step")?,
            time: ct.map(|c| field(c).to_owned()).filter(|t| !t.is_empty()),
            reward,
        };
        if row.patient.is_empty() {
            return Err(bad("the patient is empty; every label names its patient".into()));
        }
        if let Some(first) = seen.insert((row.patient.clone(), row.episode, row.step), line) {
            return Err(bad(format!(
                "a second label for {} episode {} step {} (the first is on line {first}); keep one",
                row.patient, row.episode, row.step
            )));
        }
        out.push(row);
    }
    if out.is_empty() {
        return Err(LabelsError::Empty { path: path.to_path_buf() });
    }
    Ok(out)
}

/// The rows of `t` that `labels` (read from `file`) label, and their values in the same
/// order; a label for another patient or for a step the dataset does not hold is an error
/// naming the file.
///
/// Labels with a UTC `time` (drawn on imported records, whose grid numbers its samples
/// differently from a dataset built from the same records) join by time to the rows of a
/// dataset that knows its rows' times (`trainer dataset`); a label on a sample that is no
/// row's state there (a stretch left out, an episode's last reading) is not used, and the
/// count is said on stderr. Such labels against a dataset without row times are an error.
pub fn join_to_rows(t: &Transitions, labels: &[LabelRow], file: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    if labels.iter().any(|l| l.time.is_some()) {
        return join_by_time(t, labels, file);
    }
    let index: HashMap<(u32, u32), usize> =
        t.episode.iter().zip(&t.step).enumerate().map(|(r, (&e, &s))| ((e, s), r)).collect();
    let mut rows = Vec::with_capacity(labels.len());
    let mut values = Vec::with_capacity(labels.len());
    for l in labels {
        same_patient(t, l, file)?;
        let Some(&r) = index.get(&(l.episode, l.step)) else {
            return Err(LabelsError::NotInDataset {
                path: file.to_path_buf(),
                episode: l.episode,
                step: l.step,
                dataset: t.file.clone(),
            });
        };
        rows.push(r);
        values.push(l.reward);
    }
    Ok((rows, values))
}

/// A label of `t`'s patient, or the error naming the file and both patients.
fn same_patient(t: &Transitions, l: &LabelRow, file: &Path) -> Result<()> {
    if l.patient == t.patient {
        return Ok(());
    }
    Err(LabelsError::OtherPatient { path: file.to_path_buf(), found: l.patient.clone(), expected: t.patient.clone() })
}

fn join_by_time(t: &Transitions, labels: &[LabelRow], file: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    if t.state_time_utc_ms.is_empty() {
        return Err(LabelsError::Request(format!(
            "{}: its labels carry UTC times (drawn on imported records), but {} does not know its rows' times; build the dataset from the same records with `trainer dataset`",
            file.display(),
            t.file.display()
        )));
    }
    let index: HashMap<i64, usize> = t.state_time_utc_ms.iter().enumerate().map(|(r, &ms)| (ms, r)).collect();
    let (mut rows, mut values, mut unused) = (Vec::new(), Vec::new(), 0usize);
    for l in labels {
        same_patient(t, l, file)?;
        let Some(time) = l.time.as_deref() else {
            return Err(LabelsError::Request(format!(
                "{}: a label for episode {} step {} has no time while others do; relabel it on the sketch page",
                file.display(),
                l.episode,
                l.step
            )));
        };
        let ms = crate::data::nightscout::parse_iso_utc_ms(time).ok_or_else(|| {
            LabelsError::Request(format!("{}: time '{time}' is not an ISO 8601 UTC time", file.display()))
        })?;
        match index.get(&ms) {
            Some(&r) => {
                rows.push(r);
                values.push(l.reward);
            }
            None => unused += 1,
        }
    }
    if unused > 0 {
        tracing::warn!(
            "labels: {unused} of {} labels in {} fall on samples that are no transition's state in {} (a stretch between gaps left out, or an episode's last reading): not used",
            labels.len(),
            file.display(),
            t.file.display()
        );
    }
    if rows.is_empty() {
        return Err(LabelsError::Request(format!(
            "{}: none of its {} labels falls on a transition of {}; the labels belong to other records",
            file.display(),
            labels.len(),
            t.file.display()
        )));
    }
    Ok((rows, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(episode: u32, step: u32, time: Option<&str>, reward: f32) -> LabelRow {
        LabelRow { patient: "adult#003".into(), episode, step, time: time.map(str::to_owned), reward }
    }

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("labels.csv");
        write_labels(&path, false, &[row(0, 0, None, -1.0), row(1, 0, None, 0.5)]).expect("write");
        let back = read_labels(&path, false).expect("read");
        assert_eq!(back[1], row(1, 0, None, 0.5));
        std::fs::write(&path, "patient,episode,step,reward\nadult#003,0,0,1.5\n").expect("write");
        let e = read_labels(&path, false).expect_err("outside").to_string();
        assert!(e.contains("labels.csv, line 2") && e.contains("outside [-1, 1]"), "{e}");
        assert!(read_labels(&path, true).is_ok());
        std::fs::write(&path, "patient,episode,reward\nadult#003,0,1\n").expect("write");
        assert!(read_labels(&path, false).expect_err("column").to_string().contains("missing column 'step'"));
        std::fs::write(&path, "patient,episode,step,reward,step\nadult#003,0,1,0,1\n").expect("write");
        let e = read_labels(&path, false).expect_err("column twice").to_string();
        assert!(e.contains("labels.csv") && e.contains("'step' appears twice"), "{e}");
        std::fs::write(&path, "patient,episode,step,reward\nadult#003,0,1,0.5\nadult#003,1,1,0\nadult#003,0,1,-0.5\n")
            .expect("write");
        let e = read_labels(&path, false).expect_err("twice").to_string();
        assert!(
            e.contains("line 4") && e.contains("second label for adult#003 episode 0 step 1 (the first is on line 2)"),
            "{e}"
        );
    }

    #[test]
    fn the_time_column_is_written_and_read_back() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("labels.csv");
        let rows = [row(0, 7, Some("2024-03-01T10:21:00Z"), 0.25)];
        write_labels(&path, true, &rows).expect("write");
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text, "patient,episode,step,time,reward\nadult#003,0,7,2024-03-01T10:21:00Z,0.25\n");
        assert_eq!(read_labels(&path, false).expect("read"), rows);
        let mixed = [rows[0].clone(), row(0, 8, None, 0.5)];
        write_labels(&path, true, &mixed).expect("write a row without a time");
        assert_eq!(read_labels(&path, false).expect("read"), mixed, "an empty time cell reads back as no time");
    }

    #[test]
    fn labels_join_to_the_dataset_rows() {
        let mut t = Transitions { patient: "adult#003".into(), ..Default::default() };
        t.episode = vec![0, 0, 1];
        t.step = vec![0, 1, 0];
        let file = Path::new("l.csv");
        let (rows, values) = join_to_rows(&t, &[row(1, 0, None, 0.5), row(0, 1, None, -0.5)], file).expect("join");
        assert_eq!((rows, values), (vec![2, 1], vec![0.5, -0.5]));
        let e = join_to_rows(&t, &[row(3, 0, None, 0.5)], file).expect_err("absent").to_string();
        assert!(e.contains("episode 3 step 0"), "{e}");
        let other = LabelRow { patient: "child#004".into(), ..row(0, 0, None, 0.0) };
        assert!(join_to_rows(&t, &[other], file).expect_err("patient").to_string().contains("child#004"));
    }
}
