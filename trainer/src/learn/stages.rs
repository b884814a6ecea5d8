//! The learning stages as library functions: π_priori (`train-prior`), the reward model
//! (`train-reward`) and PAINT's tuning (`tune`), each reading a dataset and writing a
//! self-contained folder. Training runs on one thread (burn's `flex` backend was fastest
//! here single-threaded, and the numbers then do not depend on the machine's core count).

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::data::PatientData;
use crate::learn::checkpoint_io::{check_same_patient, load_networks, save_policy, PolicyRecord};
use crate::learn::config::{Lambda, TrainConfig};
use crate::learn::inputs::{fit, Normalization};
use crate::learn::progress::{epoch_bar, epoch_line, log_epoch};
use crate::learn::replay::Replay;
use crate::learn::reward_model::RewardModel;
use crate::learn::td3bc::{train, updates_per_epoch, Agent, EpochLog};

/// TD3+BC's α: the Q weight while training π_priori (SPEC §5).
pub const PRIOR_ALPHA: f64 = 2.5;

/// Runs `f` on a one-thread rayon pool (burn's CPU kernels use rayon).
pub fn single_threaded<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

/// What a training stage wrote.
#[derive(Debug, Clone, Serialize)]
pub struct StageSummary {
    /// Output folder.
    pub out: PathBuf,
    /// Epoch logs.
    pub epochs: Vec<EpochLog>,
    /// TD3+BC updates run.
    pub updates: u64,
    /// Seconds.
    pub wall_s: f64,
    /// Updates per second.
    pub updates_per_s: f64,
}

/// A TD3+BC stage: what it is called in the log and the checkpoint, and how it trains.
struct Td3Stage<'a> {
    /// Log prefix.
    log_name: String,
    /// The checkpoint's kind ("prior" or "tuned").
    kind: &'a str,
    /// Where its checkpoints go: after how many epochs (ascending), into which folder. The
    /// last is the stage's whole budget and its result.
    checkpoints: Vec<(usize, PathBuf)>,
    /// The actor's Q weight: α or λ.
    q_weight: f64,
    /// Seed of the networks (already in the agent) and of the batch stream.
    seed: u64,
}

/// Builds the agent with `make_agent` and trains it on `replay` on one thread (a batch
/// stream seeded from the stage's seed), writing a checkpoint at each of the stage's
/// checkpoint epochs: the normalisation `norm`, the data's action range and `training`
/// with the epoch logs so far. The summary is the last checkpoint's.
fn run_stage(
    data: &PatientData,
    replay: &Replay,
    norm: &Normalization,
    stage: Td3Stage<'_>,
    make_agent: impl FnOnce() -> Agent + Send,
    mut training: serde_json::Value,
) -> anyhow::Result<StageSummary> {
    let total = stage.checkpoints.last().map_or(0, |c| c.0);
    single_threaded(|| {
        let mut agent = make_agent();
        let mut rng = ChaCha8Rng::seed_from_u64(stage.seed ^ 0x0074_6433_6263); // "td3bc"
        let start = Instant::now();
        let mut log = log_epoch(&stage.log_name, total);
        let (mut logs, mut done, mut wall_s) = (Vec::new(), 0, 0.0);
        let mut out = PathBuf::new();
        for (epochs, dir) in &stage.checkpoints {
            logs.extend(train(&mut agent, replay, done + 1..=*epochs, stage.q_weight, &mut rng, start, &mut log));
            wall_s = start.elapsed().as_secs_f64();
            done = *epochs;
            training["epochs"] = serde_json::json!(logs);
            let record = PolicyRecord {
                patient: &data.transitions.patient,
                kind: stage.kind,
                q_weight: stage.q_weight,
                normalization: norm,
                action: data.action,
                training: training.clone(),
            };
            save_policy(dir, &agent, record)?;
            out.clone_from(dir);
        }
        let updates = (updates_per_epoch(replay, agent.config()) * total) as u64;
        Ok(StageSummary { out, epochs: logs, updates, wall_s, updates_per_s: updates as f64 / wall_s })
    })
}

/// Trains π_priori on the Magni reward of the dataset and writes its checkpoint.
pub fn train_prior(data: &PatientData, config: &TrainConfig, seed: u64, out: &Path) -> anyhow::Result<StageSummary> {
    prior_stage(data, config, seed, vec![(config.prior_epochs, out.to_path_buf())])
}

/// π_priori as [`train_prior`] trains it for `config.prior_epochs`, with a checkpoint in
/// `out/epoch-N` after each of `snapshot_epochs` (the budget itself included): the same
/// networks at each epoch as a run of that many epochs. Returns the folders, by epoch.
pub fn train_prior_snapshots(
    data: &PatientData,
    config: &TrainConfig,
    seed: u64,
    snapshot_epochs: &[usize],
    out: &Path,
) -> anyhow::Result<(StageSummary, Vec<(usize, PathBuf)>)> {
    let mut epochs: Vec<usize> =
        snapshot_epochs.iter().copied().filter(|&e| e > 0 && e < config.prior_epochs).collect();
    epochs.push(config.prior_epochs);
    epochs.sort_unstable();
    epochs.dedup();
    let checkpoints: Vec<(usize, PathBuf)> = epochs.iter().map(|&e| (e, out.join(format!("epoch-{e}")))).collect();
    let summary = prior_stage(data, config, seed, checkpoints.clone())?;
    Ok((summary, checkpoints))
}

fn prior_stage(
    data: &PatientData,
    config: &TrainConfig,
    seed: u64,
    checkpoints: Vec<(usize, PathBuf)>,
) -> anyhow::Result<StageSummary> {
    config.validate().map_err(anyhow::Error::msg)?;
    let t = &data.transitions;
    let norm = fit(&t.state);
    let replay = Replay::build(t, &t.reward, &norm, data.action, config.td3bc.returns());
    let training = serde_json::json!({
        "stage": "prior", "config": config, "seed": seed, "data": data.dir, "data_seed": data.data_seed,
        "rows": t.len(), "reward": "magni (dataset reward column)",
    });
    let stage = Td3Stage { log_name: "prior".into(), kind: "prior", checkpoints, q_weight: PRIOR_ALPHA, seed };
    run_stage(data, &replay, &norm, stage, || Agent::new(config.td3bc.clone(), seed), training)
}

/// PAINT's tuning: from π_priori (`prior_dir`), critics on `rewards` (the reward model's
/// labels of every transition), actor anchored to π_priori with the Q weight `lambda`.
pub fn tune(
    data: &PatientData,
    prior_dir: &Path,
    rewards: &[f32],
    lambda: Lambda,
    config: &TrainConfig,
    seed: u64,
    out: &Path,
) -> anyhow::Result<StageSummary> {
    config.validate().map_err(anyhow::Error::msg)?;
    let (checkpoint, actor, critic) = load_networks(prior_dir)?;
    check_same_patient(&checkpoint, prior_dir, data)?;
    let t = &data.transitions;
    let norm = checkpoint.meta.normalization.clone();
    let replay = Replay::build(t, rewards, &norm, data.action, config.td3bc.returns());
    let training = serde_json::json!({
        "stage": "tune", "config": config, "seed": seed, "lambda": lambda, "prior": prior_dir,
        "data": data.dir, "data_seed": data.data_seed, "rows": t.len(), "reward": "reward-model labels",
    });
    let stage = Td3Stage {
        log_name: format!("tune λ={lambda}"),
        kind: "tuned",
        checkpoints: vec![(config.tune_epochs, out.to_path_buf())],
        q_weight: lambda.get(),
        seed,
    };
    let make_agent = || Agent::from_networks(config.td3bc.clone(), actor, critic, true, seed);
    run_stage(data, &replay, &norm, stage, make_agent, training)
}

/// Trains the reward model on labelled rows and writes its folder.
pub fn train_reward(
    data: &PatientData,
    rows: &[usize],
    labels: &[f32],
    config: &TrainConfig,
    seed: u64,
    labels_source: &str,
    out: &Path,
) -> anyhow::Result<RewardModel> {
    config.validate().map_err(anyhow::Error::msg)?;
    let t = &data.transitions;
    let norm = fit(&t.state);
    let max = config.reward_model.max_epochs;
    let bar = epoch_bar("reward model", max);
    let model = single_threaded(|| {
        RewardModel::train(
            t,
            rows,
            labels,
            &norm,
            data.action,
            &config.reward_model,
            seed,
            labels_source,
            &mut |epoch, train_mse, holdout_mse, wall_s| {
                let line = format!(
                    "reward model epoch {epoch}/{max}: train MSE {train_mse:.5}, held-out MSE {holdout_mse:.5}, {wall_s:.1} s"
                );
                epoch_line(&bar, line);
            },
        )
    })?;
    bar.finish_and_clear();
    model.save(out)?;
    Ok(model)
}
