//! `sim-server`: the simulator's commands. Arguments are parsed here, then handed to the
//! library; errors print with their context and exit non-zero.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sim_server::bench::bench;
use sim_server::generate::{generate, with_threads, GenerateRequest};
use sim_server::glucose_trace::read_glucose_trace;
use sim_server::metrics::glycemic_metrics;
use sim_server::replay::{read_inputs, replay, write_records};
use sim_server::run_config::ServeConfig;
use sim_server::serve::serve;
use sim_server::{Catalog, Integrator, SimConfig};

/// The UVA/Padova T1D simulator (a port of simglucose 0.2.11) and PAINT's virtual patients.
#[derive(Parser)]
#[command(name = "sim-server", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    verbosity: sim_server::logging::Verbosity,
}

#[derive(Subcommand)]
enum Command {
    /// Replay per-minute inputs on the bare patient model (no sensor, pump or controller).
    Replay {
        /// Patient, e.g. adult#003.
        #[arg(long)]
        patient: String,
        /// CSV with the columns minute,CHO_input_g,insulin_U_per_min (others ignored).
        #[arg(long)]
        inputs: PathBuf,
        /// Output CSV (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Folder with simglucose's parameter tables (default: the copies built in).
        #[arg(long, env = "PAINT_PARAMS_DIR")]
        params_dir: Option<PathBuf>,
    },
    /// Generate the PID demonstrator's offline dataset (continuous 10-day episodes).
    Generate {
        /// Comma-separated patients, or all / adolescents / adults / children.
        #[arg(long, default_value = "adolescent#006,adult#003,child#004")]
        patients: String,
        /// Transitions (3-minute steps) per patient.
        #[arg(long, default_value_t = 100_000)]
        samples: u64,
        /// Copies of each patient (independent draws).
        #[arg(long, default_value_t = 1)]
        copies: u32,
        /// Run seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "data/demonstrator")]
        out: PathBuf,
        /// Simulation preset: spec (SPEC §1–3, the default) or paper (the demonstrator the
        /// paper's numbers came from); --config replaces it.
        #[arg(long, conflicts_with = "config", value_parser = clap::builder::PossibleValuesParser::new(sim_server::config::PRESETS))]
        sim_preset: Option<String>,
        /// Simulation config (TOML); default: the built-in defaults of SPEC §1–3.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Replace a dataset already in --out.
        #[arg(long)]
        force: bool,
        /// Folder with simglucose's parameter tables (default: the copies built in).
        #[arg(long, env = "PAINT_PARAMS_DIR")]
        params_dir: Option<PathBuf>,
    },
    /// Glycaemic metrics of a glucose trace in any CSV (mg/dL), as JSON.
    Metrics {
        /// The CSV file.
        #[arg(long)]
        input: PathBuf,
        /// Glucose column (default: the first of cgm_mg_dl, CGM, Gsub_mg_dL, bg_mg_dl, …).
        #[arg(long)]
        column: Option<String>,
    },
    /// Write a simulated dataset's patient as a Nightscout export: entries.json,
    /// treatments.json and profile.json (what `trainer dataset --nightscout` reads).
    ExportNightscout {
        /// Dataset folder (written by `sim-server generate`).
        #[arg(long)]
        data: PathBuf,
        /// Patient (default: the dataset's only one).
        #[arg(long)]
        patient: Option<String>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Minutes between CGM entries: 3 (the simulator's readings) or 5 (a real CGM's).
        #[arg(long, default_value_t = 3)]
        every: u32,
        /// Round as a real upload is (whole mg/dL, 0.05 U, 0.05 U/h, whole grams).
        #[arg(long)]
        round: bool,
        /// First episode's start, UTC epoch ms (a multiple of 3 minutes; default 2026-01-05).
        #[arg(long)]
        start_ms: Option<i64>,
    },
    /// Run the simulator service: publish observations, wait for doses, step, publish
    /// transitions, tick after tick (see `controller serve` and `trainer record`).
    Serve {
        /// Run config (TOML: [run] and [sim.*] sections); default: built-in.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Closed-loop throughput under the PID demonstrator; the last line is JSON.
    Bench {
        /// Comma-separated patients, or all / adolescents / adults / children.
        #[arg(long, default_value = "all")]
        patients: String,
        /// Simulated days per patient.
        #[arg(long, default_value_t = 1)]
        days: u32,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Integrator.
        #[arg(long, value_enum, default_value = "exact")]
        integrator: IntegratorArg,
        /// Run seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum IntegratorArg {
    /// simglucose's DOPRI5, restarted every minute.
    Exact,
}

impl From<IntegratorArg> for Integrator {
    fn from(a: IntegratorArg) -> Self {
        match a {
            IntegratorArg::Exact => Integrator::Exact,
        }
    }
}

fn catalog(params_dir: Option<&PathBuf>) -> Result<Catalog> {
    Ok(match params_dir {
        Some(dir) => Catalog::from_dir(dir)?,
        None => Catalog::embedded(),
    })
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.verbosity.init();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sim-server: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

// One arm per subcommand, each a few lines of argument handling around one library call.
fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Replay { patient, inputs, out, params_dir } => {
            let catalog = catalog(params_dir.as_ref())?;
            let params = catalog.patient(&patient)?;
            let records = replay(params, Integrator::Exact, &read_inputs(&inputs)?)?;
            match out {
                Some(path) => {
                    let file =
                        std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
                    write_records(&mut std::io::BufWriter::new(file), &records)
                        .with_context(|| format!("writing {}", path.display()))?;
                }
                None => write_records(&mut std::io::stdout().lock(), &records).context("writing to standard output")?,
            }
        }
        Command::Generate { patients, samples, copies, seed, out, sim_preset, config, threads, force, params_dir } => {
            let mut config = match (&config, &sim_preset) {
                (Some(path), _) => SimConfig::load(path)?,
                (None, Some(name)) => SimConfig::preset(name)?,
                (None, None) => SimConfig::default(),
            };
            if params_dir.is_some() {
                config.model.params_dir.clone_from(&params_dir);
            }
            let catalog = catalog(config.model.params_dir.as_ref())?;
            let request = GenerateRequest {
                patients: catalog.select(&patients)?,
                copies,
                samples,
                seed,
                out_dir: out,
                overwrite: force,
                config,
            };
            let total = samples * request.patients.len() as u64 * u64::from(copies.max(1));
            let bar = indicatif::ProgressBar::new(total).with_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} transitions, {per_sec}, ETA {eta}")
                    .expect("template"),
            );
            let done = AtomicU64::new(0);
            let start = std::time::Instant::now();
            let sidecar = with_threads(threads, || {
                generate(&catalog, &request, &|n| {
                    done.fetch_add(n, Ordering::Relaxed);
                    bar.inc(n);
                })
            })??;
            bar.finish_and_clear();
            let secs = start.elapsed().as_secs_f64();
            for p in &sidecar.patients {
                println!(
                    "{}: {} transitions, {} episodes ({} terminated), mean action {:.5} U/min -> {}",
                    p.patient,
                    p.rows,
                    p.episodes,
                    p.terminated_episodes,
                    p.mean_action_u_per_min,
                    request.out_dir.join(&p.file).display()
                );
            }
            println!(
                "wrote {} transitions in {secs:.3} s to {} (sidecar dataset.json)",
                done.load(Ordering::Relaxed),
                request.out_dir.display()
            );
        }
        Command::Metrics { input, column } => {
            let trace = read_glucose_trace(&input, column.as_deref())?;
            let metrics = glycemic_metrics(&trace.values_mg_dl).context("empty trace")?;
            let mut json = serde_json::to_value(metrics)?;
            json["file"] = input.display().to_string().into();
            json["column"] = trace.column.into();
            json["blank_rows"] = trace.blank_rows.into();
            json["out_of_range_text_rows"] = trace.out_of_range_text_rows.into();
            println!("{}", serde_json::to_string_pretty(&json)?);
        }
        Command::ExportNightscout { data, patient, out, every, round, start_ms } => {
            let opts = sim_server::nightscout_export::ExportOptions {
                every_minutes: every,
                round,
                start_ms: start_ms.unwrap_or(sim_server::nightscout_export::DEFAULT_START_MS),
            };
            let s = sim_server::nightscout_export::export(&data, patient.as_deref(), &out, &opts)?;
            tracing::info!(
                "export-nightscout: {}: {} entries, {} treatments, {} episodes → {}; body weight {} kg (pass --weight-kg {} to trainer dataset)",
                s.patient,
                s.entries,
                s.treatments,
                s.episodes,
                out.display(),
                s.body_weight_kg,
                s.body_weight_kg
            );
        }
        Command::Serve { config } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let summary = serve(&catalog, &config)?;
            tracing::info!(
                "sim-server: {} ticks x {} patients, {} transitions in {:.2} s ({:.0}/s); {} deadline fallbacks, {} rejected dose batches, {} invalid doses, {} transition batches lost, {:.3} s sending transitions (waits on a full recorder queue included)",
                summary.ticks, summary.patients, summary.transitions_published, summary.wall_s, summary.transitions_per_s,
                summary.deadline_fallback_ticks, summary.rejected_dose_batches, summary.invalid_doses, summary.transition_batches_lost,
                summary.recorder_wait_s
            );
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::Bench { patients, days, threads, integrator, seed } => {
            let catalog = Catalog::embedded();
            let patients = catalog.select(&patients)?;
            let mut config = SimConfig::default();
            config.model.integrator = integrator.into();
            let report = with_threads(threads, || bench(&catalog, config, &patients, days, seed))??;
            tracing::info!(
                "{} patients x {} days on {} threads ({}): {:.0} patient-minutes/s",
                report.patients,
                report.days,
                report.threads,
                report.integrator,
                report.patient_minutes_per_s
            );
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", serde_json::to_string(&report)?)?;
        }
    }
    Ok(())
}
