//! `trainer`'s command line: arguments are parsed (`args`), each command turns them into a
//! library request, calls the library and prints what it did (`collect`, `learn`, `sweep`,
//! `sketch`). Every check of a value lives in the library (values clap parses, such as λ and
//! policies, are checked by their types' parsers, and clap exits with 2); errors end here as
//! exit code 1.

mod args;
mod collect;
mod dataset;
mod learn;
mod sketch;
mod sweep;

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

pub use args::{Cli, Command, EmitEngine};

/// Parses the command line and runs it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    cli.verbosity.init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("trainer: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Record { out, config, force, controller } => {
            collect::record(&out, config.as_deref(), force, &controller)
        }
        Command::Collect { config, out, force, policy } => collect::collect(config.as_deref(), &out, force, &policy),
        Command::Label { data, patient, preference, labels, segment_steps, negated, noise, seed, out } => {
            let config = trainer::labels::LabelConfig {
                preference,
                label_count: labels,
                segment_steps,
                faults: trainer::labels::LabelFaults { negated_fraction: negated, noise_sd: noise },
                seed,
            };
            learn::label(&data, &patient, &config, &out)
        }
        Command::TrainPrior { common, epochs, out } => learn::train_prior(&common, epochs, &out),
        Command::TrainReward { common, labels, allow_outside_unit, out } => {
            learn::train_reward(&common, &labels, allow_outside_unit, &out)
        }
        Command::Tune { common, prior, reward_model, lambda, epochs, out, starts, snapshots, fixed_lambdas } => {
            if starts.is_empty() && snapshots.is_empty() && fixed_lambdas.is_empty() {
                learn::tune(&common, &prior, &reward_model, &lambda, epochs, &out)
            } else {
                let ensemble = learn::SliderEnsemble { starts, snapshots, fixed_lambdas };
                learn::tune_slider_starts(&common, &prior, &reward_model, &ensemble, epochs, &out)
            }
        }
        Command::Evaluate { data, patient, policies, episodes, days, seed, out } => {
            learn::evaluate(&data, &patient, &policies, episodes, days, seed, &out)
        }
        Command::LambdaCurve { data, patient, policy, pid_target, points, episodes, days, seed, out } => {
            learn::lambda_curve(&data, &patient, &policy, pid_target, points, episodes, days, seed, out)
        }
        Command::Direction { data, patient, lambda, reward_model, checkpoint } => {
            let d = trainer::data::load_data(&data, &patient)?;
            let rows = trainer::evaluate::direction::direction(&checkpoint, &d, &lambda, reward_model.as_deref())?;
            print!("{}", trainer::evaluate::direction::markdown(&rows));
            Ok(())
        }
        Command::Departure { data, patient, prior, lambda, checkpoints } => {
            let d = trainer::data::load_data(&data, &patient)?;
            let rows = trainer::evaluate::departure::departures(&d, &prior, &checkpoints, &lambda)?;
            print!("{}", trainer::evaluate::departure::markdown(&rows));
            Ok(())
        }
        Command::PidTable { settings, patients, seeds, targets, episodes, days, out } => {
            let request = trainer::evaluate::pid_table::PidTableRequest {
                settings: settings
                    .iter()
                    .map(|s| trainer::evaluate::pid_table::setting(s))
                    .collect::<Result<Vec<_>>>()?,
                patients,
                seeds,
                targets,
                episodes,
                days,
                out,
            };
            trainer::evaluate::pid_table::run(&sim_server::Catalog::embedded(), &request)?;
            print!("{}", std::fs::read_to_string(request.out.join("pid-table.md"))?);
            Ok(())
        }
        Command::Pipeline(args) => learn::pipeline(args),
        Command::Sweep { file, profile, workers, out, patients, seeds, emit, into } => {
            let emit = emit.zip(into);
            sweep::sweep(&file, profile, workers, out, patients, seeds, emit)
        }
        Command::Trial { configs, claim } => sweep::trial(&configs, claim),
        Command::SweepReport { dirs, out } => sweep::report(&dirs, &out),
        Command::Campaign { file, sync, plan } => sweep::campaign(&file, sync, plan),
        Command::BenchTd3 { updates, warmup, threads, engine, tune, members: None } => {
            learn::bench_td3(updates, warmup, threads, engine, tune)
        }
        Command::BenchTd3 { updates, threads, members: Some(members), .. } => {
            learn::bench_ensemble(members, updates, threads)
        }
        Command::Sketch(args) => sketch::sketch(args),
        Command::Dataset(args) => dataset::dataset(args),
        Command::Twin(a) => {
            let request = trainer::twin::TwinRequest {
                members: a.members,
                holdout_fraction: a.holdout,
                bases: a.bases,
                exclude: a.exclude,
                carb_ratio_g_per_u: a.carb_ratio,
                isf_mg_dl_per_u: a.isf,
                max_iters: a.iterations,
                seed: a.seed,
                loss: a.loss,
                ..trainer::twin::TwinRequest::new(a.data, a.patient, a.out)
            };
            let s = trainer::twin::identify(&sim_server::Catalog::embedded(), &request)?;
            print!("{}", trainer::twin::report(&s));
            Ok(())
        }
        Command::TwinCheck(a) => {
            let request = trainer::twin::check::CheckRequest {
                patients: a.patients,
                days: a.days,
                pid_targets: a.pid_targets,
                basal_multiples: a.basal_multiples,
                episodes: a.episodes,
                episode_days: a.episode_days,
                members: a.members,
                seed: a.seed,
                sim: a.sim_config.as_deref().map(sim_server::SimConfig::load).transpose()?.unwrap_or_default(),
                twin_meals: a.twin_meals,
                work: a.work,
                out: a.out,
            };
            let rows = trainer::twin::check::run(&sim_server::Catalog::embedded(), &request)?;
            print!("{}", trainer::twin::check::markdown(&request, &rows));
            Ok(())
        }
        Command::CriticScale { data, patient, checkpoints } => {
            let d = trainer::data::load_data(&data, &patient)?;
            let scales = trainer::evaluate::critics::critic_scales(&checkpoints, &d)?;
            print!("{}", trainer::evaluate::critics::markdown(&scales));
            Ok(())
        }
        Command::JudgeOffline { data, patient, policy, prior, reward, holdout, epochs, gamma, seed } => {
            dataset::judge_offline(&data, &patient, &policy, prior.as_deref(), &reward, holdout, epochs, gamma, seed)
        }
        Command::PriorCurve { patients, seeds, snapshots, samples, episodes, days, config, sim_preset, out } => {
            let request = trainer::sweep::curve::CurveRequest {
                patients,
                seeds,
                snapshot_epochs: snapshots,
                samples,
                episodes,
                days,
                config: trainer::learn::TrainConfig::resolve(trainer::learn::Profile::Paper, config.as_deref())?,
                sim_preset,
                out,
            };
            let ran = trainer::sweep::curve::run(&sim_server::Catalog::embedded(), &request)?;
            println!("{ran} runs; {}", request.out.join("curve.md").display());
            print!("{}", std::fs::read_to_string(request.out.join("curve.md"))?);
            Ok(())
        }
    }
}
