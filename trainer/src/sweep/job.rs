//! How a sweep's job runs: one trial (`trainer trial`) or a job's trials (those that differ
//! only in λ, tuned as one ensemble), from the shared cache of data, π_priori and reward
//! models to the rows appended to `results.jsonl`. Above [`crate::sweep::trial`] (what a
//! trial is), [`crate::sweep::cache`] and [`crate::sweep::results`].

use crate::data::demonstrator::generate_demonstrator_data;
use crate::data::load_data;
use crate::evaluate::{evaluate, evaluation_seed, summarize, EvalPolicy};
use crate::labels::{label, LabelConfig, LabelFaults, Preference};
use crate::learn::resume::Resume;
use crate::learn::stages::{train_prior, tune};
use crate::learn::{train_reward, Lambda, RewardModel};
use crate::sweep::cache::{cached, data_key, prior_key, reward_key};
use crate::sweep::results::{append_line, simd_level, unix_now_s, ResultRow, RESULTS_FILE, REVISION};
use crate::sweep::trial::{job_key, tuning_state_dir, Arm, Trial};
use anyhow::Context;
use sim_server::Catalog;
use std::path::PathBuf;
use std::time::Instant;

/// Runs one trial and appends its row to the sweep's results file.
pub fn run_trial(t: &Trial) -> anyhow::Result<ResultRow> {
    Ok(run_job(std::slice::from_ref(t))?.remove(0))
}

/// Fails unless `trials` are one job: the same [`job_key`], differing only in λ.
pub fn check_one_job(trials: &[Trial]) -> anyhow::Result<()> {
    let Some(t) = trials.first() else { return Ok(()) };
    let key = job_key(t);
    if let Some(other) = trials.iter().find(|o| job_key(o) != key) {
        anyhow::bail!(
            "trial {} does not share trial {}'s job (the same patient, seed, data, training config, preference and labels, differing only in λ); run it as a job of its own",
            other.index,
            t.index
        );
    }
    Ok(())
}

/// Runs one job — trials that share a [`job_key`] — and appends each trial's row to the
/// sweep's results file: the data, π_priori and the reward model once (cached), the tuning
/// of every λ > 0 as one ensemble (each member's checkpoint is the one a trial alone
/// trains, bit for bit), then each trial's evaluation. The reward model's wall time goes to
/// the job's first trial, and a member's tuning wall time is the ensemble's divided by its
/// members, so that the rows' times add up to the job's.
pub fn run_job(trials: &[Trial]) -> anyhow::Result<Vec<ResultRow>> {
    let Some(t) = trials.first() else { return Ok(Vec::new()) };
    check_one_job(trials)?;
    let started_unix_s = unix_now_s();
    let catalog = Catalog::embedded();
    let cache = t.sweep_dir.join("cache");
    let data_dir = cache.join(format!("data-{}", data_key(&t.patient, t.seed, t.samples, &t.sim)));
    cached(&data_dir, |dir| {
        Ok(generate_demonstrator_data(&catalog, &t.patient, t.samples, t.seed, t.sim.clone(), dir)?)
    })?;
    let data = load_data(&data_dir, &t.patient)?;
    let eval_seed = evaluation_seed(t.seed, data.data_seed)?;
    let mut wall = [0.0; 3];
    // the tuning ensemble's state, kept until every row of the job is in
    let tuning_state = Resume::new(tuning_state_dir(t));
    let policies: Vec<EvalPolicy> = match &t.arm {
        Arm::Pid { target_mg_dl } => vec![EvalPolicy::Pid { target_mg_dl: *target_mg_dl }],
        Arm::Paint(arm) => {
            let prior_dir = cache.join(format!("prior-{}", prior_key(t)));
            // a paper-profile stage takes hours beside another sweep: a stopped job goes on
            // from its last saved state (bit for bit the uninterrupted run's checkpoint)
            let prior_state = Resume::new(prior_dir.with_extension("resume"));
            cached(&prior_dir, |dir| train_prior(&data, &t.train, t.seed, dir, Some(&prior_state)).map(|_| ()))?;
            prior_state.clear();
            let preference: Preference = arm.preference.parse().map_err(anyhow::Error::msg)?;
            let reward_dir = cache.join(format!("reward-{}", reward_key(t, arm)));
            let clock = Instant::now();
            cached(&reward_dir, |dir| {
                let config = LabelConfig {
                    label_count: arm.label_count,
                    faults: LabelFaults { negated_fraction: arm.negated, noise_sd: arm.noise },
                    seed: t.seed,
                    ..LabelConfig::new(preference)
                };
                let labels = label(&data.transitions, &config)?;
                let source = format!("simulated {preference:?}");
                train_reward(&data, &labels.rows, &labels.values, &t.train, t.seed, &source, dir).map(|_| ())
            })?;
            wall[0] = clock.elapsed().as_secs_f64();
            // λ = 0 gives π_priori's actor back bit for bit (tested in td3bc and the
            // pipeline test), so its trial evaluates π_priori without tuning
            let policy_dirs: Vec<PathBuf> = trials
                .iter()
                .map(|m| match m.lambda() {
                    Some(l) if l != 0.0 => m.sweep_dir.join("trials").join(format!("{}-tuned", m.id)),
                    _ => prior_dir.clone(),
                })
                .collect();
            let members: Vec<(Lambda, PathBuf)> = trials
                .iter()
                .zip(&policy_dirs)
                .filter_map(|(m, dir)| m.paint().filter(|p| p.lambda != Lambda::ZERO).map(|p| (p.lambda, dir.clone())))
                .collect();
            if !members.is_empty() {
                let rewards = RewardModel::load(&reward_dir)?.label_all(&data.transitions)?;
                let clock = Instant::now();
                tune(&data, &prior_dir, &rewards, &members, &t.train, t.seed, Some(&tuning_state))?;
                wall[1] = clock.elapsed().as_secs_f64() / members.len() as f64;
            }
            policy_dirs.iter().map(|dir| EvalPolicy::checkpoint("paint".into(), dir)).collect::<anyhow::Result<_>>()?
        }
    };
    let mut rows = Vec::with_capacity(trials.len());
    for (k, (trial, policy)) in trials.iter().zip(policies).enumerate() {
        let clock = Instant::now();
        let results =
            evaluate(&catalog, &data.sim, trial.days, &data.transitions.patient, eval_seed, trial.episodes, &[policy])?;
        let summary = summarize(&results).into_iter().next().context("one policy evaluated")?;
        let mut w = wall;
        w[0] = if k == 0 { wall[0] } else { 0.0 };
        w[1] = if trial.lambda().is_some_and(|l| l != 0.0) { wall[1] } else { 0.0 };
        w[2] = clock.elapsed().as_secs_f64();
        let row = ResultRow {
            trial: trial.clone(),
            summary,
            wall_s: w,
            started_unix_s,
            finished_unix_s: unix_now_s(),
            trainer_revision: REVISION.to_string(),
            simd: simd_level().to_string(),
        };
        append_line(&trial.sweep_dir.join(RESULTS_FILE), &serde_json::to_string(&row)?)?;
        rows.push(row);
    }
    tuning_state.clear();
    Ok(rows)
}
