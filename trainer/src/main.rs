//! `trainer`: dataset recording and collection runs. Arguments are parsed here; the
//! library does the work.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use sim_server::run_config::ServeConfig;
use trainer::record::check_complete;

/// PAINT trainer: records datasets from the simulator service (learning comes later).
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
