//! A sweep's results: each finished trial appends one JSON line — the trial and its
//! policy's evaluation summary — to `results.jsonl` (one `write` under a lock), so an
//! interrupted sweep loses only the trials in flight and a rerun skips the finished ones.

use std::collections::BTreeSet;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::Path;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use crate::evaluate::PolicySummary;
use crate::sweep::trial::Trial;

/// Results file inside a sweep folder.
pub const RESULTS_FILE: &str = "results.jsonl";

/// One result row: the trial and what its policy did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// The trial.
    pub trial: Trial,
    /// Evaluation summary of the trial's policy.
    #[serde(flatten)]
    pub summary: PolicySummary,
    /// Seconds: reward model (0 when cached), tuning, evaluation.
    pub wall_s: [f64; 3],
}

/// Appends one line to `path` with a single write under an exclusive lock.
pub fn append_line(path: &Path, line: &str) -> anyhow::Result<()> {
    let mut f = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    f.lock().with_context(|| format!("locking {}", path.display()))?;
    f.write_all(format!("{line}\n").as_bytes()).with_context(|| format!("appending to {}", path.display()))?;
    f.sync_data().with_context(|| format!("syncing {}", path.display()))?;
    Ok(())
}

/// Reads every complete row of a results file (a torn last line from a killed writer is
/// skipped).
pub fn read_results(path: &Path) -> anyhow::Result<Vec<ResultRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut rows = Vec::new();
    let n = text.lines().count();
    for (i, line) in text.lines().enumerate() {
        match serde_json::from_str::<ResultRow>(line) {
            Ok(r) => rows.push(r),
            Err(_) if i + 1 == n && !text.ends_with('\n') => {}
            Err(e) => bail!("{}, line {}: not a result row ({e})", path.display(), i + 1),
        }
    }
    Ok(rows)
}

/// The ids already in a sweep folder's results.
pub fn finished_ids(dir: &Path) -> anyhow::Result<BTreeSet<String>> {
    Ok(read_results(&dir.join(RESULTS_FILE))?.into_iter().map(|r| r.trial.id).collect())
}
