//! The learning stages as library functions: π_priori (`train-prior`), the reward model
//! (`train-reward`) and PAINT's tuning (`tune`), each reading a dataset and writing a
//! self-contained folder. TD3+BC runs the hand-written update ([`FastAgent`]) on a rayon
//! pool of `RAYON_NUM_THREADS` threads (all cores by default): its numbers do not depend
//! on the thread count. The reward model (burn) trains on one thread, where burn's kernels
//! give the same numbers on every machine.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::data::PatientData;
use crate::learn::checkpoint_io::{check_same_patient, load_networks, save_policy, PolicyRecord};
use crate::learn::config::{Lambda, TrainConfig, TuneCritics, FIT_EPOCHS};
use crate::learn::fast::FastAgent;
use crate::learn::inputs::{fit, Normalization};
use crate::learn::progress::{epoch_bar, epoch_line, log_epoch};
use crate::learn::replay::Replay;
use crate::learn::resume::{self, Resume};
use crate::learn::reward_model::RewardModel;
use crate::learn::td3bc::{train, updates_per_epoch, EpochLog, Networks};

/// Mixed into the tuning seed for fresh critics (`TuneCritics::Fresh`): not π_priori's
/// initial weights again.
const FRESH_CRITICS_SEED: u64 = 0x0063_7269_7469_6373; // "critics"

/// Mixed into the tuning seed for the batches of the `fitted` critics' regression.
const FIT_CRITICS_SEED: u64 = 0x0066_6974_7465_6421; // "fitted!"

/// TD3+BC's α: the Q weight while training π_priori (SPEC §5).
pub const PRIOR_ALPHA: f64 = 2.5;

/// Runs `f` on a one-thread rayon pool (burn's CPU kernels use rayon, and split their work
/// by the pool's size).
pub fn single_threaded<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    on_pool(1, f)
}

/// Runs `f` inside a rayon pool of `threads` threads (0: `RAYON_NUM_THREADS`, else every
/// core). Inside, the update's `rayon::join`s run on the pool's own workers; called from a
/// thread outside any pool, each join would wake a worker and wait for it (the first
/// paper-profile run trained at 190 instead of ~280 updates/s that way).
pub fn on_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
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

/// One learner of a TD3+BC stage: its log prefix, Q weight (α or λ), checkpoint folders
/// (one per checkpoint epoch of the stage) and training record.
struct Member {
    /// Log prefix.
    log_name: String,
    /// The actor's Q weight: α or λ.
    q_weight: f64,
    /// Where its checkpoints go, one per entry of [`Td3Stage::epochs`].
    dirs: Vec<PathBuf>,
    /// What its checkpoints say about how they were made (the epoch logs are added).
    training: serde_json::Value,
}

/// A TD3+BC stage: one learner (π_priori) or an ensemble of them (tuning for several λ),
/// trained on one batch stream.
struct Td3Stage<'a> {
    /// The checkpoints' kind ("prior" or "tuned").
    kind: &'a str,
    /// After how many epochs (ascending) checkpoints are written. The last is the stage's
    /// whole budget and its result.
    epochs: Vec<usize>,
    /// The learners.
    members: Vec<Member>,
    /// Seed of the batch stream (the networks' is already in the agents).
    seed: u64,
    /// Where the stage keeps its state to go on after a stop, if anywhere.
    resume: Option<Resume>,
}

/// Trains `agents` (one per member of `stage`) on `replay` with one batch stream seeded
/// from the stage's seed, writing each member's checkpoint at each of the stage's
/// checkpoint epochs: the normalisation `norm`, the data's action range and its training
/// record with the epoch logs so far. One summary per member, of its last checkpoint; the
/// wall time is the stage's.
fn run_stage(
    data: &PatientData,
    replay: &Replay,
    norm: &Normalization,
    stage: Td3Stage<'_>,
    agents: Vec<FastAgent>,
) -> anyhow::Result<Vec<StageSummary>> {
    on_pool(0, || train_stage(data, replay, norm, stage, agents))
}

fn train_stage(
    data: &PatientData,
    replay: &Replay,
    norm: &Normalization,
    mut stage: Td3Stage<'_>,
    mut agents: Vec<FastAgent>,
) -> anyhow::Result<Vec<StageSummary>> {
    assert_eq!(agents.len(), stage.members.len(), "one agent per member");
    let total = stage.epochs.last().copied().unwrap_or(0);
    let mut rng = ChaCha8Rng::seed_from_u64(stage.seed ^ 0x0074_6433_6263); // "td3bc"
    let q_weights: Vec<f64> = stage.members.iter().map(|m| m.q_weight).collect();
    let mut logs = vec![Vec::new(); agents.len()];
    let (mut done, mut earlier_s) = (0, 0.0);
    let fingerprint = stage.resume.as_ref().map(|r| {
        let config = agents.first().map(|a| a.config().clone()).unwrap_or_default();
        let fingerprint = resume::fingerprint(&config, stage.seed, &q_weights, replay, &agents);
        (r, fingerprint)
    });
    if let Some((r, fingerprint)) = &fingerprint {
        let what = if stage.kind == "prior" { "π_priori" } else { "tuning" };
        if let Some(back) = resume::load_or_start_over(r, fingerprint, &mut agents, &q_weights, what, total) {
            (done, earlier_s, rng, logs) = (back.epochs_done, back.wall_s, back.rng, back.logs);
        }
    }
    // the epoch logs' clock goes on from the stopped run's
    let start = Instant::now();
    let since = Duration::try_from_secs_f64(earlier_s).ok().and_then(|d| start.checked_sub(d)).unwrap_or(start);
    let mut loggers: Vec<_> = stage.members.iter().map(|m| log_epoch(&m.log_name, total)).collect();
    let mut on_epoch = |member: usize, l: &EpochLog| loggers[member](l);
    let mut saved_at = Instant::now();
    for (k, &epochs) in stage.epochs.iter().enumerate() {
        // a resumed state comes after the checkpoints of its epochs were written
        if epochs <= done {
            continue;
        }
        while done < epochs {
            // with a state to keep, epoch by epoch (the same numbers: see `train`)
            let to = if fingerprint.is_some() { done + 1 } else { epochs };
            let more = train(&mut agents, &q_weights, replay, done + 1..=to, &mut rng, since, &mut on_epoch);
            logs.iter_mut().zip(more).for_each(|(logs, more)| logs.extend(more));
            done = to;
            if let Some((r, fingerprint)) = &fingerprint {
                if done < total && saved_at.elapsed() >= r.every {
                    let wall_s = earlier_s + start.elapsed().as_secs_f64();
                    let at = resume::Position { epochs_done: done, wall_s, rng: &rng, logs: &logs };
                    resume::save_or_warn(r, fingerprint, &agents, &q_weights, at);
                    saved_at = Instant::now();
                }
            }
        }
        write_checkpoints(data, norm, stage.kind, &mut stage.members, &agents, &logs, k)?;
    }
    let wall_s = earlier_s + start.elapsed().as_secs_f64();
    let updates = agents.first().map_or(0, |a| (updates_per_epoch(replay, a.config()) * total) as u64);
    Ok(stage
        .members
        .into_iter()
        .zip(logs)
        .map(|(member, epochs)| StageSummary {
            out: member.dirs.last().cloned().unwrap_or_default(),
            epochs,
            updates,
            wall_s,
            updates_per_s: updates as f64 / wall_s,
        })
        .collect())
}

/// Writes each member's `k`-th checkpoint, its training record with the epoch logs so far.
fn write_checkpoints(
    data: &PatientData,
    norm: &Normalization,
    kind: &str,
    members: &mut [Member],
    agents: &[FastAgent],
    logs: &[Vec<EpochLog>],
    k: usize,
) -> anyhow::Result<()> {
    for ((member, agent), logs) in members.iter_mut().zip(agents).zip(logs) {
        member.training["epochs"] = serde_json::json!(logs);
        let record = PolicyRecord {
            patient: &data.transitions.patient,
            kind,
            q_weight: member.q_weight,
            normalization: norm,
            action: data.action,
            training: member.training.clone(),
            slider: agent.slider_training().zip(agent.prior_layers()).map(|(s, p)| (s.spec.clone(), p.to_vec())),
        };
        save_policy(&member.dirs[k], agent, record)?;
    }
    Ok(())
}

/// Trains π_priori on the Magni reward of the dataset and writes its checkpoint. With
/// `resume`, its state is kept there as it trains and a state found there is gone on from
/// (see [`crate::learn::resume`]; the checkpoint equals an uninterrupted run's); the
/// caller removes it once the checkpoint is safe ([`Resume::clear`]).
pub fn train_prior(
    data: &PatientData,
    config: &TrainConfig,
    seed: u64,
    out: &Path,
    resume: Option<&Resume>,
) -> anyhow::Result<StageSummary> {
    prior_stage(data, config, seed, vec![(config.prior_epochs, out.to_path_buf())], resume.cloned())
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
    let summary = prior_stage(data, config, seed, checkpoints.clone(), None)?;
    Ok((summary, checkpoints))
}

fn prior_stage(
    data: &PatientData,
    config: &TrainConfig,
    seed: u64,
    checkpoints: Vec<(usize, PathBuf)>,
    resume: Option<Resume>,
) -> anyhow::Result<StageSummary> {
    config.validate().map_err(anyhow::Error::msg)?;
    let t = &data.transitions;
    let norm = fit(&t.state);
    let replay = Replay::build(t, &t.reward, &norm, data.action, config.td3bc.returns());
    let training = serde_json::json!({
        "stage": "prior", "config": config, "seed": seed, "data": data.dir, "data_seed": data.data_seed,
        "rows": t.len(), "reward": "magni (dataset reward column)",
    });
    let (epochs, dirs) = checkpoints.into_iter().unzip();
    let member = Member { log_name: "prior".into(), q_weight: PRIOR_ALPHA, dirs, training };
    let stage = Td3Stage { kind: "prior", epochs, members: vec![member], seed, resume };
    let agent = FastAgent::new(config.td3bc.clone(), seed);
    let mut summaries = run_stage(data, &replay, &norm, stage, vec![agent])?;
    Ok(summaries.remove(0))
}

/// PAINT's tuning: from π_priori (`prior_dir`), critics on `rewards` (the reward model's
/// labels of every transition), actor anchored to π_priori with the Q weight λ — for every
/// `(λ, checkpoint folder)` of `members` at once, as an ensemble on one batch stream (each
/// member's checkpoint is the one a run of that λ alone writes). One summary per member.
/// With `resume`, the ensemble's state is kept there as it trains and a state found there
/// is gone on from (see [`crate::learn::resume`]; the checkpoints equal an uninterrupted
/// run's); the caller removes it once the checkpoints are safe ([`Resume::clear`]).
pub fn tune(
    data: &PatientData,
    prior_dir: &Path,
    rewards: &[f32],
    members: &[(Lambda, PathBuf)],
    config: &TrainConfig,
    seed: u64,
    resume: Option<&Resume>,
) -> anyhow::Result<Vec<StageSummary>> {
    config.validate().map_err(anyhow::Error::msg)?;
    for (k, (lambda, dir)) in members.iter().enumerate() {
        if let Some((other, _)) = members[..k].iter().find(|(l, d)| l == lambda || d == dir) {
            anyhow::bail!(
                "λ = {lambda} and λ = {other} would be tuned twice or into one folder ({}); give each λ once",
                dir.display()
            );
        }
    }
    if let Some(slider) = &config.slider {
        let Some((_, first_dir)) = members.first() else { anyhow::bail!("no λ to tune: give at least one") };
        if let Some((lambda, _)) = members.iter().find(|(l, _)| l.get() > slider.lambda_max) {
            anyhow::bail!(
                "λ = {lambda} is beyond the slider's range 0..={} (λ bounds the departure from π_priori: ρ = {}·λ normalised action units); give λ <= {}, or set [slider] lambda_max",
                slider.lambda_max,
                slider.radius_per_lambda,
                slider.lambda_max
            );
        }
        let start = SliderStart { critics: slider.critics, dir: first_dir.clone(), fixed_lambda: slider.fixed_lambda };
        let summary = tune_slider(data, prior_dir, rewards, &[start], &[], config, seed, resume)?.remove(0);
        return write_members(first_dir, members, &summary);
    }
    let (checkpoint, mut nets) = load_networks(prior_dir)?;
    check_same_patient(&checkpoint, prior_dir, data)?;
    let t = &data.transitions;
    let norm = checkpoint.meta.normalization.clone();
    (nets.q1, nets.q2) = critics_start(config.tune_critics, data, rewards, &norm, &nets, config, seed);
    let replay = Replay::build(t, rewards, &norm, data.action, config.td3bc.returns());
    let members: Vec<Member> = members
        .iter()
        .map(|(lambda, out)| Member {
            log_name: format!("tune λ={lambda}"),
            q_weight: lambda.get(),
            dirs: vec![out.clone()],
            training: serde_json::json!({
                "stage": "tune", "config": config, "seed": seed, "lambda": lambda, "prior": prior_dir,
                "data": data.dir, "data_seed": data.data_seed, "rows": t.len(), "reward": "reward-model labels",
            }),
        })
        .collect();
    let agents = members
        .iter()
        .map(|_| FastAgent::from_networks(config.td3bc.clone(), &nets, true).with_normaliser(config.tune_normaliser))
        .collect();
    let stage = Td3Stage { kind: "tuned", epochs: vec![config.tune_epochs], members, seed, resume: resume.cloned() };
    run_stage(data, &replay, &norm, stage, agents)
}

/// Mixed into the tuning seed for the slider's per-row λ draws.
const SLIDER_LAMBDA_SEED: u64 = 0x0073_6c69_6465_7221; // "slider!"

/// Where the critics of a tuning start: π_priori's as they are, fresh, or fitted to the
/// labels' return.
fn critics_start(
    critics: TuneCritics,
    data: &PatientData,
    rewards: &[f32],
    norm: &Normalization,
    nets: &Networks,
    config: &TrainConfig,
    seed: u64,
) -> (Vec<controller::checkpoint::Dense>, Vec<controller::checkpoint::Dense>) {
    match critics {
        TuneCritics::Prior => (nets.q1.clone(), nets.q2.clone()),
        TuneCritics::Fresh => {
            let fresh = Networks::init(&config.td3bc, seed ^ FRESH_CRITICS_SEED);
            (fresh.q1, fresh.q2)
        }
        TuneCritics::Fitted => fit_critics(data, rewards, norm, nets, config, seed),
    }
}

/// One slider tuning of an ensemble: where its critics start and its folder.
#[derive(Debug, Clone)]
pub struct SliderStart {
    /// The critics' start.
    pub critics: TuneCritics,
    /// Its checkpoint folder (snapshots in `epoch-N` inside it).
    pub dir: PathBuf,
    /// Tuned for this one λ only (a separately tuned member), not the whole range.
    pub fixed_lambda: Option<f64>,
}

/// The slider's tuning ([`crate::learn::fast::slider`]): one λ-conditioned actor for the
/// whole range (0, λ_max] per start in `starts` (several train as an ensemble on one batch
/// stream, each as it would alone), with a checkpoint after each of `snapshots` epochs
/// (`dir/epoch-N`: the same networks as a run of that many epochs) and the last in `dir`,
/// serving λ_max, not yet checked in closed loop. One summary per start.
#[allow(clippy::too_many_arguments)]
pub fn tune_slider(
    data: &PatientData,
    prior_dir: &Path,
    rewards: &[f32],
    starts: &[SliderStart],
    snapshots: &[usize],
    config: &TrainConfig,
    seed: u64,
    resume: Option<&Resume>,
) -> anyhow::Result<Vec<StageSummary>> {
    config.validate().map_err(anyhow::Error::msg)?;
    let Some(slider) = &config.slider else { anyhow::bail!("the slider's tuning needs a [slider] config") };
    let (checkpoint, nets) = load_networks(prior_dir)?;
    check_same_patient(&checkpoint, prior_dir, data)?;
    let norm = checkpoint.meta.normalization.clone();
    let replay = Replay::build(&data.transitions, rewards, &norm, data.action, config.td3bc.returns());
    let cgm = |k: usize| (norm.mean[k], norm.std[k]);
    let training = crate::learn::fast::slider::SliderTraining {
        spec: slider.spec(nets.actor.iter().map(|d| [d.inputs, d.outputs]).collect()),
        cgm_stats: [cgm(0), cgm(1)],
        seed: seed ^ SLIDER_LAMBDA_SEED,
        critics_read_lambda: slider.critic_policy == crate::learn::config::CriticPolicy::Slider,
        fixed_lambda: slider.fixed_lambda,
        push: slider.push,
        agreement: slider.step == crate::learn::config::SliderStep::Agreement,
    };
    let mut epochs: Vec<usize> = snapshots.iter().copied().filter(|&e| e > 0 && e < config.tune_epochs).collect();
    epochs.push(config.tune_epochs);
    epochs.sort_unstable();
    epochs.dedup();
    let mut agents = Vec::new();
    let mut members = Vec::new();
    // one fit (or fresh draw) per kind of start, shared by the members that start there
    let mut started: Vec<(TuneCritics, Networks)> = Vec::new();
    for start in starts {
        let nets = match started.iter().find(|(c, _)| *c == start.critics) {
            Some((_, n)) => n.clone(),
            None => {
                let mut n = nets.clone();
                (n.q1, n.q2) = critics_start(start.critics, data, rewards, &norm, &nets, config, seed);
                started.push((start.critics, n.clone()));
                n
            }
        };
        let training = crate::learn::fast::slider::SliderTraining {
            fixed_lambda: start.fixed_lambda.or(training.fixed_lambda),
            ..training.clone()
        };
        agents.push(FastAgent::slider(config.td3bc.clone(), &nets, training));
        let last = epochs.len() - 1;
        let dirs = epochs
            .iter()
            .enumerate()
            .map(|(k, e)| if k == last { start.dir.clone() } else { start.dir.join(format!("epoch-{e}")) })
            .collect();
        members.push(Member {
            log_name: match start.fixed_lambda {
                Some(l) => format!("tune slider at λ = {l} only, {:?} critics", start.critics),
                None => format!("tune slider λ∈(0,{}], {:?} critics", slider.lambda_max, start.critics),
            },
            // the λ its checkpoint serves: the range's end, or the one λ it was tuned for
            q_weight: start.fixed_lambda.unwrap_or(slider.lambda_max),
            dirs,
            training: serde_json::json!({
                "stage": "tune", "method": "slider", "config": config, "seed": seed, "prior": prior_dir,
                "critics": start.critics, "fixed_lambda": start.fixed_lambda, "data": data.dir, "data_seed": data.data_seed,
                "rows": data.transitions.len(), "reward": "reward-model labels",
            }),
        });
    }
    let stage = Td3Stage { kind: "tuned", epochs, members, seed, resume: resume.cloned() };
    run_stage(data, &replay, &norm, stage, agents)
}

/// Every member of a slider tuning: the one actor of `tuned` at the member's own λ, in the
/// member's folder (the critics beside it).
fn write_members(
    tuned: &Path,
    members: &[(Lambda, PathBuf)],
    summary: &StageSummary,
) -> anyhow::Result<Vec<StageSummary>> {
    let curve = controller::checkpoint::Checkpoint::load(tuned)?;
    let critics = std::fs::read(tuned.join(controller::checkpoint::CRITIC_FILE))?;
    members
        .iter()
        .map(|(lambda, dir)| {
            let mut c = curve.at_lambda_unchecked(lambda.get());
            c.meta.training["lambda"] = serde_json::json!(lambda);
            c.save_with(dir, &[(controller::checkpoint::CRITIC_FILE, &critics)])?;
            Ok(StageSummary { out: dir.clone(), ..summary.clone() })
        })
        .collect()
}

/// The discounted return Σ_k γ^k r_{t+k} of every row to its episode's end; past a
/// truncation (the data ends, the episode does not) the episode's mean reward is taken to
/// go on for ever, past a termination nothing follows.
pub fn monte_carlo_returns(t: &crate::data::Transitions, rewards: &[f32], gamma: f64) -> Vec<f32> {
    let mut out = vec![0.0f32; t.len()];
    let mut end = t.len();
    while end > 0 {
        let mut start = end - 1;
        while start > 0 && t.episode[start - 1] == t.episode[end - 1] {
            start -= 1;
        }
        let mean = rewards[start..end].iter().map(|&r| f64::from(r)).sum::<f64>() / (end - start) as f64;
        let mut g = if t.terminated[end - 1] { 0.0 } else { mean / (1.0 - gamma) };
        for r in (start..end).rev() {
            g = f64::from(rewards[r]) + gamma * g;
            out[r] = g as f32;
        }
        end = start;
    }
    out
}

/// π_priori's critics regressed onto the labels' Monte Carlo return of the data's actions
/// ([`FIT_EPOCHS`] epochs; a one-step target with γ = 0, so the target is the return
/// itself, and the actor, with a Q weight of 0 and anchored to itself, does not move). One
/// fit serves every member of an ensemble.
fn fit_critics(
    data: &PatientData,
    rewards: &[f32],
    norm: &Normalization,
    nets: &Networks,
    config: &TrainConfig,
    seed: u64,
) -> (Vec<controller::checkpoint::Dense>, Vec<controller::checkpoint::Dense>) {
    let t = &data.transitions;
    let td3 = &config.td3bc;
    // the return of the rewards the tuning's critics will see (standardised first where
    // the config says so; the division by the reward scale is linear and comes after)
    let returns = monte_carlo_returns(t, &td3.reward_norm.apply(rewards), td3.gamma);
    // the return of a row is its whole future: a one-step target with γ = 0 never
    // bootstraps (and, unlike marking every row terminal, adds no absorbing-state term)
    let spec = crate::learn::replay::ReturnSpec {
        n_step: 1,
        gamma: 0.0,
        reward_scale: td3.reward_scale,
        norm: crate::learn::td3bc::RewardNorm::None,
    };
    let replay = Replay::build(t, &returns, norm, data.action, spec);
    let mut agents = vec![FastAgent::from_networks(td3.clone(), nets, true).critics_only()];
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ FIT_CRITICS_SEED);
    let start = Instant::now();
    let mut log = log_epoch("critics fit to the labels' return", FIT_EPOCHS);
    on_pool(0, || {
        train(&mut agents, &[0.0], &replay, 1..=FIT_EPOCHS, &mut rng, start, &mut |_, l: &EpochLog| log(l));
    });
    let (q1, q2) = agents[0].critic_layers();
    (q1.to_vec(), q2.to_vec())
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
