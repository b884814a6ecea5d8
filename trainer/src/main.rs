//! `trainer`: dataset recording and collection runs, and the learning commands (π_priori,
//! labels, reward model, tuning, evaluation, the whole pipeline). Arguments are parsed
//! here; the library does the work.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use sim_server::run_config::ServeConfig;
use trainer::evaluate::{evaluate, write_report, EvalPolicy, EVAL_SEED_OFFSET};
use trainer::record::check_complete;
use trainer::train::{load_data, Profile, TrainConfig};

/// PAINT trainer: records datasets from the simulator service and learns PAINT's policies.
#[derive(Parser)]
#[command(name = "trainer", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Record the transitions of a running `sim-server serve` into a dataset folder.
    Record {
        /// Output folder (same layout as `sim-server generate`).
        #[arg(long)]
        out: PathBuf,
        /// The run config shared with sim-server (TOML); default: built-in.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Replace a dataset already in --out.
        #[arg(long)]
        force: bool,
        /// The policy the controller serves, for the sidecar: pid, basal or a name.
        #[arg(long, default_value = "pid")]
        controller: String,
    },
    /// Label a dataset with a simulated preference (SPEC §4) into a labels file.
    Label {
        /// Dataset folder (from `sim-server generate` or `trainer record`).
        #[arg(long)]
        data: PathBuf,
        /// Patient in the dataset, e.g. adult#003.
        #[arg(long)]
        patient: String,
        /// Preference: tir1-3, tbr1-3, cov1-3, target<T>, meal or compression.
        #[arg(long)]
        preference: trainer::preferences::Preference,
        /// Labelled samples.
        #[arg(long, default_value_t = 10_000)]
        labels: usize,
        /// Length of each contiguous labelled segment, steps.
        #[arg(long, default_value_t = 480)]
        segment_steps: usize,
        /// Fraction of labels replaced by the negated preference.
        #[arg(long, default_value_t = 0.0)]
        negated: f64,
        /// Gaussian label noise, in units of the labels' SD.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// Seed of the segment choice and the faults.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output labels file (CSV: patient,episode,step,reward).
        #[arg(long)]
        out: PathBuf,
    },
    /// Train π_priori (TD3+BC on the Magni reward) and write its checkpoint.
    TrainPrior {
        #[command(flatten)]
        common: Common,
        /// Epochs over the dataset (default: the profile's).
        #[arg(long)]
        epochs: Option<usize>,
        /// Checkpoint folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train the reward model on a labels file (simulated or sketched) and write its folder.
    TrainReward {
        #[command(flatten)]
        common: Common,
        /// Labels file (patient,episode,step,reward).
        #[arg(long)]
        labels: PathBuf,
        /// Accept labels outside [-1, 1] (simulated label noise).
        #[arg(long)]
        allow_outside_unit: bool,
        /// Reward-model folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Tune π_priori towards the reward model's labels with the safety slider λ.
    Tune {
        #[command(flatten)]
        common: Common,
        /// π_priori checkpoint folder.
        #[arg(long)]
        prior: PathBuf,
        /// Reward-model folder.
        #[arg(long)]
        reward_model: PathBuf,
        /// λ >= 0: how far the policy may move from π_priori (0 gives π_priori back).
        #[arg(long)]
        lambda: f64,
        /// Epochs over the dataset (default: the profile's).
        #[arg(long)]
        epochs: Option<usize>,
        /// Checkpoint folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Evaluate policies in closed loop (SPEC §7) and write evaluation.csv and evaluation.md.
    Evaluate {
        /// Dataset the policies were trained on (its sim config and seed are used).
        #[arg(long)]
        data: PathBuf,
        /// Patient.
        #[arg(long)]
        patient: String,
        /// Policies: pid (the data's PID target), pid:TARGET, basal, checkpoint:DIR; repeatable.
        #[arg(long = "policy", required = true)]
        policies: Vec<String>,
        /// Episodes.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Training seed (the evaluation seed is 0x5EED00000000 + this).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The whole chain for one patient: (data) → π_priori → labels → reward model → tuning → evaluation.
    Pipeline {
        /// Dataset folder; default: generate the demonstrator's data for --patient.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Transitions to collect without --data.
        #[arg(long, default_value_t = 100_000)]
        samples: u64,
        /// Without --data: generate in this process instead of through the three processes.
        #[arg(long)]
        in_process: bool,
        /// Patient.
        #[arg(long, default_value = "adult#003")]
        patient: String,
        /// Epoch budget.
        #[arg(long, value_enum, default_value = "quick")]
        profile: Profile,
        /// Preference (simulated feedback).
        #[arg(long, default_value = "tir2")]
        preference: trainer::preferences::Preference,
        /// Labelled samples.
        #[arg(long, default_value_t = 10_000)]
        labels: usize,
        /// Fraction of labels negated.
        #[arg(long, default_value_t = 0.0)]
        negated: f64,
        /// Label noise in units of the labels' SD.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// λ values (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "1")]
        lambda: Vec<f64>,
        /// Training seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Evaluation episodes.
        #[arg(long, default_value_t = 5)]
        episodes: u32,
        /// Days per evaluation episode.
        #[arg(long, default_value_t = 10)]
        days: u32,
        /// Training config (TOML: profile, td3bc, prior_epochs, tune_epochs, reward_model); overrides --profile.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Reuse this π_priori checkpoint (trained on the same --data) instead of training one.
        #[arg(long)]
        prior: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "runs/pipeline")]
        out: PathBuf,
    },
    /// Run a sweep file's grid of trials on a local process pool (resumable), or emit it for Slurm.
    Sweep {
        /// Sweep file (TOML; see sweeps/).
        file: PathBuf,
        /// Epoch budget (a `[train]` table in the file overrides it).
        #[arg(long, value_enum, default_value = "quick")]
        profile: Profile,
        /// Parallel trials (default: one per core; each trial trains on one thread).
        #[arg(long)]
        workers: Option<usize>,
        /// Sweep folder (results, cache, trial configs); default runs/sweep-<name>.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Restrict the grid to these patients (comma-separated).
        #[arg(long, value_delimiter = ',')]
        patients: Option<Vec<String>>,
        /// Restrict the grid to these seeds (comma-separated).
        #[arg(long, value_delimiter = ',')]
        seeds: Option<Vec<u64>>,
        /// Instead of running: `--emit slurm DIR` writes one config per trial and a job-array script into DIR.
        #[arg(long, num_args = 2, value_names = ["ENGINE", "DIR"])]
        emit: Option<Vec<String>>,
    },
    /// Run one trial from its resolved config (what each sweep worker or Slurm task runs).
    Trial {
        /// Trial config (JSON, written by `trainer sweep`).
        config: PathBuf,
    },
    /// Merge the results of sweep folders (from any number of machines) into tables.
    SweepReport {
        /// Sweep folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Report folder (trials.csv, report.md).
        #[arg(long)]
        out: PathBuf,
    },
    /// Time TD3+BC updates (the paper's networks, batch 256); prints one JSON line.
    BenchTd3 {
        /// Timed updates.
        #[arg(long, default_value_t = 2000)]
        updates: u64,
        /// Warm-up updates.
        #[arg(long, default_value_t = 200)]
        warmup: u64,
        /// rayon threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
    },
    /// Draw reward labels over a glucose history in the browser (SPEC §6); the labels file
    /// feeds `train-reward --labels`.
    Sketch {
        /// Dataset folder to label (default: the demo, three weeks of a simulated patient).
        #[arg(long, conflicts_with = "nightscout")]
        data: Option<PathBuf>,
        /// A Nightscout entries export (JSON: `sgv`, `date`) to label.
        #[arg(long)]
        nightscout: Option<PathBuf>,
        /// The Nightscout treatments export (JSON: insulin, carbs, temp basals).
        #[arg(long, requires = "nightscout")]
        treatments: Option<PathBuf>,
        /// Units of the entries' `sgv`.
        #[arg(long, value_enum, default_value_t = trainer::nightscout::Units::Auto)]
        units: trainer::nightscout::Units,
        /// Patient: one of --data's (default: its only one), or the name for --nightscout records.
        #[arg(long)]
        patient: Option<String>,
        /// Labels file, read back if it exists and saved as you draw [default: sketch-labels.csv;
        /// the demo's: DEMO_DIR/labels.csv].
        #[arg(long)]
        labels: Option<PathBuf>,
        /// Folder the demo's dataset is generated into.
        #[arg(long, default_value = "sketch-demo")]
        demo_dir: PathBuf,
        /// Port (0 picks a free one).
        #[arg(long, default_value_t = 8787)]
        port: u16,
        /// Address to listen on; the default keeps the page on this machine.
        #[arg(long, default_value = "127.0.0.1")]
        bind: std::net::IpAddr,
    },
    /// Launch sim-server and controller, record their run, and summarise it.
    Collect {
        /// Run config (TOML); default: a small demonstrator dataset (3 median patients, 10 days).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "data/collect")]
        out: PathBuf,
        /// Replace a dataset already in --out.
        #[arg(long)]
        force: bool,
        /// Policy for the controller: pid or basal.
        #[arg(long, default_value = "pid")]
        policy: String,
    },
}

/// Arguments every training command takes.
#[derive(clap::Args)]
struct Common {
    /// Dataset folder (from `sim-server generate` or `trainer record`).
    #[arg(long)]
    data: PathBuf,
    /// Patient in the dataset.
    #[arg(long)]
    patient: String,
    /// Epoch budget.
    #[arg(long, value_enum, default_value = "quick")]
    profile: Profile,
    /// Training config (TOML); overrides --profile.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn train_config(profile: Profile, file: Option<&std::path::Path>) -> Result<TrainConfig> {
    let Some(path) = file else { return Ok(TrainConfig::for_profile(profile)) };
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
    let config: TrainConfig = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    config.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(config)
}

fn eval_policy(spec: &str, data_pid_target: f64) -> Result<EvalPolicy> {
    Ok(match spec {
        "pid" => EvalPolicy::Pid { target_mg_dl: data_pid_target },
        "basal" => EvalPolicy::Basal,
        _ => {
            if let Some(t) = spec.strip_prefix("pid:") {
                let target: f64 = t.parse().map_err(|_| anyhow::anyhow!("--policy {spec}: '{t}' is not a number"))?;
                EvalPolicy::Pid { target_mg_dl: target }
            } else if let Some(dir) = spec.strip_prefix("checkpoint:") {
                let checkpoint = controller::checkpoint::Checkpoint::load(std::path::Path::new(dir))?;
                EvalPolicy::Checkpoint { name: dir.to_string(), checkpoint: std::sync::Arc::new(checkpoint) }
            } else {
                anyhow::bail!("unknown policy '{spec}': use pid, pid:TARGET, basal or checkpoint:DIR");
            }
        }
    })
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("trainer: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Record { out, config, force, controller } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let label = trainer::record::controller_label(&controller);
            let summary = trainer::record::record(&config, &catalog, &out, force, &label, || {
                eprintln!("trainer: recording run '{}' into {}", config.run.name, out.display());
                Ok(())
            })?;
            eprintln!(
                "trainer: received {} transitions of {} published ({} ticks missed)",
                summary.transitions_received,
                summary.transitions_published.map_or("?".into(), |p| p.to_string()),
                summary.ticks_missed
            );
            println!("{}", serde_json::to_string(&summary)?);
            check_complete(&summary)?;
        }
        Command::Label { data, patient, preference, labels, segment_steps, negated, noise, seed, out } => {
            if !((0.0..=1.0).contains(&negated) && noise >= 0.0 && noise.is_finite()) {
                anyhow::bail!("--negated must be in [0, 1] and --noise >= 0");
            }
            let t = trainer::dataset::load_patient(&data, &patient)?;
            let config = trainer::labelling::LabelConfig {
                preference,
                label_count: labels,
                segment_steps,
                faults: trainer::preferences::LabelFaults { negated_fraction: negated, noise_sd: noise },
                seed,
            };
            let l = trainer::labelling::label(&t, &config)?;
            trainer::labels_file::write_labels(&out, &t, &l)?;
            println!(
                "labelled {} of {} samples of {} with {preference:?} into {}",
                l.rows.len(),
                t.len(),
                t.patient,
                out.display()
            );
        }
        Command::TrainPrior { common, epochs, out } => {
            let mut config = train_config(common.profile, common.config.as_deref())?;
            config.prior_epochs = epochs.unwrap_or(config.prior_epochs);
            let data = load_data(&common.data, &common.patient)?;
            let s = trainer::train::train_prior(&data, &config, common.seed, &out)?;
            println!(
                "π_priori for {}: {} updates in {:.1} s ({:.0} updates/s) → {}",
                data.transitions.patient,
                s.updates,
                s.wall_s,
                s.updates_per_s,
                out.display()
            );
        }
        Command::TrainReward { common, labels, allow_outside_unit, out } => {
            let config = train_config(common.profile, common.config.as_deref())?;
            let data = load_data(&common.data, &common.patient)?;
            let rows = trainer::labels_file::read_labels(&labels, allow_outside_unit)?;
            let (rows, values) = trainer::train::label_rows(&data.transitions, &rows, &labels)?;
            let source = labels.display().to_string();
            let m = trainer::train::train_reward(&data, &rows, &values, &config, common.seed, &source, &out)?;
            let tr = &m.meta.training;
            println!(
                "reward model for {}: {} labels, best held-out MSE {:.5} at epoch {} of {} ({:.1} s) → {}",
                data.transitions.patient,
                rows.len(),
                tr.best_holdout_mse,
                tr.best_epoch,
                tr.epochs,
                tr.wall_s,
                out.display()
            );
        }
        Command::Tune { common, prior, reward_model, lambda, epochs, out } => {
            let mut config = train_config(common.profile, common.config.as_deref())?;
            config.tune_epochs = epochs.unwrap_or(config.tune_epochs);
            if !(lambda.is_finite() && lambda >= 0.0) {
                anyhow::bail!("--lambda {lambda}: λ must be a number >= 0");
            }
            let data = load_data(&common.data, &common.patient)?;
            let model = trainer::reward_model::RewardModel::load(&reward_model)?;
            let rewards = model.label_all(&data.transitions)?;
            let s = trainer::train::tune(&data, &prior, &rewards, lambda, &config, common.seed, &out)?;
            println!(
                "tuned {} with λ = {lambda}: {} updates in {:.1} s ({:.0} updates/s) → {}",
                data.transitions.patient,
                s.updates,
                s.wall_s,
                s.updates_per_s,
                out.display()
            );
        }
        Command::Evaluate { data, patient, policies, episodes, days, seed, out } => {
            let d = load_data(&data, &patient)?;
            let policies =
                policies.iter().map(|p| eval_policy(p, d.sim.demonstrator.target_mg_dl)).collect::<Result<Vec<_>>>()?;
            let eval_seed = EVAL_SEED_OFFSET + seed;
            if eval_seed == d.data_seed {
                anyhow::bail!("the evaluation seed {eval_seed} equals the dataset's seed; use another --seed");
            }
            let catalog = sim_server::Catalog::embedded();
            let results = evaluate(&catalog, &d.sim, days, &d.transitions.patient, eval_seed, episodes, &policies)?;
            let title =
                format!("{}: {episodes} episodes of {days} days on evaluation seed {eval_seed}", d.transitions.patient);
            let summaries = write_report(&out, &title, &results)?;
            print!("{}", trainer::evaluate::markdown(&title, &summaries));
            println!("\nwrote {}/evaluation.csv and evaluation.md", out.display());
        }
        Command::Pipeline {
            data,
            samples,
            in_process,
            patient,
            profile,
            preference,
            labels,
            negated,
            noise,
            lambda,
            seed,
            episodes,
            days,
            config,
            prior,
            out,
        } => {
            if !((0.0..=1.0).contains(&negated) && noise >= 0.0 && noise.is_finite()) {
                anyhow::bail!("--negated must be in [0, 1] and --noise >= 0");
            }
            let request = trainer::pipeline::PipelineRequest {
                data,
                generate_samples: samples,
                in_process,
                patient,
                config: train_config(profile, config.as_deref())?,
                preference,
                label_count: labels,
                segment_steps: 480,
                faults: trainer::preferences::LabelFaults { negated_fraction: negated, noise_sd: noise },
                lambdas: lambda,
                seed,
                eval_episodes: episodes,
                eval_days: days,
                prior,
                out: out.clone(),
            };
            let catalog = sim_server::Catalog::embedded();
            let s = trainer::pipeline::run(&catalog, &request)?;
            let text = std::fs::read_to_string(out.join("evaluation.md"))?;
            print!("{text}");
            let [d, p, r, t, e] = s.stage_wall_s;
            let rate = s.prior.as_ref().map_or("reused".to_string(), |p| format!("{:.0} updates/s", p.updates_per_s));
            println!(
                "\nstages: data {d:.1} s, π_priori {p:.1} s ({rate}), labels + reward model {r:.1} s, tuning {t:.1} s, evaluation {e:.1} s"
            );
            println!("wrote {} (checkpoints, labels, reward model, evaluation.csv/md, pipeline.json)", out.display());
        }
        Command::Sweep { file, profile, workers, out, patients, seeds, emit } => {
            let mut sweep = trainer::sweep::SweepFile::load(&file)?;
            if let Some(p) = patients {
                sweep.grid.patients = p;
            }
            if let Some(s) = seeds {
                sweep.grid.seeds = s;
            }
            sweep.validate()?;
            let exe = std::env::current_exe()?;
            match emit {
                Some(e) => {
                    if e[0] != "slurm" {
                        anyhow::bail!("--emit {}: the engine must be slurm", e[0]);
                    }
                    let dir = std::path::absolute(&e[1])?;
                    let trials = sweep.expand(&dir, profile);
                    let script = trainer::sweep::emit_slurm(&dir, &trials, &exe)?;
                    println!(
                        "wrote {} trial configs and {}; submit with: sbatch {}",
                        trials.len(),
                        script.display(),
                        script.display()
                    );
                }
                None => {
                    let dir = std::path::absolute(
                        out.unwrap_or_else(|| PathBuf::from(format!("runs/sweep-{}", sweep.name))),
                    )?;
                    let trials = sweep.expand(&dir, profile);
                    let workers =
                        workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
                    let start = std::time::Instant::now();
                    let ran = trainer::sweep::run_local(&dir, &trials, workers, &exe)?;
                    let hours = start.elapsed().as_secs_f64() / 3600.0;
                    let rows = trainer::sweep::report(std::slice::from_ref(&dir), &dir.join("report"))?;
                    println!(
                        "ran {ran} trials in {:.1} min ({:.1} trials/hour on {workers} workers); {} rows; report in {}",
                        hours * 60.0,
                        if hours > 0.0 { ran as f64 / hours } else { 0.0 },
                        rows.len(),
                        dir.join("report").display()
                    );
                }
            }
        }
        Command::Trial { config } => {
            let text =
                std::fs::read_to_string(&config).map_err(|e| anyhow::anyhow!("reading {}: {e}", config.display()))?;
            let trial: trainer::sweep::Trial = serde_json::from_str(&text).map_err(|e| {
                anyhow::anyhow!("{} is not a trial config (write them with `trainer sweep`): {e}", config.display())
            })?;
            let row = trainer::sweep::run_trial(&trial)?;
            println!("{}", serde_json::to_string(&row)?);
        }
        Command::SweepReport { dirs, out } => {
            let rows = trainer::sweep::report(&dirs, &out)?;
            print!("{}", std::fs::read_to_string(out.join("report.md"))?);
            println!("\n{} trials → {}/trials.csv and report.md", rows.len(), out.display());
        }
        Command::BenchTd3 { updates, warmup, threads } => {
            let r = trainer::td3bc::bench(updates, warmup, threads)?;
            eprintln!("burn flex: {:.0} TD3+BC updates/s ({} threads)", r.updates_per_s, r.threads);
            println!("{}", serde_json::to_string(&r)?);
        }
        Command::Sketch { data, nightscout, treatments, units, patient, labels, demo_dir, port, bind } => {
            sketch(SketchArgs { data, nightscout, treatments, units, patient, labels, demo_dir, port, bind })?;
        }
        Command::Collect { config, out, force, policy } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let s = trainer::collect::collect(&config, &catalog, &out, force, &policy)?;
            let sim = &s.simulator;
            println!(
                "collected {} ticks x {} patients = {} transitions into {} in {:.2} s ({:.0} transitions/s)",
                s.ticks,
                s.patients,
                s.record.transitions_received,
                out.display(),
                s.wall_s,
                s.transitions_per_s
            );
            println!(
                "recorded {} of {} published; deadline fallbacks {}, rejected dose batches {}, invalid doses {}, lost transition batches {}",
                s.record.transitions_received,
                s.record.transitions_published.map_or("?".into(), |p| p.to_string()),
                sim["deadline_fallback_ticks"],
                sim["rejected_dose_batches"],
                sim["invalid_doses"],
                sim["transition_batches_lost"]
            );
            println!("{}", serde_json::to_string(&s)?);
            check_complete(&s.record)?;
        }
    }
    Ok(())
}

struct SketchArgs {
    data: Option<PathBuf>,
    nightscout: Option<PathBuf>,
    treatments: Option<PathBuf>,
    units: trainer::nightscout::Units,
    patient: Option<String>,
    labels: Option<PathBuf>,
    demo_dir: PathBuf,
    port: u16,
    bind: std::net::IpAddr,
}

fn sketch(a: SketchArgs) -> Result<()> {
    use std::io::Write;
    use trainer::sketch::{bind, serve, write_demo, LabelStore, Series};
    let (series, default_labels) = match (&a.data, &a.nightscout) {
        (Some(dir), _) => (Series::from_dataset(dir, a.patient.as_deref())?, PathBuf::from("sketch-labels.csv")),
        (None, Some(entries)) => {
            let import = trainer::nightscout::import(entries, a.treatments.as_deref(), a.units)?;
            let r = &import.report;
            eprintln!(
                "sketch: imported {} readings ({}; {} duplicates, {} out of order, {} non-CGM entries skipped), {} treatments ({} duplicates, {} skipped) onto {} steps of 3 min, {} of them gaps",
                r.readings, r.units, r.duplicate_readings, r.out_of_order, r.skipped_entries, r.treatments,
                r.duplicate_treatments, r.skipped_treatments, import.len(), r.gap_steps
            );
            let name = a.patient.clone().unwrap_or_else(|| "nightscout".into());
            let source = format!("{name} ({} steps from {})", import.len(), entries.display());
            (Series::from_import(&import, &name, source), PathBuf::from("sketch-labels.csv"))
        }
        (None, None) => {
            let dir = a.demo_dir.join("data");
            eprintln!(
                "sketch: generating the demo, {} days of {} under the PID demonstrator, into {}",
                trainer::sketch::DEMO_SAMPLES / 480,
                trainer::sketch::DEMO_PATIENT,
                dir.display()
            );
            write_demo(&dir)?;
            (Series::from_dataset(&dir, None)?, a.demo_dir.join("labels.csv"))
        }
    };
    let labels_path = a.labels.unwrap_or(default_labels);
    let mut store = LabelStore::open(&labels_path, &series)?;
    let listener = bind(a.bind, a.port)?;
    let addr = listener.local_addr()?;
    println!(
        "sketch: open http://{addr}/ to label {}; {} labels so far, saved to {} as you draw (Ctrl+C stops)",
        series.source,
        store.count(),
        labels_path.display()
    );
    if let Some(hint) = &series.train_hint {
        println!("sketch: then train the reward model: {}", hint.replace("LABELS", &labels_path.display().to_string()));
    }
    std::io::stdout().flush()?;
    if !a.bind.is_loopback() {
        eprintln!(
            "sketch: warning: listening on {} — anyone who can reach this machine can read and change these records",
            a.bind
        );
    }
    serve(listener, &series, &mut store)
}
