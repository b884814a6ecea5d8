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
    #[command(flatten)]
    verbosity: sim_server::logging::Verbosity,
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
        /// λ to serve a slider checkpoint at (within its safe range; default: the λ it was
        /// saved with). `controller set-lambda` moves it while the controller runs.
        #[arg(long)]
        lambda: Option<f64>,
    },
    /// Move the slider of the running controller of a run: λ takes effect from the next
    /// tick (refused, and logged, beyond the policy's safe range).
    SetLambda {
        /// λ (>= 0; 0 is π_priori).
        #[arg(long)]
        lambda: f64,
        /// The run config shared with the controller (its run.name); default: built-in.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seconds to wait for a controller to listen.
        #[arg(long, default_value_t = 10.0)]
        timeout_s: f64,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    cli.verbosity.init();
    match run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("controller: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::SetLambda { lambda, config, timeout_s } => {
            let (config, _) = ServeConfig::load_with_catalog(config.as_deref())?;
            let sequence =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64);
            let timeout = std::time::Duration::try_from_secs_f64(timeout_s)
                .map_err(|_| anyhow::anyhow!("--timeout-s {timeout_s} is not a number of seconds"))?;
            let reply = controller::service::send_lambda(&config.run.name, lambda, sequence, timeout)?;
            if reply.taken == 0 {
                anyhow::bail!(
                    "λ = {lambda} refused by the controller of run '{}' (its log says why); it serves λ = {}",
                    config.run.name,
                    reply.lambda
                );
            }
            tracing::info!(
                "controller: λ = {} taken by the controller of run '{}' from tick {} (command {sequence})",
                reply.lambda,
                config.run.name,
                reply.from_tick
            );
        }
        Command::Serve { policy, config, lambda } => {
            let (config, catalog) = ServeConfig::load_with_catalog(config.as_deref())?;
            let summary = controller::service::serve(&policy, lambda, &config, &catalog)?;
            tracing::info!(
                "controller: served {} batches with '{}', {} doses replaced by the scheduled basal, {} stale batches skipped",
                summary.batches, summary.policy, summary.doses_replaced, summary.skipped_batches
            );
            println!("{}", serde_json::to_string(&summary)?);
        }
    }
    Ok(())
}
