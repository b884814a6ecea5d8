//! The evaluation's files: `evaluation.csv` (one row per episode, the columns from the
//! metric types' own lists) and `evaluation.md` (one row per policy).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use crate::evaluate::case::CaseMetrics;
use crate::evaluate::summary::{summarize, EpisodeMetrics, EpisodeResult, PolicySummary};

/// The Markdown table of `summaries`.
pub fn markdown(title: &str, summaries: &[PolicySummary]) -> String {
    let mut s = format!("## {title}\n\nMedians over episodes; reward = Σ −Magni risk over the episode (a failed episode counts its remaining steps at the terminal risk).\n\n");
    s.push_str("| policy | episodes | failures | reward (median) | reward (min … max) | TIR % | TBR % | TAR % | CoV % | mean CGM | mean basal U/min |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for p in summaries {
        let m = &p.metrics;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.0} | {:.0} … {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.4} |",
            p.policy,
            p.episodes,
            p.failures,
            p.reward_median,
            p.reward_min,
            p.reward_max,
            m.tir_pct,
            m.tbr_pct,
            m.tar_pct,
            m.cov_pct,
            m.mean_cgm_mg_dl,
            m.mean_basal_u_per_min
        );
    }
    s
}

/// Writes `evaluation.csv` (one row per episode) and `evaluation.md` into `dir`.
pub fn write_report(dir: &Path, title: &str, results: &[EpisodeResult]) -> anyhow::Result<Vec<PolicySummary>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    let head = ["policy", "patient", "eval_seed", "episode", "steps", "failed", "reward"];
    w.write_record(
        head.into_iter().chain(EpisodeMetrics::CSV_COLUMNS).chain(["meals"]).chain(CaseMetrics::CSV_COLUMNS),
    )?;
    for r in results {
        let cells = [
            r.policy.clone(),
            r.patient.clone(),
            r.eval_seed.to_string(),
            r.episode.to_string(),
            r.steps.to_string(),
            r.failed.to_string(),
            r.reward.to_string(),
        ];
        let metrics = r.metrics.csv_cells();
        w.write_record(cells.into_iter().chain(metrics).chain([r.case.meals.to_string()]).chain(r.case.csv_cells()))?;
    }
    let bytes = w.into_inner().context("writing the evaluation CSV")?;
    sim_server::dataset::write_atomically(&dir.join("evaluation.csv"), &bytes)?;
    let summaries = summarize(results);
    sim_server::dataset::write_atomically(&dir.join("evaluation.md"), markdown(title, &summaries).as_bytes())?;
    Ok(summaries)
}
