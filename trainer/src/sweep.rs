//! Scripted sweeps (`trainer sweep`, `trainer trial`, `trainer sweep-report`): a sweep file
//! names a grid — patients × training seeds × preferences × λ × label counts × negated
//! fractions × label-noise levels, plus PID benchmarks at given targets — that expands into
//! trials. A PAINT trial is labels → reward model → tuning from π_priori → evaluation; a PID
//! trial evaluates the benchmark. Datasets, π_priori and reward models are cached under the
//! sweep folder by a hash of the config that determines them, built once under a file lock
//! and shared by every trial (and every worker or cluster task) that needs them. Each
//! finished trial appends one JSON line to `results.jsonl` (one `write` under a lock), so an
//! interrupted sweep loses only the trials in flight and a rerun skips the finished ones.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use sim_server::{Catalog, SimConfig};

use crate::evaluate::{evaluate, summarize, CaseMetrics, EvalPolicy, EventProfile, PolicySummary, EVAL_SEED_OFFSET};
use crate::labelling::{label, LabelConfig};
use crate::preferences::{LabelFaults, Preference};
use crate::reward_model::RewardModel;
use crate::train::{load_data, train_prior, train_reward, tune, Profile, TrainConfig};

/// Layout version of sweep files.
pub const SWEEP_FORMAT_VERSION: u32 = 1;
/// Results file inside a sweep folder.
pub const RESULTS_FILE: &str = "results.jsonl";

/// The grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Patients.
    pub patients: Vec<String>,
    /// Training seeds (data, labels, networks; the evaluation seed derives from each).
    pub seeds: Vec<u64>,
    /// Preferences (as `trainer label --preference` takes them); may be empty for a PID-only sweep.
    #[serde(default)]
    pub preferences: Vec<String>,
    /// λ values.
    #[serde(default)]
    pub lambdas: Vec<f64>,
    /// Label counts.
    #[serde(default = "default_label_counts")]
    pub label_counts: Vec<usize>,
    /// Negated-label fractions.
    #[serde(default = "zero")]
    pub negated: Vec<f64>,
    /// Label noise, in units of the labels' SD.
    #[serde(default = "zero")]
    pub noise: Vec<f64>,
    /// PID benchmark targets evaluated for every patient and seed.
    #[serde(default)]
    pub pid_targets: Vec<f64>,
}

fn default_label_counts() -> Vec<usize> {
    vec![10_000]
}

fn zero() -> Vec<f64> {
    vec![0.0]
}

/// A sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// [`SWEEP_FORMAT_VERSION`].
    pub format_version: u32,
    /// Name (used in reports).
    pub name: String,
    /// What the sweep reproduces.
    #[serde(default)]
    pub description: String,
    /// Demonstrator transitions per dataset.
    #[serde(default = "default_samples")]
    pub samples: u64,
    /// Evaluation episodes per trial.
    #[serde(default = "default_episodes")]
    pub episodes: u32,
    /// Days per evaluation episode.
    #[serde(default = "default_days")]
    pub days: u32,
    /// The grid.
    pub grid: Grid,
    /// Training config overriding the profile's (optional).
    #[serde(default)]
    pub train: Option<TrainConfig>,
    /// Simulation config of the data and the evaluation (default: SPEC's); the
    /// compression-lows case study sets `[sim.compression_lows]`.
    #[serde(default)]
    pub sim: SimConfig,
}

fn is_default_sim(sim: &SimConfig) -> bool {
    *sim == SimConfig::default()
}

fn default_samples() -> u64 {
    100_000
}
fn default_episodes() -> u32 {
    5
}
fn default_days() -> u32 {
    10
}

/// What a trial runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialKind {
    /// Labels → reward model → tuning → evaluation.
    Paint,
    /// The PID benchmark.
    Pid,
}

/// One trial's resolved configuration (what `trainer trial` reads).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trial {
    /// Stable id: a hash of every value below except `index` and `sweep_dir`.
    pub id: String,
    /// Position in the grid.
    pub index: usize,
    /// Sweep name.
    pub sweep: String,
    /// Sweep folder (results and cache).
    pub sweep_dir: PathBuf,
    /// Kind.
    pub kind: TrialKind,
    /// Patient.
    pub patient: String,
    /// Training seed.
    pub seed: u64,
    /// Preference (PAINT trials).
    pub preference: Option<String>,
    /// λ (PAINT trials).
    pub lambda: Option<f64>,
    /// Label count.
    pub label_count: Option<usize>,
    /// Negated fraction.
    pub negated: Option<f64>,
    /// Label noise.
    pub noise: Option<f64>,
    /// PID target (PID trials).
    pub pid_target: Option<f64>,
    /// Dataset size.
    pub samples: u64,
    /// Evaluation episodes.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
    /// Training config.
    pub train: TrainConfig,
    /// Simulation config (left out of the file, and of the id, when it is the default, so
    /// earlier sweeps keep their ids).
    #[serde(default, skip_serializing_if = "is_default_sim")]
    pub sim: SimConfig,
}

/// FNV-1a 64 of a value's JSON (serde_json writes struct fields in declaration order, so
/// the same config always gives the same key).
pub fn hash_of<T: Serialize>(value: &T) -> String {
    let text = serde_json::to_string(value).expect("config serialises");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Cache key of a dataset: patient, seed, size and the simulation config.
pub fn data_key(patient: &str, seed: u64, samples: u64, sim: &SimConfig) -> String {
    hash_of(&("data", patient, seed, samples, sim))
}

/// Cache key of π_priori: its dataset, the TD3+BC config and the epochs.
pub fn prior_key(t: &Trial) -> String {
    hash_of(&("prior", data_key(&t.patient, t.seed, t.samples, &t.sim), &t.train.td3bc, t.train.prior_epochs))
}

/// Cache key of a reward model: its dataset, the labels' config and the model's config.
pub fn reward_key(t: &Trial) -> String {
    hash_of(&(
        "reward",
        data_key(&t.patient, t.seed, t.samples, &t.sim),
        &t.preference,
        t.label_count,
        t.negated.map(f64::to_bits),
        t.noise.map(f64::to_bits),
        &t.train.reward_model,
    ))
}

impl SweepFile {
    /// Reads and checks a sweep file: every error comes before any work starts.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading sweep file {}", path.display()))?;
        let value: toml::Value =
            toml::from_str(&text).with_context(|| format!("{} is not valid TOML", path.display()))?;
        match value.get("format_version").and_then(toml::Value::as_integer) {
            Some(v) if v == i64::from(SWEEP_FORMAT_VERSION) => {}
            Some(v) => bail!(
                "{}: sweep layout version {v}; this build reads version {SWEEP_FORMAT_VERSION} (see sweeps/*.toml for the current layout)",
                path.display()
            ),
            None => bail!(
                "{}: no format_version; an older sweep layout? Add `format_version = {SWEEP_FORMAT_VERSION}` and the [grid] table (see sweeps/*.toml)",
                path.display()
            ),
        }
        let sweep: SweepFile = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
        sweep.validate().with_context(|| format!("{}", path.display()))?;
        Ok(sweep)
    }

    /// Checks the grid.
    pub fn validate(&self) -> anyhow::Result<()> {
        let g = &self.grid;
        let catalog = Catalog::embedded();
        for p in &g.patients {
            catalog.select(p)?;
        }
        for p in &g.preferences {
            p.parse::<Preference>().map_err(|e| anyhow::anyhow!("grid.preferences: {e}"))?;
        }
        if let Some(l) = g.lambdas.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
            bail!("grid.lambdas: λ = {l}; λ must be >= 0");
        }
        if let Some(v) = g.negated.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            bail!("grid.negated: {v} is not a fraction in [0, 1]");
        }
        if let Some(v) = g.noise.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            bail!("grid.noise: {v}; label noise must be >= 0");
        }
        if g.label_counts.contains(&0) {
            bail!("grid.label_counts: 0 labels cannot train a reward model");
        }
        if let Some(t) = g.pid_targets.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
            bail!("grid.pid_targets: {t} mg/dL is not a glucose target");
        }
        if self.samples == 0 || self.episodes == 0 || self.days == 0 {
            bail!("samples, episodes and days must be at least 1");
        }
        if let Some(t) = &self.train {
            t.validate()?;
        }
        self.sim.validate().map_err(|e| anyhow::anyhow!("[sim]: {e}"))?;
        if self.expand(Path::new("."), Profile::Quick).is_empty() {
            bail!(
                "the grid is empty: it needs patients and seeds, and preferences with lambdas (PAINT trials) or pid_targets"
            );
        }
        Ok(())
    }

    /// The trials, in grid order (patient, seed, preference, label count, negated, noise, λ;
    /// then the PID benchmarks).
    pub fn expand(&self, sweep_dir: &Path, profile: Profile) -> Vec<Trial> {
        let g = &self.grid;
        let train = self.train.clone().unwrap_or_else(|| TrainConfig::for_profile(profile));
        let catalog = Catalog::embedded();
        let patients: Vec<String> = g
            .patients
            .iter()
            .flat_map(|p| {
                catalog.select(p).map(|v| v.iter().map(|q| q.name.clone()).collect::<Vec<_>>()).unwrap_or_default()
            })
            .collect::<Vec<String>>();
        let mut out = Vec::new();
        let base = |patient: &str, seed: u64, kind: TrialKind| Trial {
            id: String::new(),
            index: 0,
            sweep: self.name.clone(),
            sweep_dir: sweep_dir.to_path_buf(),
            kind,
            patient: patient.to_string(),
            seed,
            preference: None,
            lambda: None,
            label_count: None,
            negated: None,
            noise: None,
            pid_target: None,
            samples: self.samples,
            episodes: self.episodes,
            days: self.days,
            train: train.clone(),
            sim: self.sim.clone(),
        };
        for patient in &patients {
            for &seed in &g.seeds {
                for pref in &g.preferences {
                    for &labels in &g.label_counts {
                        for &negated in &g.negated {
                            for &noise in &g.noise {
                                for &lambda in &g.lambdas {
                                    out.push(Trial {
                                        preference: Some(pref.clone()),
                                        lambda: Some(lambda),
                                        label_count: Some(labels),
                                        negated: Some(negated),
                                        noise: Some(noise),
                                        ..base(patient, seed, TrialKind::Paint)
                                    });
                                }
                            }
                        }
                    }
                }
                for &target in &g.pid_targets {
                    out.push(Trial { pid_target: Some(target), ..base(patient, seed, TrialKind::Pid) });
                }
            }
        }
        for (i, t) in out.iter_mut().enumerate() {
            t.index = i;
            let mut keyed = t.clone();
            keyed.sweep_dir = PathBuf::new();
            t.id = hash_of(&keyed);
        }
        out
    }
}

/// Runs `build` into `dir` unless `dir/.done` exists, under an exclusive lock on
/// `dir.lock`, so concurrent workers build each cache entry once.
fn cached(dir: &Path, build: impl FnOnce(&Path) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let done = dir.join(".done");
    if done.is_file() {
        return Ok(());
    }
    let parent = dir.parent().context("cache entry has a parent")?;
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let lock_path = dir.with_extension("lock");
    let lock = File::create(&lock_path).with_context(|| format!("creating {}", lock_path.display()))?;
    lock.lock().with_context(|| format!("locking {}", lock_path.display()))?;
    if !done.is_file() {
        if dir.exists() {
            std::fs::remove_dir_all(dir).with_context(|| format!("clearing the unfinished {}", dir.display()))?;
        }
        build(dir)?;
        std::fs::write(&done, b"").with_context(|| format!("writing {}", done.display()))?;
    }
    Ok(())
}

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
fn append_line(path: &Path, line: &str) -> anyhow::Result<()> {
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

/// Runs one trial and appends its row to the sweep's results file.
pub fn run_trial(t: &Trial) -> anyhow::Result<ResultRow> {
    let catalog = Catalog::embedded();
    let cache = t.sweep_dir.join("cache");
    let data_dir = cache.join(format!("data-{}", data_key(&t.patient, t.seed, t.samples, &t.sim)));
    cached(&data_dir, |dir| {
        crate::train::generate_demonstrator_data_with(&catalog, &t.patient, t.samples, t.seed, t.sim.clone(), dir)
    })?;
    let data = load_data(&data_dir, &t.patient)?;
    let eval_seed = EVAL_SEED_OFFSET + t.seed;
    let mut wall = [0.0; 3];
    let policy = match t.kind {
        TrialKind::Pid => EvalPolicy::Pid { target_mg_dl: t.pid_target.context("a PID trial has a target")? },
        TrialKind::Paint => {
            let prior_dir = cache.join(format!("prior-{}", prior_key(t)));
            cached(&prior_dir, |dir| train_prior(&data, &t.train, t.seed, dir).map(|_| ()))?;
            let preference: Preference = t
                .preference
                .as_deref()
                .context("a PAINT trial has a preference")?
                .parse()
                .map_err(anyhow::Error::msg)?;
            let reward_dir = cache.join(format!("reward-{}", reward_key(t)));
            let clock = Instant::now();
            cached(&reward_dir, |dir| {
                let config = LabelConfig {
                    preference,
                    label_count: t.label_count.unwrap_or(10_000),
                    segment_steps: 480,
                    faults: LabelFaults {
                        negated_fraction: t.negated.unwrap_or(0.0),
                        noise_sd: t.noise.unwrap_or(0.0),
                    },
                    seed: t.seed,
                };
                let labels = label(&data.transitions, &config)?;
                let source = format!("simulated {preference:?}");
                train_reward(&data, &labels.rows, &labels.values, &t.train, t.seed, &source, dir).map(|_| ())
            })?;
            wall[0] = clock.elapsed().as_secs_f64();
            let lambda = t.lambda.unwrap_or(0.0);
            // λ = 0 gives π_priori's actor back bit for bit (tested in td3bc and the
            // pipeline test), so its trial evaluates π_priori without tuning
            let policy_dir = if lambda == 0.0 {
                prior_dir
            } else {
                let rewards = RewardModel::load(&reward_dir)?.label_all(&data.transitions)?;
                let clock = Instant::now();
                let tuned = t.sweep_dir.join("trials").join(format!("{}-tuned", t.id));
                tune(&data, &prior_dir, &rewards, lambda, &t.train, t.seed, &tuned)?;
                wall[1] = clock.elapsed().as_secs_f64();
                tuned
            };
            EvalPolicy::Checkpoint {
                name: "paint".into(),
                checkpoint: Arc::new(controller::checkpoint::Checkpoint::load(&policy_dir)?),
            }
        }
    };
    let clock = Instant::now();
    let results = evaluate(&catalog, &data.sim, t.days, &data.transitions.patient, eval_seed, t.episodes, &[policy])?;
    wall[2] = clock.elapsed().as_secs_f64();
    let summary = summarize(&results).into_iter().next().context("one policy evaluated")?;
    let row = ResultRow { trial: t.clone(), summary, wall_s: wall };
    append_line(&t.sweep_dir.join(RESULTS_FILE), &serde_json::to_string(&row)?)?;
    Ok(row)
}

/// Writes each trial's config to `dir/trials/<index>.json`; returns their paths.
pub fn write_trials(dir: &Path, trials: &[Trial]) -> anyhow::Result<Vec<PathBuf>> {
    let trials_dir = dir.join("trials");
    std::fs::create_dir_all(&trials_dir).with_context(|| format!("creating {}", trials_dir.display()))?;
    trials
        .iter()
        .map(|t| {
            let path = trials_dir.join(format!("{}.json", t.index));
            sim_server::dataset::write_atomically(&path, &serde_json::to_vec_pretty(t)?)?;
            Ok(path)
        })
        .collect()
}

/// `--emit slurm DIR`: the trial configs and a job-array script running `trainer trial`.
pub fn emit_slurm(dir: &Path, trials: &[Trial], trainer_exe: &Path) -> anyhow::Result<PathBuf> {
    write_trials(dir, trials)?;
    let script = dir.join("sweep.sbatch");
    let text = format!(
        "#!/bin/bash\n#SBATCH --job-name=paint-{name}\n#SBATCH --array=0-{last}\n#SBATCH --cpus-per-task=1\n#SBATCH --output={dir}/slurm-%A_%a.out\n# One PAINT-rs trial per array task; rows go to {dir}/{RESULTS_FILE}.\n# Merge with: trainer sweep-report {dir} --out REPORT_DIR\nset -euo pipefail\nexport RAYON_NUM_THREADS=1\nexec \"{exe}\" trial \"{dir}/trials/${{SLURM_ARRAY_TASK_ID}}.json\"\n",
        name = trials.first().map_or("sweep", |t| t.sweep.as_str()),
        last = trials.len().saturating_sub(1),
        dir = dir.display(),
        exe = trainer_exe.display(),
    );
    sim_server::dataset::write_atomically(&script, text.as_bytes())?;
    Ok(script)
}

/// The ids already in a sweep folder's results.
pub fn finished_ids(dir: &Path) -> anyhow::Result<BTreeSet<String>> {
    Ok(read_results(&dir.join(RESULTS_FILE))?.into_iter().map(|r| r.trial.id).collect())
}

/// Runs every unfinished trial on `workers` local `trainer trial` processes; prints
/// progress with an ETA.
pub fn run_local(dir: &Path, trials: &[Trial], workers: usize, trainer_exe: &Path) -> anyhow::Result<usize> {
    let paths = write_trials(dir, trials)?;
    let done = finished_ids(dir)?;
    let todo: Vec<(usize, &PathBuf)> =
        paths.iter().enumerate().filter(|(i, _)| !done.contains(&trials[*i].id)).collect();
    let total = trials.len();
    let mut finished = total - todo.len();
    eprintln!("sweep: {} trials, {finished} already done, {} to run on {workers} workers", total, todo.len());
    let start = Instant::now();
    let mut queue = todo.into_iter();
    let mut running: Vec<(usize, std::process::Child)> = Vec::new();
    let mut failed = Vec::new();
    let mut ran = 0usize;
    loop {
        while running.len() < workers.max(1) {
            let Some((i, path)) = queue.next() else { break };
            let child = std::process::Command::new(trainer_exe)
                .arg("trial")
                .arg(path)
                .env("RAYON_NUM_THREADS", "1")
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .with_context(|| format!("starting {}", trainer_exe.display()))?;
            running.push((i, child));
        }
        if running.is_empty() {
            break;
        }
        let (i, child) = running.remove(0);
        let out = child.wait_with_output().context("waiting for a trial")?;
        finished += 1;
        ran += 1;
        if !out.status.success() {
            let tail: String =
                String::from_utf8_lossy(&out.stderr).lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            failed.push(format!("trial {i}: {tail}"));
        }
        let per = start.elapsed().as_secs_f64() / ran as f64;
        let eta = per * (total - finished) as f64 / workers.max(1) as f64;
        eprintln!("sweep: {finished}/{total} trials done, ETA {eta:.0} s");
    }
    if !failed.is_empty() {
        bail!("{} trials failed (rerun to retry them):\n{}", failed.len(), failed.join("\n"));
    }
    Ok(ran)
}

/// The median of `values` (NaN when empty).
fn median(mut values: Vec<f64>) -> f64 {
    crate::evaluate::median(&mut values)
}

/// Merges the rows of several sweep folders (by trial id) and writes `trials.csv` (one row
/// per trial, every config value and metric) and `report.md`.
pub fn report(dirs: &[PathBuf], out: &Path) -> anyhow::Result<Vec<ResultRow>> {
    let mut rows: Vec<ResultRow> = Vec::new();
    let mut seen = BTreeSet::new();
    for d in dirs {
        let path = d.join(RESULTS_FILE);
        if !path.is_file() {
            bail!("{} holds no {RESULTS_FILE}: not a sweep folder, or no trial has finished", d.display());
        }
        for r in read_results(&path)? {
            if seen.insert(r.trial.id.clone()) {
                rows.push(r);
            }
        }
    }
    rows.sort_by_key(|r| (r.trial.sweep.clone(), r.trial.index));
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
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
        "tir_pct",
        "tbr_pct",
        "tar_pct",
        "cov_pct",
        "mean_bg_mg_dl",
        "mean_basal_u_per_min",
    ];
    let tail = ["compression_lows_p", "reward_model_s", "tune_s", "evaluate_s"];
    w.write_record(head.into_iter().chain(CaseMetrics::CSV_COLUMNS).chain(tail))?;
    let opt = |v: Option<String>| v.unwrap_or_default();
    for r in &rows {
        let t = &r.trial;
        let head = [
            t.sweep.clone(),
            t.index.to_string(),
            t.id.clone(),
            format!("{:?}", t.kind).to_lowercase(),
            t.patient.clone(),
            t.seed.to_string(),
            opt(t.preference.clone()),
            opt(t.lambda.map(|v| v.to_string())),
            opt(t.label_count.map(|v| v.to_string())),
            opt(t.negated.map(|v| v.to_string())),
            opt(t.noise.map(|v| v.to_string())),
            opt(t.pid_target.map(|v| v.to_string())),
            format!("{:?}", t.train.profile).to_lowercase(),
            t.episodes.to_string(),
            t.days.to_string(),
            r.summary.reward_median.to_string(),
            r.summary.failures.to_string(),
            r.summary.tir_pct.to_string(),
            r.summary.tbr_pct.to_string(),
            r.summary.tar_pct.to_string(),
            r.summary.cov_pct.to_string(),
            r.summary.mean_bg_mg_dl.to_string(),
            r.summary.mean_basal_u_per_min.to_string(),
        ];
        let tail = [
            t.sim.compression_lows.probability_per_step.to_string(),
            r.wall_s[0].to_string(),
            r.wall_s[1].to_string(),
            r.wall_s[2].to_string(),
        ];
        w.write_record(head.into_iter().chain(r.summary.case.csv_cells()).chain(tail))?;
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

/// The paper's BG-target table (median reward over patients; SPEC §8).
const PAPER_BG_TARGETS: [(f64, f64, f64); 6] = [
    (100.0, -34_490.0, -33_420.0),
    (120.0, -28_430.0, -22_800.0),
    (140.0, -23_320.0, -17_560.0),
    (160.0, -18_100.0, -18_750.0),
    (180.0, -25_220.0, -22_854.0),
    (200.0, -35_940.0, -34_190.0),
];

/// The lowest and highest of `v`.
fn lowest_highest(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)))
}

/// The median reward of `sel`, with the range over its trials (patients, seeds) when
/// there are several.
fn reward_cell(sel: &[&ResultRow]) -> String {
    let v: Vec<f64> = sel.iter().map(|r| r.summary.reward_median).collect();
    let (lo, hi) = lowest_highest(&v);
    let m = median(v);
    if sel.len() > 1 {
        format!("{m:.0} ({lo:.0} … {hi:.0})")
    } else {
        format!("{m:.0}")
    }
}

/// `n | reward | TIR | TBR | CoV | mean BG` cells: medians over `sel` (the reward with its
/// range over trials).
fn metric_cells(sel: &[&ResultRow]) -> String {
    let m = |f: fn(&ResultRow) -> f64| median(sel.iter().map(|r| f(r)).collect());
    format!(
        "{} | {} | {:.1} | {:.1} | {:.1} | {:.1}",
        sel.len(),
        reward_cell(sel),
        m(|r| r.summary.tir_pct),
        m(|r| r.summary.tbr_pct),
        m(|r| r.summary.cov_pct),
        m(|r| r.summary.mean_bg_mg_dl)
    )
}

fn markdown_report(rows: &[ResultRow]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# Sweep report\n\nMedians over patients, seeds and episodes of each trial's median reward (Σ −Magni risk per episode) and metrics; `n` = trials; with several trials the reward's range over them (patients × seeds) follows in brackets.\n\n");
    // Per preference and λ.
    let mut prefs: Vec<String> = rows.iter().filter_map(|r| r.trial.preference.clone()).collect();
    prefs.sort();
    prefs.dedup();
    for p in &prefs {
        let _ = writeln!(s, "## Preference {p}\n\n| λ | labels | negated | noise σ | n | reward | TIR % | TBR % | CoV % | mean BG |\n|---|---|---|---|---|---|---|---|---|---|");
        let mut keys: Vec<(u64, usize, u64, u64)> = rows
            .iter()
            .filter(|r| r.trial.preference.as_ref() == Some(p))
            .map(|r| {
                let t = &r.trial;
                (
                    t.lambda.unwrap_or(0.0).to_bits(),
                    t.label_count.unwrap_or(0),
                    t.negated.unwrap_or(0.0).to_bits(),
                    t.noise.unwrap_or(0.0).to_bits(),
                )
            })
            .collect();
        keys.sort_by(|a, b| {
            (f64::from_bits(a.0), a.1, f64::from_bits(a.2), f64::from_bits(a.3))
                .partial_cmp(&(f64::from_bits(b.0), b.1, f64::from_bits(b.2), f64::from_bits(b.3)))
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        keys.dedup();
        for k in keys {
            let sel: Vec<&ResultRow> = rows
                .iter()
                .filter(|r| {
                    let t = &r.trial;
                    t.preference.as_ref() == Some(p)
                        && t.lambda.unwrap_or(0.0).to_bits() == k.0
                        && t.label_count.unwrap_or(0) == k.1
                        && t.negated.unwrap_or(0.0).to_bits() == k.2
                        && t.noise.unwrap_or(0.0).to_bits() == k.3
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} |",
                f64::from_bits(k.0),
                k.1,
                f64::from_bits(k.2),
                f64::from_bits(k.3),
                metric_cells(&sel)
            );
        }
        s.push('\n');
    }
    // PID benchmarks.
    let mut targets: Vec<f64> = rows.iter().filter_map(|r| r.trial.pid_target).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    if !targets.is_empty() {
        s.push_str("## PID benchmark\n\n| target | n | reward | TIR % | TBR % | CoV % | mean BG |\n|---|---|---|---|---|---|---|\n");
        for &t in &targets {
            let sel: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.pid_target == Some(t)).collect();
            let _ = writeln!(s, "| {t} | {} |", metric_cells(&sel));
        }
        s.push('\n');
    }
    // The paper's BG-target table, λ chosen as the paper does.
    let mut table = String::new();
    for (target, paper_pid, paper_paint) in PAPER_BG_TARGETS {
        let pref = format!("target{target}");
        let pid: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.pid_target == Some(target)).collect();
        let paint: Vec<&ResultRow> =
            rows.iter().filter(|r| r.trial.preference.as_deref() == Some(pref.as_str())).collect();
        if pid.is_empty() || paint.is_empty() {
            continue;
        }
        let pid_reward = median(pid.iter().map(|r| r.summary.reward_median).collect());
        let pid_bg = median(pid.iter().map(|r| r.summary.mean_bg_mg_dl).collect());
        let mut lambdas: Vec<f64> = paint.iter().filter_map(|r| r.trial.lambda).collect();
        lambdas.sort_by(f64::total_cmp);
        lambdas.dedup();
        let per_lambda: Vec<(f64, f64, f64)> = lambdas
            .iter()
            .map(|&l| {
                let sel: Vec<&&ResultRow> = paint.iter().filter(|r| r.trial.lambda == Some(l)).collect();
                (
                    l,
                    median(sel.iter().map(|r| r.summary.reward_median).collect()),
                    median(sel.iter().map(|r| r.summary.mean_bg_mg_dl).collect()),
                )
            })
            .collect();
        let achieved =
            per_lambda.iter().filter(|(_, _, bg)| (bg - pid_bg).abs() <= 5.0).max_by(|a, b| a.1.total_cmp(&b.1));
        let (cell, lambda) = match achieved {
            Some(&(l, r, bg)) => (format!("{r:.0} (mean BG {bg:.1})"), format!("{l}")),
            None => {
                let closest = per_lambda.iter().min_by(|a, b| (a.2 - pid_bg).abs().total_cmp(&(b.2 - pid_bg).abs()));
                match closest {
                    Some(&(l, r, bg)) => (format!("not achieved; closest {r:.0} (mean BG {bg:.1})"), format!("{l}")),
                    None => continue,
                }
            }
        };
        let _ = writeln!(
            table,
            "| {target} | {pid_reward:.0} (mean BG {pid_bg:.1}) | {cell} | {lambda} | {paper_pid:.0} | {paper_paint:.0} |"
        );
    }
    s.push_str(&goals_table(rows));
    s.push_str(&case_tables(rows));
    if !table.is_empty() {
        s.push_str("## BG targets (paper's table)\n\nRule: a target is achieved when PAINT's median mean BG is within ±5 mg/dL of the PID's with that target; among the λ that achieve it, the one with the best median reward is shown (otherwise the λ whose mean BG is closest).\n\n| target | PID reward (ours) | PAINT reward (ours) | λ | PID (paper) | PAINT (paper) |\n|---|---|---|---|---|---|\n");
        s.push_str(&table);
    }
    s
}

/// The case studies (paper §"Case studies", SPEC §8): without feedback (λ = 0, π_priori)
/// against with feedback (the λ > 0 with the best median reward), each metric the median
/// over trials of the trials' medians over episodes.
fn case_tables(rows: &[ResultRow]) -> String {
    use std::fmt::Write as _;
    type Col = (&'static str, fn(&ResultRow) -> Option<f64>, &'static str, &'static str, usize);
    let meal: [Col; 4] = [
        ("post-meal TIR % (2 h)", |r| r.summary.case.post_meal_tir_pct, "33.2", "44.2", 1),
        ("basal 2 h before meals, U/min", |r| r.summary.case.pre_meal_basal_u_per_min, "–", "–", 4),
        ("basal 2 h after meals, U/min", |r| r.summary.case.post_meal_basal_u_per_min, "–", "–", 4),
        ("reward", |r| Some(r.summary.reward_median), "−25,470", "−21,510", 0),
    ];
    let comp: [Col; 3] = [
        (
            "basal 1 h after a compression low, U/min",
            |r| r.summary.case.post_compression_basal_u_per_min,
            "0.024",
            "0.032",
            4,
        ),
        ("CoV % in the 8 h after", |r| r.summary.case.post_compression_cov_pct, "32.7", "31.1", 1),
        ("reward", |r| Some(r.summary.reward_median), "−23,300", "−22,210", 0),
    ];
    let mut s = String::new();
    type Events = fn(&ResultRow) -> usize;
    let meals: Events = |r| r.summary.case.meals;
    let compressions: Events = |r| r.summary.case.compressions;
    for (names, title, cols, events, what) in [
        (&MEAL_NAMES[..], "Case study 1: meal pre-emption", &meal[..], meals, "meals"),
        (&COMPRESSION_NAMES[..], "Case study 2: compression lows", &comp[..], compressions, "compression lows"),
    ] {
        let Some((l, without, with)) = case_split(rows, names) else { continue };
        let sel: Vec<&ResultRow> = without.iter().chain(&with).copied().collect();
        let cell = |v: &[&ResultRow], f: fn(&ResultRow) -> Option<f64>, digits: usize| {
            let xs: Vec<f64> = v.iter().filter_map(|r| f(r)).collect();
            if xs.is_empty() {
                "–".to_owned()
            } else {
                format!("{:.*}", digits, median(xs))
            }
        };
        let events: usize = sel.iter().map(|r| events(r)).sum();
        let _ = writeln!(
            s,
            "## {title}\n\nWithout feedback: λ = 0 (π_priori); with feedback: λ = {l} (the λ > 0 with the best median reward). n = {} and {} trials; {events} {what} in their evaluation episodes.\n\n| metric | without (ours) | with (ours) | without (paper) | with (paper) |\n|---|---|---|---|---|",
            without.len(),
            with.len()
        );
        for &(name, f, paper_without, paper_with, digits) in cols {
            let _ = writeln!(
                s,
                "| {name} | {} | {} | {paper_without} | {paper_with} |",
                cell(&without, f, digits),
                cell(&with, f, digits)
            );
        }
        s.push('\n');
    }
    s
}

/// The case-study trials of preferences `names`: (the chosen λ, the trials without
/// feedback (λ = 0), the trials with it (the λ > 0 with the best median reward)).
fn case_split<'a>(rows: &'a [ResultRow], names: &[&str]) -> Option<(f64, Vec<&'a ResultRow>, Vec<&'a ResultRow>)> {
    let sel: Vec<&ResultRow> =
        rows.iter().filter(|r| r.trial.preference.as_deref().is_some_and(|p| names.contains(&p))).collect();
    let without: Vec<&ResultRow> = sel.iter().copied().filter(|r| r.trial.lambda == Some(0.0)).collect();
    let mut lambdas: Vec<f64> = sel.iter().filter_map(|r| r.trial.lambda).filter(|&l| l > 0.0).collect();
    lambdas.sort_by(f64::total_cmp);
    lambdas.dedup();
    let at = |l: f64| sel.iter().copied().filter(|r| r.trial.lambda == Some(l)).collect::<Vec<_>>();
    let best = lambdas
        .iter()
        .map(|&l| (l, median(at(l).iter().map(|r| r.summary.reward_median).collect())))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    match best {
        Some((l, _)) if !without.is_empty() => Some((l, without, at(l))),
        _ => None,
    }
}

const MEAL_NAMES: [&str; 2] = ["meal", "mealpreemption"];
const COMPRESSION_NAMES: [&str; 2] = ["compression", "compressionlows"];

/// Writes the report's PNG figures into `out`; returns their file names.
fn figures(rows: &[ResultRow], out: &Path) -> anyhow::Result<Vec<(String, String)>> {
    use crate::plots::{profiles, robustness, Curve, Profile};
    let mut made = Vec::new();
    let paint: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.kind == TrialKind::Paint).collect();
    let pid144: Vec<f64> =
        rows.iter().filter(|r| r.trial.pid_target == Some(144.0)).map(|r| r.summary.reward_median).collect();
    let reference = (!pid144.is_empty()).then(|| ("PID, target 144", median(pid144)));
    type Factor = fn(&Trial) -> f64;
    let factors: [(&str, &str, &str, Factor, bool); 3] = [
        (
            "robustness-label-count.png",
            "Robustness: label count",
            "labelled samples (log scale)",
            |t| t.label_count.unwrap_or(0) as f64,
            true,
        ),
        (
            "robustness-negated.png",
            "Robustness: negated labels",
            "fraction of labels negated",
            |t| t.negated.unwrap_or(0.0),
            false,
        ),
        (
            "robustness-noise.png",
            "Robustness: label noise",
            "label noise, × the labels' SD",
            |t| t.noise.unwrap_or(0.0),
            false,
        ),
    ];
    for (file, title, x_label, factor, log_x) in factors {
        // one curve per preference, λ and values of the other two factors
        let mut groups: Vec<(String, Vec<&ResultRow>)> = Vec::new();
        for r in &paint {
            let t = &r.trial;
            let others: Vec<String> =
                factors.iter().filter(|f| f.0 != file).map(|f| (f.3)(t)).map(|v| format!("{v}")).collect();
            let name = format!(
                "{} λ={} ({})",
                t.preference.as_deref().unwrap_or("?"),
                t.lambda.unwrap_or(0.0),
                others.join(", ")
            );
            match groups.iter_mut().find(|g| g.0 == name) {
                Some(g) => g.1.push(r),
                None => groups.push((name, vec![r])),
            }
        }
        let curves: Vec<Curve> = groups
            .into_iter()
            .filter_map(|(name, sel)| {
                let mut xs: Vec<f64> = sel.iter().map(|r| factor(&r.trial)).collect();
                xs.sort_by(f64::total_cmp);
                xs.dedup();
                (xs.len() > 1).then(|| Curve {
                    name,
                    points: xs
                        .iter()
                        .map(|&x| {
                            let v: Vec<f64> =
                                sel.iter().filter(|r| factor(&r.trial) == x).map(|r| r.summary.reward_median).collect();
                            let (lo, hi) = lowest_highest(&v);
                            (x, median(v), lo, hi)
                        })
                        .collect(),
                })
            })
            .collect();
        if !curves.is_empty() {
            robustness(&out.join(file), title, x_label, &curves, reference, log_x)?;
            made.push((
                file.to_owned(),
                format!("{title}: median reward over trials, bars from the lowest to the highest trial"),
            ));
        }
    }
    type Pick = fn(&CaseMetrics) -> Option<&EventProfile>;
    let meal_profile: Pick = |c| c.meal_profile.as_ref();
    let compression_profile: Pick = |c| c.compression_profile.as_ref();
    for (names, file, title, event, pick) in [
        (&MEAL_NAMES[..], "case-meal.png", "Case study 1: around meals", "meal's start", meal_profile),
        (
            &COMPRESSION_NAMES[..],
            "case-compression.png",
            "Case study 2: around compression lows",
            "compression low",
            compression_profile,
        ),
    ] {
        let Some((l, without, with)) = case_split(rows, names) else { continue };
        let profile = |sel: &[&ResultRow], name: String| {
            crate::evaluate::pool_profiles(sel.iter().filter_map(|r| pick(&r.summary.case))).map(|p| Profile {
                name,
                cgm: p.mean_se(false),
                basal: p.mean_se(true),
            })
        };
        let ps: Vec<Profile> =
            [profile(&without, "without feedback (λ = 0)".into()), profile(&with, format!("with feedback (λ = {l})"))]
                .into_iter()
                .flatten()
                .collect();
        if !ps.is_empty() {
            profiles(&out.join(file), title, event, &ps)?;
            made.push((file.to_owned(), format!("{title}: mean CGM and basal over events, shaded ± standard error")));
        }
    }
    Ok(made)
}

/// The paper's common goals (SPEC §8): PID reward and PAINT reward per goal.
const PAPER_GOALS: [(&str, f64, f64); 3] =
    [("tir", -34_489.0, -24_180.0), ("tbr", -23_320.0, -23_420.0), ("cov", -25_220.0, -21_480.0)];

/// Common goals: for each TIR/TBR/CoV preference, the PID target search (best metric among
/// the PID targets whose median reward is above −35,000) against PAINT's best λ (the best
/// median reward among the λ whose metric beats the PID's).
fn goals_table(rows: &[ResultRow]) -> String {
    use std::fmt::Write as _;
    let mut prefs: Vec<String> = rows
        .iter()
        .filter_map(|r| r.trial.preference.clone())
        .filter(|p| ["tir", "tbr", "cov"].iter().any(|g| p.starts_with(g)))
        .collect();
    prefs.sort();
    prefs.dedup();
    let mut targets: Vec<f64> = rows.iter().filter_map(|r| r.trial.pid_target).collect();
    targets.sort_by(f64::total_cmp);
    targets.dedup();
    if prefs.is_empty() || targets.len() < 2 {
        return String::new();
    }
    let mut s = String::from("## Common goals (paper's rule)\n\nPID: the target (of those swept) with the best metric among those whose median reward is above −35,000. PAINT: among the λ whose median metric beats that PID's, the best median reward (else the best metric).\n\n| preference | metric | PID target | PID metric | PID reward | PAINT λ | PAINT metric | PAINT reward | PID (paper) | PAINT (paper) |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for p in prefs {
        let goal = &p[..3];
        let (metric, higher): (fn(&ResultRow) -> f64, bool) = match goal {
            "tir" => (|r| r.summary.tir_pct, true),
            "tbr" => (|r| r.summary.tbr_pct, false),
            _ => (|r| r.summary.cov_pct, false),
        };
        let better = |a: f64, b: f64| if higher { a > b } else { a < b };
        let pid = targets
            .iter()
            .filter_map(|&t| {
                let sel: Vec<&ResultRow> = rows.iter().filter(|r| r.trial.pid_target == Some(t)).collect();
                let reward = median(sel.iter().map(|r| r.summary.reward_median).collect());
                (reward > -35_000.0).then(|| (t, median(sel.iter().map(|r| metric(r)).collect()), reward))
            })
            .reduce(|a, b| if better(b.1, a.1) { b } else { a });
        let Some((pid_t, pid_m, pid_r)) = pid else { continue };
        let mut lambdas: Vec<f64> =
            rows.iter().filter(|r| r.trial.preference.as_ref() == Some(&p)).filter_map(|r| r.trial.lambda).collect();
        lambdas.sort_by(f64::total_cmp);
        lambdas.dedup();
        let per: Vec<(f64, f64, f64)> = lambdas
            .iter()
            .map(|&l| {
                let sel: Vec<&ResultRow> = rows
                    .iter()
                    .filter(|r| r.trial.preference.as_ref() == Some(&p) && r.trial.lambda == Some(l))
                    .collect();
                (
                    l,
                    median(sel.iter().map(|r| metric(r)).collect()),
                    median(sel.iter().map(|r| r.summary.reward_median).collect()),
                )
            })
            .collect();
        let chosen = per
            .iter()
            .filter(|x| better(x.1, pid_m))
            .max_by(|a, b| a.2.total_cmp(&b.2))
            .or_else(|| per.iter().reduce(|a, b| if better(b.1, a.1) { b } else { a }));
        let Some(&(l, m, r)) = chosen else { continue };
        let paper = PAPER_GOALS.iter().find(|g| g.0 == goal).map_or((f64::NAN, f64::NAN), |g| (g.1, g.2));
        let _ = writeln!(
            s,
            "| {p} | {goal} % | {pid_t} | {pid_m:.1} | {pid_r:.0} | {l} | {m:.1}{} | {r:.0} | {:.0} | {:.0} |",
            if better(m, pid_m) { "" } else { " (not beyond PID)" },
            paper.0,
            paper.1
        );
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(text: &str) -> anyhow::Result<SweepFile> {
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("s.toml");
        std::fs::write(&path, text).expect("write");
        SweepFile::load(&path)
    }

    const GRID: &str = "format_version = 1\nname = \"t\"\n[grid]\npatients = [\"adult#003\", \"child#004\"]\nseeds = [0, 1]\npreferences = [\"tir2\", \"target120\"]\nlambdas = [0, 1, 2.5]\nlabel_counts = [1000, 10000]\npid_targets = [120, 140]\n";

    #[test]
    fn the_repository_sweep_files_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sweeps");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).expect("sweeps/") {
            let path = e.expect("entry").path();
            if path.extension().is_some_and(|x| x == "toml") {
                SweepFile::load(&path).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 8, "{n} sweep files");
        let lows = SweepFile::load(&dir.join("case-compression.toml")).expect("load");
        let t = &lows.expand(Path::new("."), Profile::Quick)[0];
        assert_eq!(t.sim.compression_lows.probability_per_step, 0.02, "the data and evaluation see compression lows");
    }

    /// Rows as a sweep of the robustness and case-study kind would leave them (no training).
    #[test]
    fn report_tables_and_figures_from_rows() {
        use crate::evaluate::PolicySummary;
        let file: SweepFile = toml::from_str(
            "format_version = 1\nname = \"t\"\n[grid]\npatients = [\"adult#003\"]\nseeds = [0, 1]\npreferences = [\"tir2\", \"meal\"]\nlambdas = [0, 2.5]\nlabel_counts = [250, 1000]\npid_targets = [144]\n",
        )
        .expect("toml");
        let dir = tempfile::tempdir().expect("tmp");
        let trials = file.expand(dir.path(), Profile::Quick);
        let profile =
            |lift: f64| EventProfile::of(&[50, 150], -40, 100, &vec![120.0 + lift; 300], &vec![0.02 + lift / 1e4; 300]);
        let mut text = String::new();
        for t in &trials {
            let lambda = t.lambda.unwrap_or(0.0);
            let reward = -30_000.0 + 1_000.0 * lambda + t.label_count.unwrap_or(0) as f64 + 10.0 * t.seed as f64;
            let summary = PolicySummary {
                policy: "paint".into(),
                episodes: 5,
                failures: 0,
                reward_median: reward,
                reward_min: reward,
                reward_max: reward,
                tir_pct: 90.0,
                tbr_pct: 1.0,
                tar_pct: 9.0,
                cov_pct: 30.0,
                mean_bg_mg_dl: 140.0,
                mean_basal_u_per_min: 0.02,
                case: CaseMetrics {
                    meals: 2,
                    post_meal_tir_pct: Some(30.0 + 4.0 * lambda),
                    meal_profile: profile(lambda),
                    ..Default::default()
                },
            };
            let row = ResultRow { trial: t.clone(), summary, wall_s: [1.0, 2.0, 3.0] };
            text.push_str(&serde_json::to_string(&row).expect("json"));
            text.push('\n');
        }
        std::fs::write(dir.path().join(RESULTS_FILE), &text).expect("results");
        let out = dir.path().join("report");
        let rows = report(&[dir.path().to_path_buf()], &out).expect("report");
        assert_eq!(rows.len(), trials.len());
        let md = std::fs::read_to_string(out.join("report.md")).expect("md");
        // the range over the two seeds, the case table with the paper's numbers, the figures
        assert!(md.contains("| 2 | -29745 (-29750 … -29740) |"), "{md}");
        assert!(md.contains("## Case study 1: meal pre-emption") && md.contains("λ = 2.5"), "{md}");
        assert!(md.contains("| post-meal TIR % (2 h) | 30.0 | 40.0 | 33.2 | 44.2 |"), "{md}");
        for f in ["robustness-label-count.png", "case-meal.png"] {
            assert!(md.contains(&format!("]({f})")), "{f} linked");
            assert_eq!(&std::fs::read(out.join(f)).expect("png")[1..4], b"PNG");
        }
        assert!(!out.join("robustness-noise.png").exists(), "no curve where nothing varies");
        // rows of an earlier build (no case metrics) still read
        let old = text.lines().next().expect("row").replace(",\"meals\":2", "");
        let old: ResultRow = serde_json::from_str(&old).expect("older row");
        assert_eq!(old.summary.case.meals, 0);
    }

    #[test]
    fn grid_expansion_and_stable_ids() {
        let s = sweep(GRID).expect("sweep");
        let trials = s.expand(Path::new("/x"), Profile::Quick);
        // 2 patients × 2 seeds × (2 preferences × 2 label counts × 3 λ + 2 PID targets)
        assert_eq!(trials.len(), 2 * 2 * (2 * 2 * 3 + 2));
        assert_eq!(trials.iter().filter(|t| t.kind == TrialKind::Pid).count(), 8);
        assert!(trials.iter().enumerate().all(|(i, t)| t.index == i));
        let ids: BTreeSet<&str> = trials.iter().map(|t| t.id.as_str()).collect();
        assert_eq!(ids.len(), trials.len(), "ids are unique");
        // the id does not depend on where the sweep runs
        assert_eq!(s.expand(Path::new("/elsewhere"), Profile::Quick)[5].id, trials[5].id);
        assert_ne!(s.expand(Path::new("/x"), Profile::Paper)[5].id, trials[5].id);
    }

    #[test]
    fn cache_keys_change_when_and_only_when_a_relevant_value_does() {
        let s = sweep(GRID).expect("sweep");
        let trials = s.expand(Path::new("/x"), Profile::Quick);
        let t = trials[0].clone();
        // λ changes neither the prior nor the reward model
        let other_lambda = Trial { lambda: Some(2.5), ..t.clone() };
        assert_eq!(prior_key(&other_lambda), prior_key(&t));
        assert_eq!(reward_key(&other_lambda), reward_key(&t));
        // the preference changes the reward model, not the prior
        let other_pref = Trial { preference: Some("tbr1".into()), ..t.clone() };
        assert_eq!(prior_key(&other_pref), prior_key(&t));
        assert_ne!(reward_key(&other_pref), reward_key(&t));
        // the prior's epochs change the prior only
        let mut more = t.clone();
        more.train.prior_epochs += 1;
        assert_ne!(prior_key(&more), prior_key(&t));
        assert_eq!(reward_key(&more), reward_key(&t));
        // the seed changes the data, hence both
        let seed = Trial { seed: 9, ..t.clone() };
        assert_ne!(prior_key(&seed), prior_key(&t));
        assert_ne!(reward_key(&seed), reward_key(&t));
        let d = SimConfig::default();
        assert_ne!(data_key("adult#003", 0, 100, &d), data_key("adult#003", 0, 101, &d));
        // compression lows in the data change the data, hence both, and the trial's id
        let mut lows = t.clone();
        lows.sim.compression_lows.probability_per_step = 0.02;
        assert_ne!(prior_key(&lows), prior_key(&t));
        assert_ne!(reward_key(&lows), reward_key(&t));
        assert_ne!(hash_of(&lows), hash_of(&t));
        // the default config is left out of the trial file, so earlier sweeps keep their ids
        assert!(!serde_json::to_string(&t).expect("json").contains("compression_lows"));
    }

    #[test]
    fn bad_sweep_files_are_errors_before_any_work() {
        let e = format!("{:#}", sweep(&GRID.replace("tir2", "tir9")).unwrap_err());
        assert!(e.contains("unknown preference 'tir9'"), "{e}");
        let e = format!("{:#}", sweep(&GRID.replace("lambdas = [0, 1, 2.5]", "lambdas = [-1]")).unwrap_err());
        assert!(e.contains("λ must be >= 0"), "{e}");
        let empty = "format_version = 1\nname = \"t\"\n[grid]\npatients = [\"adult#003\"]\nseeds = []\n";
        assert!(format!("{:#}", sweep(empty).unwrap_err()).contains("the grid is empty"));
        let old = GRID.replace("format_version = 1\n", "");
        assert!(format!("{:#}", sweep(&old).unwrap_err()).contains("older sweep layout"));
        let newer = GRID.replace("format_version = 1", "format_version = 2");
        assert!(format!("{:#}", sweep(&newer).unwrap_err()).contains("version 2"));
        let e = format!("{:#}", sweep(&GRID.replace("child#004", "child#099")).unwrap_err());
        assert!(e.contains("child#099"), "{e}");
    }
}
