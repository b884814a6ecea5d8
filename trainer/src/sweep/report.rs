//! `trainer sweep-report`: the results of any number of sweep folders merged by trial id
//! into `trials.csv` (one row per trial, every config value and metric) and `report.md`
//! (the tables of [`crate::sweep::tables`] and the figures of [`crate::sweep::figures`]).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use crate::evaluate::{CaseMetrics, EpisodeMetrics};
use crate::sweep::figures::figures;
use crate::sweep::results::{read_results, ResultRow, RESULTS_FILE};
use crate::sweep::tables::markdown_report;

/// Merges the rows of several sweep folders (by trial id) and writes `trials.csv` (one row
/// per trial, every config value and metric) and `report.md`.
pub fn report(dirs: &[PathBuf], out: &Path) -> anyhow::Result<Vec<ResultRow>> {
    if let Some(d) = dirs.iter().find(|d| !d.join(RESULTS_FILE).is_file()) {
        bail!("{} holds no {RESULTS_FILE}: not a sweep folder, or no trial has finished", d.display());
    }
    // one writer of `out` at a time, reading the results under it: two sweep processes that
    // share a folder end together, and the later report must hold every row
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let lock = std::fs::File::open(out).with_context(|| format!("opening {}", out.display()))?;
    lock.lock().with_context(|| format!("locking {}", out.display()))?;
    let mut rows: Vec<ResultRow> = Vec::new();
    let mut seen = BTreeSet::new();
    for d in dirs {
        for r in read_results(&d.join(RESULTS_FILE))? {
            if seen.insert(r.trial.id.clone()) {
                rows.push(r);
            }
        }
    }
    rows.sort_by_key(|r| (r.trial.sweep.clone(), r.trial.index, r.trial.id.clone()));
    let mut w = csv::Writer::from_writer(Vec::new());
    let head = [
        "sweep",
        "index",
        "id",
        "kind",
        "patient",
        "seed",
        "preference",
        "lambda",
        "label_count",
        "negated",
        "noise",
        "pid_target",
        "profile",
        "episodes",
        "days",
        "median_reward",
        "failures",
    ];
    let tail = [
        "compression_lows_p",
        "reward_model_s",
        "tune_s",
        "evaluate_s",
        "started_unix_s",
        "finished_unix_s",
        "trainer_revision",
    ];
    w.write_record(head.into_iter().chain(EpisodeMetrics::CSV_COLUMNS).chain(CaseMetrics::CSV_COLUMNS).chain(tail))?;
    let opt = |v: Option<String>| v.unwrap_or_default();
    for r in &rows {
        let t = &r.trial;
        let paint = t.paint();
        let head = [
            t.sweep.clone(),
            t.index.to_string(),
            t.id.clone(),
            t.kind_name().to_owned(),
            t.patient.clone(),
            t.seed.to_string(),
            opt(paint.map(|a| a.preference.clone())),
            opt(paint.map(|a| a.lambda.to_string())),
            opt(paint.map(|a| a.label_count.to_string())),
            opt(paint.map(|a| a.negated.to_string())),
            opt(paint.map(|a| a.noise.to_string())),
            opt(t.pid_target().map(|v| v.to_string())),
            format!("{:?}", t.train.profile).to_lowercase(),
            t.episodes.to_string(),
            t.days.to_string(),
            r.summary.reward_median.to_string(),
            r.summary.failures.to_string(),
        ];
        let tail = [
            t.sim.compression_lows.probability_per_step.to_string(),
            r.wall_s[0].to_string(),
            r.wall_s[1].to_string(),
            r.wall_s[2].to_string(),
            r.started_unix_s.to_string(),
            r.finished_unix_s.to_string(),
            r.trainer_revision.clone(),
        ];
        let cells = head.into_iter().chain(r.summary.metrics.csv_cells()).chain(r.summary.case.csv_cells());
        w.write_record(cells.chain(tail))?;
    }
    let csv_bytes = w.into_inner().context("writing trials.csv")?;
    sim_server::dataset::write_atomically(&out.join("trials.csv"), &csv_bytes)?;
    let mut md = markdown_report(&rows);
    let figs = figures(&rows, out)?;
    if !figs.is_empty() {
        md.push_str("## Figures\n\n");
        for (file, caption) in figs {
            md.push_str(&format!("![{caption}]({file})\n\n{caption}.\n\n"));
        }
    }
    sim_server::dataset::write_atomically(&out.join("report.md"), md.as_bytes())?;
    Ok(rows)
}
