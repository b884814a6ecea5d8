//! The PID benchmark's column across targets (SPEC §7–8), for one or more simulation
//! settings: no learning is involved, so it is a clean check of the demonstrator and the
//! bolus calculator against the paper's PID column. For each setting, patient and seed,
//! every target is evaluated on the same episodes (common random numbers); the table gives
//! the median over patients × seeds of each run's median reward beside the paper's value.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;
use sim_server::{Catalog, SimConfig};

use crate::evaluate::{evaluate, median, summarize, EvalPolicy, EVAL_SEED_OFFSET};

/// The paper's PID column (Table "BG targets"; its "none" row is the PID at 144).
pub const PAPER_PID_COLUMN: [(f64, f64); 7] = [
    (100.0, -34_490.0),
    (120.0, -28_430.0),
    (140.0, -23_320.0),
    (144.0, -20_730.0),
    (160.0, -18_100.0),
    (180.0, -25_220.0),
    (200.0, -35_940.0),
];

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct PidTableRequest {
    /// (name, config) of each simulation setting.
    pub settings: Vec<(String, SimConfig)>,
    /// Patients.
    pub patients: Vec<String>,
    /// Seeds (the evaluation run seed is `EVAL_SEED_OFFSET` + seed).
    pub seeds: Vec<u64>,
    /// PID targets, mg/dL.
    pub targets: Vec<f64>,
    /// Episodes per patient and seed.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
    /// Output folder (`pid-table.csv`, `pid-table.md`).
    pub out: PathBuf,
}

/// One (setting, patient, seed, target): the summary of its episodes.
#[derive(Debug, Clone, Serialize)]
pub struct PidRow {
    /// Setting.
    pub setting: String,
    /// Patient.
    pub patient: String,
    /// Seed.
    pub seed: u64,
    /// PID target, mg/dL.
    pub target_mg_dl: f64,
    /// Median episode reward.
    pub reward_median: f64,
    /// Episodes that terminated early.
    pub failures: usize,
    /// Median TIR, %.
    pub tir_pct: f64,
    /// Median TBR (< 70), %.
    pub tbr_pct: f64,
    /// Median TAR (> 180), %.
    pub tar_pct: f64,
    /// Median mean CGM, mg/dL.
    pub mean_cgm_mg_dl: f64,
    /// Median CoV, %.
    pub cov_pct: f64,
}

/// Evaluates every setting, patient, seed and target; writes `pid-table.csv` and
/// `pid-table.md` under `req.out` and returns the rows.
pub fn run(catalog: &Catalog, req: &PidTableRequest) -> anyhow::Result<Vec<PidRow>> {
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let policies: Vec<EvalPolicy> = req.targets.iter().map(|&t| EvalPolicy::Pid { target_mg_dl: t }).collect();
    let mut rows = Vec::new();
    for (name, sim) in &req.settings {
        for patient in &req.patients {
            for &seed in &req.seeds {
                let eval_seed = EVAL_SEED_OFFSET.wrapping_add(seed);
                let results = evaluate(catalog, sim, req.days, patient, eval_seed, req.episodes, &policies)?;
                for (s, &target) in summarize(&results).iter().zip(&req.targets) {
                    let m = &s.metrics;
                    rows.push(PidRow {
                        setting: name.clone(),
                        patient: patient.clone(),
                        seed,
                        target_mg_dl: target,
                        reward_median: s.reward_median,
                        failures: s.failures,
                        tir_pct: m.tir_pct,
                        tbr_pct: m.tbr_pct,
                        tar_pct: m.tar_pct,
                        mean_cgm_mg_dl: m.mean_cgm_mg_dl,
                        cov_pct: m.cov_pct,
                    });
                }
                tracing::info!("pid-table: {name} {patient} seed {seed} done");
            }
        }
    }
    let mut csv = csv::Writer::from_path(req.out.join("pid-table.csv"))
        .with_context(|| format!("writing {}", req.out.join("pid-table.csv").display()))?;
    for r in &rows {
        csv.serialize(r)?;
    }
    csv.flush()?;
    let md = markdown(req, &rows);
    std::fs::write(req.out.join("pid-table.md"), &md)
        .with_context(|| format!("writing {}", req.out.join("pid-table.md").display()))?;
    Ok(rows)
}

/// The paper's value at `target`, if the paper has one.
pub fn paper_value(target: f64) -> Option<f64> {
    PAPER_PID_COLUMN.iter().find(|(t, _)| (*t - target).abs() < 1e-9).map(|&(_, r)| r)
}

/// The table: per setting, the median over patients × seeds at each target beside the
/// paper's value, the residual, and the medians of the metrics; then each patient's rows.
pub fn markdown(req: &PidTableRequest, rows: &[PidRow]) -> String {
    let mut md = format!(
        "# The PID benchmark across targets\n\n{} episodes of {} days per patient and seed; patients {}; seeds {:?}. \
         Reward: median over patients × seeds of each run's median episode reward (Σ −Magni). \
         Residual: ours − the paper's.\n",
        req.episodes,
        req.days,
        req.patients.join(", "),
        req.seeds
    );
    for (name, _) in &req.settings {
        let _ = write!(
            md,
            "\n## {name}\n\n| target | reward | paper | residual | TIR % | TBR % | mean CGM | failed episodes |\n|---|---|---|---|---|---|---|---|\n"
        );
        let mut squares = Vec::new();
        for &t in &req.targets {
            let sel: Vec<&PidRow> = rows.iter().filter(|r| &r.setting == name && r.target_mg_dl == t).collect();
            let med = |f: fn(&PidRow) -> f64| median(&mut sel.iter().map(|r| f(r)).collect::<Vec<_>>());
            let reward = med(|r| r.reward_median);
            let paper = paper_value(t);
            let residual = paper.map(|p| reward - p);
            squares.extend(residual.map(|r| r * r));
            let _ = writeln!(
                md,
                "| {t} | {reward:.0} | {} | {} | {:.1} | {:.1} | {:.0} | {} |",
                paper.map_or("".into(), |p| format!("{p:.0}")),
                residual.map_or("".into(), |r| format!("{r:+.0}")),
                med(|r| r.tir_pct),
                med(|r| r.tbr_pct),
                med(|r| r.mean_cgm_mg_dl),
                sel.iter().map(|r| r.failures).sum::<usize>()
            );
        }
        if !squares.is_empty() {
            let rms = (squares.iter().sum::<f64>() / squares.len() as f64).sqrt();
            let _ = writeln!(md, "\nRMS residual over the paper's {} targets: {rms:.0}.", squares.len());
        }
        let _ = write!(
            md,
            "\n| patient | seed | target | reward | TIR % | TBR % | TAR % | mean CGM | CoV % | failed |\n|---|---|---|---|---|---|---|---|---|---|\n"
        );
        for r in rows.iter().filter(|r| &r.setting == name) {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.0} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} | {} |",
                r.patient,
                r.seed,
                r.target_mg_dl,
                r.reward_median,
                r.tir_pct,
                r.tbr_pct,
                r.tar_pct,
                r.mean_cgm_mg_dl,
                r.cov_pct,
                r.failures
            );
        }
    }
    md
}

/// Reads a setting given as `NAME` (a preset) or `NAME=FILE.toml`.
pub fn setting(spec: &str) -> anyhow::Result<(String, SimConfig)> {
    match spec.split_once('=') {
        Some((name, file)) => Ok((name.to_owned(), SimConfig::load(Path::new(file))?)),
        None => Ok((spec.to_owned(), SimConfig::preset(spec)?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_sets_each_setting_beside_the_papers_column() {
        let dir = tempfile::tempdir().expect("tmp");
        let req = PidTableRequest {
            settings: vec![setting("spec").expect("spec"), setting("paper").expect("paper")],
            patients: vec!["adult#003".into()],
            seeds: vec![0],
            targets: vec![100.0, 144.0, 150.0],
            episodes: 1,
            days: 1,
            out: dir.path().to_path_buf(),
        };
        let rows = run(&Catalog::embedded(), &req).expect("table");
        assert_eq!(rows.len(), 6);
        let reward =
            |s: &str, t: f64| rows.iter().find(|r| r.setting == s && r.target_mg_dl == t).expect("row").reward_median;
        assert_ne!(reward("spec", 144.0), reward("paper", 144.0), "the presets differ");
        assert!(reward("paper", 100.0) < 0.0 && rows.iter().all(|r| r.failures == 0));
        let md = std::fs::read_to_string(dir.path().join("pid-table.md")).expect("md");
        let line = md.lines().find(|l| l.starts_with("| 144 |")).expect("row 144");
        assert!(
            line.contains("| -20730 |") && line.contains(&format!("{:+.0}", reward("spec", 144.0) + 20730.0)),
            "{line}"
        );
        assert!(md.lines().any(|l| l.starts_with("| 150 |") && l.contains("|  |  |")), "no paper value at 150: {md}");
        assert!(md.contains("RMS residual over the paper's 2 targets"), "{md}");
        assert!(setting("nope").is_err() && setting("x=/no/such.toml").is_err());
        assert_eq!(std::fs::read_to_string(dir.path().join("pid-table.csv")).expect("csv").lines().count(), 7);
    }
}
