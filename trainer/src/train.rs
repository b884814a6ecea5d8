//! The learning commands as library functions: π_priori (`train-prior`), the reward model
//! (`train-reward`) and PAINT's tuning (`tune`), each reading a dataset folder and writing a
//! self-contained folder. Training runs on one thread (burn's `flex` backend was fastest
//! here single-threaded, and the numbers then do not depend on the machine's core count).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use controller::checkpoint::{
    read_layers, write_layers, ActionRange, Checkpoint, CheckpointMeta, CRITIC_FILE, FORMAT, FORMAT_VERSION,
    STATE_LAYOUT,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::dataset::{load_patient, load_sidecar, Transitions};
use crate::labels_file::LabelRow;
use crate::nets::{devices, Actor, Mlp, TwinCritic};
use crate::normalization::{fit, Normalization};
use crate::reward_model::{RewardModel, RewardModelConfig};
use crate::td3bc::{train, Agent, EpochLog, Replay, Td3BcConfig};

/// TD3+BC's α: the Q weight while training π_priori (SPEC §5).
pub const PRIOR_ALPHA: f64 = 2.5;

/// Epoch budgets: `paper` is the paper's (300 π_priori, 150 tuning, ≤ 500 reward model);
/// `quick` finishes the whole pipeline in minutes on 2 cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Reduced epochs.
    Quick,
    /// The paper's epochs.
    Paper,
}

/// The resolved training configuration of one pipeline (written into every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Profile the epochs came from.
    pub profile: Profile,
    /// TD3+BC hyperparameters.
    pub td3bc: Td3BcConfig,
    /// π_priori epochs over the dataset.
    pub prior_epochs: usize,
    /// Tuning epochs over the dataset.
    pub tune_epochs: usize,
    /// Reward model.
    pub reward_model: RewardModelConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::for_profile(Profile::Quick)
    }
}

impl TrainConfig {
    /// The configuration of a profile.
    pub fn for_profile(profile: Profile) -> Self {
        let (prior_epochs, tune_epochs, max_epochs, patience) = match profile {
            Profile::Quick => (20, 10, 60, 10),
            Profile::Paper => (300, 150, 500, 20),
        };
        Self {
            profile,
            td3bc: Td3BcConfig::default(),
            prior_epochs,
            tune_epochs,
            reward_model: RewardModelConfig { max_epochs, patience, ..RewardModelConfig::default() },
        }
    }

    /// Checks every value.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.td3bc.validate()?;
        let r = &self.reward_model;
        if r.max_epochs == 0 || r.batch_size == 0 || r.bins == 0 || r.hidden.contains(&0) {
            bail!("reward_model.max_epochs, batch_size, bins and every hidden size must be at least 1");
        }
        if !(r.lr.is_finite() && r.lr > 0.0 && r.holdout_fraction > 0.0 && r.holdout_fraction < 1.0) {
            bail!("reward_model.lr must be > 0 and reward_model.holdout_fraction in (0, 1)");
        }
        Ok(())
    }
}

/// Runs `f` on a one-thread rayon pool (burn's CPU kernels use rayon).
pub fn single_threaded<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

/// A dataset's transitions with the action range its sidecar gives.
pub struct PatientData {
    /// The transitions.
    pub transitions: Transitions,
    /// Action range.
    pub action: ActionRange,
    /// The dataset's run seed.
    pub data_seed: u64,
    /// The data's simulation config.
    pub sim: sim_server::SimConfig,
    /// Folder.
    pub dir: PathBuf,
}

/// Writes the PID demonstrator's dataset for `patient` (default simulation config) into
/// `dir`, in this process, replacing one already there.
pub fn generate_demonstrator_data(
    catalog: &sim_server::Catalog,
    patient: &str,
    samples: u64,
    seed: u64,
    dir: &Path,
) -> anyhow::Result<()> {
    generate_demonstrator_data_with(catalog, patient, samples, seed, sim_server::SimConfig::default(), dir)
}

/// [`generate_demonstrator_data`] under another simulation config (e.g. compression lows on).
pub fn generate_demonstrator_data_with(
    catalog: &sim_server::Catalog,
    patient: &str,
    samples: u64,
    seed: u64,
    config: sim_server::SimConfig,
    dir: &Path,
) -> anyhow::Result<()> {
    let request = sim_server::generate::GenerateRequest {
        patients: catalog.select(patient)?,
        copies: 1,
        samples,
        seed,
        out_dir: dir.to_path_buf(),
        overwrite: true,
        config,
    };
    sim_server::generate::generate(catalog, &request, &|_| {})?;
    Ok(())
}

/// Loads `patient` from dataset `dir`.
pub fn load_data(dir: &Path, patient: &str) -> anyhow::Result<PatientData> {
    let sidecar = load_sidecar(dir)?;
    let transitions = load_patient(dir, patient)?;
    if transitions.is_empty() {
        bail!("{}: no transitions for {patient}", transitions.file.display());
    }
    let entry = sidecar.patients.iter().find(|p| p.patient == transitions.patient).context("patient in sidecar")?;
    Ok(PatientData {
        action: ActionRange { min_u_per_min: 0.0, max_u_per_min: entry.action_max_u_per_min },
        data_seed: sidecar.seed,
        sim: sidecar.config,
        dir: dir.to_path_buf(),
        transitions,
    })
}

/// A progress bar over a stage's epochs on stderr (drawn only on a terminal); log lines
/// go through it so they do not tear the bar.
pub fn epoch_bar(stage: &str, epochs: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(epochs as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{prefix} {bar:30} epoch {pos}/{len}, ETA {eta}") {
        bar.set_style(style);
    }
    bar.set_prefix(stage.to_string());
    bar
}

/// Prints one epoch's line (and advances the stage's bar).
pub fn log_epoch(stage: &str, epochs: usize) -> impl FnMut(&EpochLog) {
    let stage = stage.to_string();
    let bar = epoch_bar(&stage, epochs);
    move |l: &EpochLog| {
        let line = format!(
            "{stage} epoch {}/{epochs}: critic loss {:.5}, actor loss {:.4}, mean |Q| {:.3}, {:.1} s",
            l.epoch, l.critic_loss, l.actor_loss, l.mean_abs_q, l.wall_s
        );
        if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
        bar.inc(1);
        if l.epoch == epochs {
            bar.finish_and_clear();
        }
    }
}

fn critic_dense(c: &TwinCritic) -> Vec<controller::checkpoint::Dense> {
    let mut v = c.q1.to_dense();
    v.extend(c.q2.to_dense());
    v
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

#[allow(clippy::too_many_arguments)]
fn save_policy(
    out: &Path,
    agent: &Agent,
    patient: &str,
    kind: &str,
    lambda: f64,
    norm: &Normalization,
    action: ActionRange,
    training: serde_json::Value,
) -> anyhow::Result<()> {
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        state_layout: STATE_LAYOUT.into(),
        n_features: N_FEATURES,
        patient: patient.into(),
        kind: kind.into(),
        lambda,
        normalization: norm.clone(),
        action,
        actor_layers: Vec::new(),
        critic_layers: agent.critic.q1.to_dense().iter().map(|d| [d.inputs, d.outputs]).collect(),
        created_by: format!("trainer {}", env!("CARGO_PKG_VERSION")),
        training,
    };
    Checkpoint { meta, actor: agent.actor.export() }.save(out)?;
    write_layers(&out.join(CRITIC_FILE), &critic_dense(&agent.critic))
}

fn run_td3(
    agent: &mut Agent,
    replay: &Replay,
    epochs: usize,
    lambda: f64,
    seed: u64,
    stage: &str,
) -> (Vec<EpochLog>, u64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0074_6433_6263); // "td3bc"
    let start = std::time::Instant::now();
    let logs = train(agent, replay, epochs, lambda, &mut rng, &mut log_epoch(stage, epochs));
    let updates = (replay.len.div_ceil(agent.config().batch_size) * epochs) as u64;
    (logs, updates, start.elapsed().as_secs_f64())
}

/// Trains π_priori on the Magni reward of the dataset and writes its checkpoint.
pub fn train_prior(data: &PatientData, config: &TrainConfig, seed: u64, out: &Path) -> anyhow::Result<StageSummary> {
    config.validate()?;
    let t = &data.transitions;
    let norm = fit(&t.state);
    let replay = Replay::build(t, &t.reward, &norm, data.action, &config.td3bc);
    let (logs, updates, wall_s) = single_threaded(|| {
        let mut agent = Agent::new(config.td3bc.clone(), seed);
        let r = run_td3(&mut agent, &replay, config.prior_epochs, PRIOR_ALPHA, seed, "prior");
        let training = serde_json::json!({
            "stage": "prior", "config": config, "seed": seed, "data": data.dir, "data_seed": data.data_seed,
            "rows": t.len(), "reward": "magni (dataset reward column)", "epochs": r.0,
        });
        save_policy(out, &agent, &t.patient, "prior", PRIOR_ALPHA, &norm, data.action, training).map(|()| r)
    })?;
    Ok(StageSummary { out: out.to_path_buf(), epochs: logs, updates, wall_s, updates_per_s: updates as f64 / wall_s })
}

/// Loads a checkpoint with its critics (to resume training).
pub fn load_networks(dir: &Path) -> anyhow::Result<(Checkpoint, Actor, TwinCritic)> {
    let checkpoint = Checkpoint::load(dir)?;
    let shapes = &checkpoint.meta.critic_layers;
    if shapes.is_empty() {
        bail!("{}: the checkpoint holds no critics (critic_layers is empty); it cannot be tuned", dir.display());
    }
    let both: Vec<[usize; 2]> = shapes.iter().chain(shapes).copied().collect();
    let mut dense = read_layers(&dir.join(CRITIC_FILE), &both)?;
    let q2 = dense.split_off(shapes.len());
    let (dev, _) = devices();
    let critic = TwinCritic { q1: Mlp::from_dense(&dense, &dev), q2: Mlp::from_dense(&q2, &dev) };
    let actor = Actor { net: Mlp::from_dense(&checkpoint.actor.layers, &dev) };
    Ok((checkpoint, actor, critic))
}

/// Checks that a checkpoint was trained for this dataset's patient and action range.
pub fn check_same_patient(checkpoint: &Checkpoint, dir: &Path, data: &PatientData) -> anyhow::Result<()> {
    let what = format!("the dataset {}", data.transitions.file.display());
    checkpoint.check_matches(dir, &what, &data.transitions.patient, data.action.max_u_per_min)
}

/// PAINT's tuning: from π_priori (`prior_dir`), critics on `rewards` (the reward model's
/// labels of every transition), actor anchored to π_priori with weight `lambda`.
pub fn tune(
    data: &PatientData,
    prior_dir: &Path,
    rewards: &[f32],
    lambda: f64,
    config: &TrainConfig,
    seed: u64,
    out: &Path,
) -> anyhow::Result<StageSummary> {
    config.validate()?;
    if !(lambda.is_finite() && lambda >= 0.0) {
        bail!("λ = {lambda}: the slider must be a number >= 0 (0 gives π_priori back)");
    }
    let (checkpoint, actor, critic) = load_networks(prior_dir)?;
    check_same_patient(&checkpoint, prior_dir, data)?;
    let t = &data.transitions;
    let norm = checkpoint.meta.normalization.clone();
    let replay = Replay::build(t, rewards, &norm, data.action, &config.td3bc);
    let (logs, updates, wall_s) = single_threaded(|| {
        let mut agent = Agent::from_networks(config.td3bc.clone(), actor, critic, true, seed);
        let r = run_td3(&mut agent, &replay, config.tune_epochs, lambda, seed, &format!("tune λ={lambda}"));
        let training = serde_json::json!({
            "stage": "tune", "config": config, "seed": seed, "lambda": lambda, "prior": prior_dir,
            "data": data.dir, "data_seed": data.data_seed, "rows": t.len(), "reward": "reward-model labels", "epochs": r.0,
        });
        save_policy(out, &agent, &t.patient, "tuned", lambda, &norm, data.action, training).map(|()| r)
    })?;
    Ok(StageSummary { out: out.to_path_buf(), epochs: logs, updates, wall_s, updates_per_s: updates as f64 / wall_s })
}

/// Rows of `t` for labels from a labels file; a label for another patient or for a step the
/// dataset does not hold is an error naming the file.
pub fn label_rows(t: &Transitions, labels: &[LabelRow], file: &Path) -> anyhow::Result<(Vec<usize>, Vec<f32>)> {
    let index: HashMap<(u32, u32), usize> =
        t.episode.iter().zip(&t.step).enumerate().map(|(r, (&e, &s))| ((e, s), r)).collect();
    let mut rows = Vec::with_capacity(labels.len());
    let mut values = Vec::with_capacity(labels.len());
    for l in labels {
        if l.patient != t.patient {
            bail!(
                "{}: labels for patient {}, but the dataset is {}'s; label this patient's data",
                file.display(),
                l.patient,
                t.patient
            );
        }
        let Some(&r) = index.get(&(l.episode, l.step)) else {
            bail!(
                "{}: a label for episode {} step {}, which {} does not hold; the labels belong to another dataset",
                file.display(),
                l.episode,
                l.step,
                t.file.display()
            );
        };
        rows.push(r);
        values.push(l.reward);
    }
    Ok((rows, values))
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
    config.validate()?;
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
                if bar.is_hidden() {
                    eprintln!("{line}");
                } else {
                    bar.println(line);
                }
                bar.inc(1);
            },
        )
    })?;
    bar.finish_and_clear();
    model.save(out)?;
    Ok(model)
}
