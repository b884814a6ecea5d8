//! `controller`: the controller service. Arguments are parsed here; the library serves.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use controller::PolicySpec;
use sim_server::run_config::ServeConfig;

/// Insulin controller: answers the simulator's observation batches with basal doses.
#[derive(Parser)]
#[command(name = "controller", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve a policy to `sim-server serve` until its run ends.
    Serve {
        /// pid (the SPEC §2 demonstrator), basal (scheduled basal) or checkpoint:DIR.
        #[arg(long, default_value = "pid")]
        policy: PolicySpec,
        /// The run config shared with sim-server (TOML); default: built-in.
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn main() -> std::process::ExitCode {
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("controller: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Serve { policy, config } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let summary = controller::service::serve(&policy, &config, &catalog)?;
            eprintln!(
                "controller: served {} batches with '{}', {} doses replaced by the scheduled basal, {} stale batches skipped",
                summary.batches, summary.policy, summary.doses_replaced, summary.skipped_batches
            );
            println!("{}", serde_json::to_string(&summary)?);
        }
    }
    Ok(())
}
