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
        Command::Record { out, config, force } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let summary = trainer::record::record(&config, &catalog, &out, force, || {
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
