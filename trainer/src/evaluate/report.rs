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
    let flagged: Vec<String> = summaries.iter().filter_map(unsafe_reason).collect();
    if !flagged.is_empty() {
        let _ = writeln!(
            s,
            "\n**Unsafe in this evaluation** (an episode ended early, or the median time below 70 mg/dL above the 2019 consensus's {TBR_LIMIT_PCT} %): {}. Do not dose with such a policy: the training's losses do not reveal it, only the closed loop does, and a smaller λ keeps a tuned policy closer to π_priori.",
            flagged.join("; ")
        );
    }
    s
}

/// The consensus's limit on time below range (< 70 mg/dL), %.
pub const TBR_LIMIT_PCT: f64 = 4.0;

/// Why `p` is unsafe in its evaluation (a failed episode, or a median TBR above
/// [`TBR_LIMIT_PCT`]), or `None`.
pub fn unsafe_reason(p: &PolicySummary) -> Option<String> {
    let tbr = p.metrics.tbr_pct;
    match (p.failures > 0, tbr > TBR_LIMIT_PCT) {
        (false, false) => None,
        (true, _) => Some(format!("{}: {} of {} episodes failed, TBR {tbr:.1} %", p.policy, p.failures, p.episodes)),
        (false, true) => Some(format!("{}: TBR {tbr:.1} %", p.policy)),
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(policy: &str, failures: usize, tbr_pct: f64) -> PolicySummary {
        PolicySummary {
            policy: policy.into(),
            episodes: 5,
            failures,
            reward_median: -20_000.0,
            reward_min: -21_000.0,
            reward_max: -19_000.0,
            metrics: EpisodeMetrics { tbr_pct, ..Default::default() },
            case: CaseMetrics::default(),
        }
    }

    #[test]
    fn a_policy_that_fails_an_episode_or_passes_the_tbr_limit_is_named_unsafe() {
        let safe = [summary("prior", 0, 0.0), summary("tuned λ=1", 0, 4.0)];
        assert!(!markdown("t", &safe).contains("Unsafe"), "TBR at the limit is not above it");
        let md = markdown("t", &[safe[0].clone(), summary("tuned λ=25", 4, 15.0), summary("PID (target 100)", 0, 5.7)]);
        assert!(
            md.contains("**Unsafe in this evaluation**")
                && md.contains("tuned λ=25: 4 of 5 episodes failed, TBR 15.0 %; PID (target 100): TBR 5.7 %."),
            "{md}"
        );
        assert!(!md.contains("prior:"), "{md}");
    }
}
