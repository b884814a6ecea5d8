//! `trainer prior-curve`: how π_priori's closed-loop reward grows with its epochs, measured
//! to choose the epoch budgets. For each patient and seed: the demonstrator's data (SPEC §2,
//! generated in process), one π_priori run with a checkpoint at each snapshot epoch (each
//! the same networks as a run of that many epochs), and the PID benchmark and every snapshot
//! evaluated in closed loop (SPEC §7). Rows go to `curve.csv` as each run finishes, so a
//! killed run loses only the runs in flight and a rerun skips the finished ones; `curve.md`
//! and one PNG per patient summarise them (median over seeds, bars from the lowest to the
//! highest seed, the PID as a line).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use sim_server::{Catalog, SimConfig};

use crate::data::demonstrator::generate_demonstrator_data;
use crate::data::load_data;
use crate::evaluate::{evaluate, evaluation_seed, summarize, EvalPolicy, PolicySummary};
use crate::learn::stages::train_prior_snapshots;
use crate::learn::TrainConfig;
use crate::sweep::plots::{robustness, Curve};
use crate::sweep::results::append_line;
use crate::sweep::tables::{lowest_highest, median};

/// What one curve measures.
#[derive(Debug, Clone)]
pub struct CurveRequest {
    /// Patients (one run per patient and seed).
    pub patients: Vec<String>,
    /// Training seeds (data, networks, batches; the evaluation seed derives from each).
    pub seeds: Vec<u64>,
    /// Epochs at which π_priori is evaluated; the largest is the runs' budget.
    pub snapshot_epochs: Vec<usize>,
    /// Demonstrator transitions per dataset.
    pub samples: u64,
    /// Evaluation episodes.
    pub episodes: u32,
    /// Days per evaluation episode.
    pub days: u32,
    /// Training config (its `prior_epochs` is replaced by the largest snapshot).
    pub config: TrainConfig,
    /// Simulation preset of the data and the evaluation (`spec` or `paper`).
    pub sim_preset: String,
    /// Output folder.
    pub out: PathBuf,
}

/// The file in the output folder naming its simulation preset: a folder's runs never mix
/// presets.
const PRESET_FILE: &str = "sim-preset.txt";

const HEADER: &str =
    "patient,seed,epochs,policy,episodes,failures,reward_median,reward_min,reward_max,tir_pct,tbr_pct,mean_cgm_mg_dl,train_s\n";

/// One row of `curve.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct CurveRow {
    /// Patient.
    pub patient: String,
    /// Training seed.
    pub seed: u64,
    /// π_priori's epochs; `None` for the PID benchmark.
    pub epochs: Option<usize>,
    /// The evaluation summary.
    pub summary: PolicySummary,
    /// Training seconds up to this snapshot (0 for the PID).
    pub train_s: f64,
}

impl CurveRow {
    fn csv(&self) -> String {
        let s = &self.summary;
        let m = &s.metrics;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            self.patient,
            self.seed,
            self.epochs.map(|e| e.to_string()).unwrap_or_default(),
            s.policy,
            s.episodes,
            s.failures,
            s.reward_median,
            s.reward_min,
            s.reward_max,
            m.tir_pct,
            m.tbr_pct,
            m.mean_cgm_mg_dl,
            self.train_s
        )
    }
}

/// The (patient, seed) runs already in `curve.csv`.
fn finished(path: &Path) -> anyhow::Result<Vec<(String, u64)>> {
    let mut done: Vec<(String, u64)> = read_rows(path)?.into_iter().map(|r| (r.patient, r.seed)).collect();
    done.sort();
    done.dedup();
    Ok(done)
}

/// One patient and seed: data, π_priori with snapshots, evaluation of the PID and each snapshot.
fn run_one(
    catalog: &Catalog,
    req: &CurveRequest,
    sim: &SimConfig,
    patient: &str,
    seed: u64,
) -> anyhow::Result<Vec<CurveRow>> {
    let name = format!("{}-seed-{seed}", patient.replace('#', "_"));
    let data_dir = req.out.join("data").join(&name);
    generate_demonstrator_data(catalog, patient, req.samples, seed, sim.clone(), &data_dir)?;
    let data = load_data(&data_dir, patient)?;
    let eval_seed = evaluation_seed(seed, data.data_seed)?;
    let mut config = req.config.clone();
    config.prior_epochs = req.snapshot_epochs.iter().copied().max().unwrap_or(config.prior_epochs);
    let out = req.out.join("prior").join(&name);
    let (summary, snapshots) = train_prior_snapshots(&data, &config, seed, &req.snapshot_epochs, &out)?;
    let mut policies = vec![EvalPolicy::Pid { target_mg_dl: data.sim.demonstrator.target_mg_dl }];
    for (epochs, dir) in &snapshots {
        policies.push(EvalPolicy::checkpoint(format!("prior-{epochs}"), dir)?);
    }
    let results = evaluate(catalog, &data.sim, req.days, patient, eval_seed, req.episodes, &policies)?;
    let summaries = summarize(&results);
    let epochs = std::iter::once(None).chain(snapshots.iter().map(|(e, _)| Some(*e)));
    Ok(summaries
        .into_iter()
        .zip(epochs)
        .map(|(s, epochs)| CurveRow {
            patient: patient.to_owned(),
            seed,
            epochs,
            train_s: epochs.and_then(|e| summary.epochs.get(e - 1)).map_or(0.0, |l| l.wall_s),
            summary: s,
        })
        .collect())
}

/// Runs every unfinished (patient, seed), one after the other, appending each run's rows to
/// `curve.csv` (one write under a lock) when it finishes, then writes the report. Runs are
/// never trained side by side in one process: burn's `flex` backend draws its random numbers
/// (initial weights, target-policy noise) from one process-wide generator, so two trainings
/// in one process would interleave their draws and neither would be reproducible. To use
/// more cores, start one `trainer prior-curve` per core on disjoint patients or seeds with
/// the same `--out`.
pub fn run(catalog: &Catalog, req: &CurveRequest) -> anyhow::Result<usize> {
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let sim = SimConfig::preset(&req.sim_preset)?;
    let preset_file = req.out.join(PRESET_FILE);
    let csv = req.out.join("curve.csv");
    // a folder from before presets holds SPEC's runs
    let existing = std::fs::read_to_string(&preset_file)
        .map(|t| t.trim().to_owned())
        .ok()
        .or_else(|| csv.is_file().then(|| "spec".to_owned()));
    match existing {
        Some(p) if p != req.sim_preset => bail!(
            "{} holds runs of simulation preset '{p}', not '{}'; pass another --out",
            req.out.display(),
            req.sim_preset
        ),
        _ => sim_server::dataset::write_atomically(&preset_file, format!("{}\n", req.sim_preset).as_bytes())?,
    }
    let done = finished(&csv)?;
    if !csv.is_file() {
        append_line(&csv, HEADER.trim_end())?;
    }
    let mut names = Vec::new();
    for p in &req.patients {
        names.extend(catalog.select(p)?.iter().map(|q| q.name.clone()));
    }
    let todo: Vec<(String, u64)> = req
        .seeds
        .iter()
        .flat_map(|&s| names.iter().map(move |p| (p.clone(), s)))
        .filter(|job| !done.contains(job))
        .collect();
    tracing::info!("prior-curve: {} runs to do ({} already in {})", todo.len(), done.len(), csv.display());
    for (patient, seed) in &todo {
        let rows = run_one(catalog, req, &sim, patient, seed.to_owned())?;
        let text: String = rows.iter().map(CurveRow::csv).collect();
        append_line(&csv, text.trim_end())?;
        tracing::info!("prior-curve: {patient} seed {seed} done");
    }
    report(&req.out)?;
    Ok(todo.len())
}

/// What the report reads of a `curve.csv` row.
#[derive(Debug)]
struct Measured {
    patient: String,
    seed: u64,
    /// `None` for the PID benchmark.
    epochs: Option<usize>,
    reward: f64,
    tbr_pct: f64,
    tir_pct: f64,
    failures: usize,
}

/// The rows of a `curve.csv` (none when it does not exist yet); a header line repeated by
/// two processes that started together is skipped.
fn read_rows(path: &Path) -> anyhow::Result<Vec<Measured>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut rdr = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    let header: Vec<&str> = HEADER.trim_end().split(',').collect();
    let found = rdr.headers().with_context(|| format!("{}: reading the header", path.display()))?;
    if !found.iter().eq(header.iter().copied()) {
        bail!(
            "{}, line 1: not a prior-curve table of this build (its header is '{}', expected '{}'); move the file away or pass another --out",
            path.display(),
            found.iter().collect::<Vec<_>>().join(","),
            HEADER.trim_end()
        );
    }
    let mut rows = Vec::new();
    for (i, r) in rdr.records().enumerate() {
        let line = i + 2;
        let r = r.with_context(|| {
            format!("{}, line {line}: not a curve row; delete the line or the file", path.display())
        })?;
        if r.iter().eq(header.iter().copied()) {
            continue;
        }
        let num = |k: usize| -> anyhow::Result<f64> {
            r.get(k).unwrap_or("").parse().with_context(|| {
                format!(
                    "{}, line {line}: column {} is not a number; delete the line or the file",
                    path.display(),
                    header[k]
                )
            })
        };
        let epochs = r.get(2).filter(|e| !e.is_empty()).map(str::parse).transpose().with_context(|| {
            format!("{}, line {line}: epochs is not a whole number; delete the line or the file", path.display())
        })?;
        rows.push(Measured {
            patient: r[0].to_owned(),
            seed: num(1)? as u64,
            epochs,
            reward: num(6)?,
            tbr_pct: num(10)?,
            tir_pct: num(9)?,
            failures: num(5)? as usize,
        });
    }
    Ok(rows)
}

/// Writes `curve.md` and `curve-<patient>.png` from `dir/curve.csv`.
pub fn report(dir: &Path) -> anyhow::Result<()> {
    let rows = read_rows(&dir.join("curve.csv"))?;
    let mut patients: Vec<String> = rows.iter().map(|r| r.patient.clone()).collect();
    patients.sort();
    patients.dedup();
    let mut figures = String::new();
    let mut md = String::from("# π_priori against its epochs\n\nMedian over seeds of each run's median reward (Σ −Magni over 5 ten-day episodes), the range over seeds in brackets; TBR and TIR are medians over seeds; failures are summed.\n\n| patient | epochs | seeds | reward | TBR % | TIR % | failed episodes |\n|---|---|---|---|---|---|---|\n");
    for p in &patients {
        let of = |e: Option<usize>| rows.iter().filter(|r| &r.patient == p && r.epochs == e).collect::<Vec<_>>();
        let mut epochs: Vec<usize> = rows.iter().filter(|r| &r.patient == p).filter_map(|r| r.epochs).collect();
        epochs.sort_unstable();
        epochs.dedup();
        let cell = |sel: &[&Measured]| {
            let v: Vec<f64> = sel.iter().map(|r| r.reward).collect();
            let (lo, hi) = lowest_highest(&v);
            (median(v), lo, hi)
        };
        let mut points = Vec::new();
        for e in std::iter::once(None).chain(epochs.iter().map(|&e| Some(e))) {
            let sel = of(e);
            let (m, lo, hi) = cell(&sel);
            let _ = writeln!(
                md,
                "| {p} | {} | {} | {m:.0} ({lo:.0} … {hi:.0}) | {:.1} | {:.1} | {} |",
                e.map_or("PID".to_owned(), |e| e.to_string()),
                sel.len(),
                median(sel.iter().map(|r| r.tbr_pct).collect()),
                median(sel.iter().map(|r| r.tir_pct).collect()),
                sel.iter().map(|r| r.failures).sum::<usize>()
            );
            if let Some(e) = e {
                points.push((e as f64, m, lo, hi));
            }
        }
        let pid = cell(&of(None)).0;
        let curve = Curve { name: "π_priori (median over seeds)".into(), points };
        let file = format!("curve-{}.png", p.replace('#', "_"));
        robustness(
            &dir.join(&file),
            &format!("π_priori against its epochs: {p}"),
            "epochs (log scale)",
            &[curve],
            Some(("PID benchmark", pid)),
            true,
        )?;
        let _ = writeln!(figures, "![{p}]({file})\n");
    }
    md.push('\n');
    md.push_str(&figures);
    sim_server::dataset::write_atomically(&dir.join("curve.md"), md.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_curve_table_is_read_only_when_it_is_one() {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("curve.csv");
        assert!(read_rows(&path).expect("absent").is_empty());
        let pid = "adult#003,0,,pid,5,0,-6500,-7000,-6000,96,0,130,0\n";
        let prior = "adult#003,0,80,prior-80,5,1,-6811,-9000,-6100,95,0.5,131,310.5\n";
        std::fs::write(&path, format!("{HEADER}{pid}{HEADER}{prior}")).expect("write");
        let rows = read_rows(&path).expect("rows");
        assert_eq!(rows.len(), 2, "the header a second process appended is skipped");
        assert_eq!((rows[1].epochs, rows[1].reward, rows[1].failures), (Some(80), -6811.0, 1));
        assert_eq!(finished(&path).expect("done"), vec![("adult#003".to_owned(), 0)]);
        std::fs::write(&path, format!("patient,seed,epochs\n{pid}")).expect("write");
        let e = format!("{:#}", read_rows(&path).expect_err("another table"));
        assert!(e.contains("line 1: not a prior-curve table"), "{e}");
        std::fs::write(&path, format!("{HEADER}{}", pid.replace("-6500", "lots"))).expect("write");
        let e = format!("{:#}", read_rows(&path).expect_err("a word"));
        assert!(e.contains("line 2: column reward_median is not a number"), "{e}");
    }
}
