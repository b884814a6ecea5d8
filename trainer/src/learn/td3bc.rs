//! TD3+BC with n-step returns (SPEC §5), in two modes that differ only in the behaviour
//! anchor of the actor loss and in the Q weight w:
//! - π_priori: `−α·Q₁(s, π(s))/mean|Q₁| + (π(s) − a)²` with the dataset's action a, w = α = 2.5,
//!   on the Magni reward;
//! - tuning (PAINT): `−λ·Q₁(s, π(s))/mean|Q₁| + (π(s) − π_priori(s))²`, w = λ, starting from
//!   π_priori's actor and critics, on the reward model's labels.
//!
//! Critic target: `y = R⁽ⁿ⁾ + γ^m·(1 − done)·min_j Q′_j(s_{t+m}, clip(π′(s_{t+m}) + ε))`
//! with R⁽ⁿ⁾ and m from [`crate::learn::nstep`] (cut at episode ends) and ε ~ N(0, 0.2²)
//! clipped to ±0.5 in normalised action units. Rewards are divided by `reward_scale` before
//! the critics see them (see [`Td3BcConfig::reward_scale`]).
//!
//! [`Agent`] writes the update with burn's autodiff: the reference that the hand-written
//! update training runs ([`crate::learn::fast::FastAgent`]) is tested against. Both are
//! [`Learner`]s; [`train`] runs either, alone or as an ensemble on one batch stream.

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use controller::checkpoint::Dense;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, StandardNormal};
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::learn::nets::{devices, matrix, seeded_init, values, Actor, Mlp, TwinCritic};
pub use crate::learn::replay::RewardNorm;
use crate::learn::replay::{Batch, Replay, ReturnSpec};

/// TD3+BC hyperparameters (SPEC §5: the paper's appendix table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3BcConfig {
    /// Hidden layer sizes of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Actor learning rate (Adam).
    pub actor_lr: f64,
    /// Critic learning rate (Adam).
    pub critic_lr: f64,
    /// Transitions per update.
    pub batch_size: usize,
    /// Actor and target update every this many critic updates.
    pub policy_delay: u64,
    /// SD of the target policy smoothing noise (normalised action units).
    pub policy_noise: f64,
    /// Clip of that noise.
    pub noise_clip: f64,
    /// Soft target update rate.
    pub tau: f64,
    /// Discount.
    pub gamma: f64,
    /// n of the n-step returns.
    pub n_step: usize,
    /// Rewards are divided by this before the critics see them. The paper's "reward scale
    /// 1,000" is undefined; dividing by 1,000 ≈ 1/(1 − γ) puts Q on the scale of one step's
    /// reward (Magni: −1…−100; labels: −1…1), where Adam at 3e-4 learns it quickly. The
    /// actor's Q term is divided by mean|Q|, so this does not change the actor's trade-off.
    pub reward_scale: f64,
    /// What happens to the rewards before that division: nothing (ours, the default, not
    /// written into a config's JSON so that cache keys stay) or standardised over the
    /// dataset (the authors' `reward_scale · (r − mean)/sd`;
    /// docs/decisions/0030-the-rewards-offset.md).
    #[serde(skip_serializing_if = "RewardNorm::is_none")]
    pub reward_norm: RewardNorm,
}

impl Default for Td3BcConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            batch_size: 256,
            policy_delay: 2,
            policy_noise: 0.2,
            noise_clip: 0.5,
            tau: 5e-3,
            gamma: 0.999,
            n_step: 10,
            reward_scale: 1000.0,
            reward_norm: RewardNorm::None,
        }
    }
}

impl Td3BcConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("tau", self.tau),
            ("gamma", self.gamma),
            ("reward_scale", self.reward_scale),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("td3bc.{key} = {v}: must be a positive number"));
            }
        }
        if self.tau > 1.0 || self.gamma > 1.0 {
            return Err("td3bc.tau and td3bc.gamma must be at most 1".into());
        }
        if !(self.policy_noise >= 0.0 && self.noise_clip >= 0.0) {
            return Err("td3bc.policy_noise and td3bc.noise_clip must be >= 0".into());
        }
        if self.batch_size == 0 || self.policy_delay == 0 || self.n_step == 0 || self.hidden.contains(&0) {
            return Err("td3bc.batch_size, policy_delay, n_step and every hidden size must be at least 1".into());
        }
        Ok(())
    }

    /// How the replay turns rewards into n-step targets.
    pub fn returns(&self) -> ReturnSpec {
        ReturnSpec { n_step: self.n_step, gamma: self.gamma, reward_scale: self.reward_scale, norm: self.reward_norm }
    }

    /// The target-policy smoothing noise of one batch of `n` rows: ε ~ N(0, σ²) clipped to
    /// ±noise_clip, drawn from the trainer's seeded batch stream (not burn's device RNG, so
    /// that both learners take the same draws and no other training in the process can
    /// interleave with them). Empty when σ = 0.
    pub fn target_noise(&self, n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        if self.policy_noise <= 0.0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                (z * self.policy_noise).clamp(-self.noise_clip, self.noise_clip) as f32
            })
            .collect()
    }
}

/// The weights of the actor and the twin critics, as checkpoints hold them.
#[derive(Debug, Clone, PartialEq)]
pub struct Networks {
    /// Actor layers.
    pub actor: Vec<Dense>,
    /// Q₁ layers.
    pub q1: Vec<Dense>,
    /// Q₂ layers.
    pub q2: Vec<Dense>,
}

impl Networks {
    /// Fresh networks of `config`'s shape, with burn's (PyTorch-like Kaiming-uniform)
    /// initialisation seeded by `seed`: the same weights for either learner.
    pub fn init(config: &Td3BcConfig, seed: u64) -> Self {
        let sizes = |inputs: usize| {
            let mut s = vec![inputs];
            s.extend(&config.hidden);
            s.push(1);
            s
        };
        seeded_init(seed, |ad| {
            let actor = Mlp::new(&sizes(N_FEATURES), ad);
            let q1 = Mlp::new(&sizes(N_FEATURES + 1), ad);
            let q2 = Mlp::new(&sizes(N_FEATURES + 1), ad);
            Self { actor: actor.to_dense(), q1: q1.to_dense(), q2: q2.to_dense() }
        })
    }
}

/// A TD3+BC learner: the hand-written one that trains ([`crate::learn::fast::FastAgent`]) or burn's reference
/// ([`Agent`]).
pub trait Learner {
    /// Hyperparameters.
    fn config(&self) -> &Td3BcConfig;
    /// One update (see [`Agent::update`]).
    fn update(&mut self, b: &Batch, q_weight: f64) -> Losses;
    /// The online networks' weights.
    fn networks(&self) -> Networks;
}

impl Learner for Agent {
    fn config(&self) -> &Td3BcConfig {
        &self.config
    }
    fn update(&mut self, b: &Batch, q_weight: f64) -> Losses {
        Agent::update(self, b, q_weight)
    }
    fn networks(&self) -> Networks {
        Networks { actor: self.actor.net.to_dense(), q1: self.critic.q1.to_dense(), q2: self.critic.q2.to_dense() }
    }
}

/// The losses of one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Losses {
    /// MSE(Q₁, y) + MSE(Q₂, y).
    pub critic: f32,
    /// The actor loss, on updates that train the actor.
    pub actor: Option<f32>,
    /// mean |Q₁(s, a)| over the batch.
    pub mean_abs_q: f32,
}

/// Online and target networks, optimisers and (when tuning) the frozen π_priori.
pub struct Agent {
    config: Td3BcConfig,
    dev: Device,
    ad: Device,
    /// Online actor (autodiff device).
    pub actor: Actor,
    /// Online critics (autodiff device).
    pub critic: TwinCritic,
    actor_target: Actor,
    critic_target: TwinCritic,
    actor_opt: ModuleOptimizer,
    critic_opt: ModuleOptimizer,
    prior: Option<Actor>,
    updates: u64,
}

fn adam() -> ModuleOptimizer {
    // PyTorch's ε (burn's default is 1e-5), as the paper's implementation used.
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// Replaces the module in `slot` by `f` of it. burn's optimiser step and our soft update
/// take a module by value and return the new one; the slot holds an empty network
/// (`Default`) for the duration of the call.
fn replace_with<M: Default>(slot: &mut M, f: impl FnOnce(M) -> M) {
    *slot = f(std::mem::take(slot));
}

impl Agent {
    /// Fresh networks, initialised from `seed` ([`Networks::init`]).
    pub fn new(config: Td3BcConfig, seed: u64) -> Self {
        let nets = Networks::init(&config, seed);
        Self::from_networks(config, &nets, false)
    }

    /// An agent starting from these weights; with `anchor_to_prior` the actor is anchored
    /// to a frozen copy of the actor (PAINT's tuning) instead of the data.
    pub fn from_networks(config: Td3BcConfig, nets: &Networks, anchor_to_prior: bool) -> Self {
        let (dev, ad) = devices();
        let actor = Actor { net: Mlp::from_dense(&nets.actor, &dev) }.train().fork(&ad);
        let critic =
            TwinCritic { q1: Mlp::from_dense(&nets.q1, &dev), q2: Mlp::from_dense(&nets.q2, &dev) }.train().fork(&ad);
        let actor_target = actor.valid();
        let critic_target = critic.valid();
        let prior = anchor_to_prior.then(|| actor.valid());
        Self {
            config,
            dev,
            ad,
            actor,
            critic,
            actor_target,
            critic_target,
            actor_opt: adam(),
            critic_opt: adam(),
            prior,
            updates: 0,
        }
    }

    /// Hyperparameters.
    pub fn config(&self) -> &Td3BcConfig {
        &self.config
    }

    /// One critic update, and every `policy_delay`-th an actor and target update.
    /// `q_weight` is the weight of the actor's Q term: α while training π_priori, λ (the
    /// patient's slider) while tuning.
    pub fn update(&mut self, b: &Batch, q_weight: f64) -> Losses {
        let c = &self.config;
        let (n, f) = (b.n, N_FEATURES);
        // Critic target (no gradient): y = R⁽ⁿ⁾ + γ^m(1 − done)·min_j Q′_j(s_{t+m}, clip(π′(s_{t+m}) + ε)).
        let s_boot = matrix(b.bootstrap_states.clone(), n, f, &self.dev);
        let mut a_boot = self.actor_target.forward(s_boot.clone());
        if c.policy_noise > 0.0 {
            // ε (the batch's draws, already clipped); the smoothed action stays in [−1, 1].
            assert_eq!(b.noise.len(), n, "the batch carries one target-noise draw per row");
            let noise = matrix(b.noise.clone(), n, 1, &self.dev);
            a_boot = (a_boot + noise).clamp(-1.0, 1.0);
        }
        let (q1_target, q2_target) = self.critic_target.forward(s_boot, a_boot);
        let returns = matrix(b.returns.clone(), n, 1, &self.dev);
        let discounts = matrix(b.discounts.clone(), n, 1, &self.dev);
        let y = (returns + discounts * q1_target.min_pair(q2_target)).autodiff();

        // Critic loss: MSE(Q₁(s, a), y) + MSE(Q₂(s, a), y).
        let s = matrix(b.states.clone(), n, f, &self.ad);
        let a = matrix(b.actions.clone(), n, 1, &self.ad);
        let (q1, q2) = self.critic.forward(s.clone(), a.clone());
        let mean_abs_q = q1.clone().abs().mean().into_scalar::<f32>();
        let critic_loss = (q1 - y.clone()).powi_scalar(2).mean() + (q2 - y).powi_scalar(2).mean();
        let critic_loss_value = critic_loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.critic);
        replace_with(&mut self.critic, |critic| self.critic_opt.step(c.critic_lr, critic, grads));
        self.updates += 1;

        let mut actor_loss_value = None;
        if self.updates.is_multiple_of(c.policy_delay) {
            // Actor loss: −w·mean Q₁(s, π(s)) / mean|Q₁(s, π(s))| + mean (π(s) − anchor)², the
            // anchor being the data's action (π_priori) or π_priori's action (tuning).
            let pi = self.actor.forward(s.clone());
            let q = self.critic.q1(s, pi.clone());
            let anchor = match &self.prior {
                Some(prior) => prior.forward(matrix(b.states.clone(), n, f, &self.dev)).autodiff(),
                None => a,
            };
            let q_scale = q.clone().abs().mean().detach().clamp_min(1e-6);
            let actor_loss = (q.mean() / q_scale) * (-q_weight) + (pi - anchor).powi_scalar(2).mean();
            actor_loss_value = Some(actor_loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
            replace_with(&mut self.actor, |actor| self.actor_opt.step(c.actor_lr, actor, grads));

            // Targets: θ′ ← τ·θ + (1 − τ)·θ′.
            let tau = c.tau as f32;
            replace_with(&mut self.actor_target, |target| target.soft_update(&self.actor, tau));
            replace_with(&mut self.critic_target, |target| target.soft_update(&self.critic, tau));
        }
        Losses { critic: critic_loss_value, actor: actor_loss_value, mean_abs_q }
    }

    /// The online actor's normalised actions for normalised states (row-major).
    pub fn act_normalized(&self, states: &[f32]) -> Vec<f32> {
        let n = states.len() / N_FEATURES;
        let actor = self.actor.valid();
        values(actor.forward(matrix(states.to_vec(), n, N_FEATURES, &self.dev)))
    }
}

/// One epoch's log line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpochLog {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean critic loss.
    pub critic_loss: f64,
    /// Mean actor loss.
    pub actor_loss: f64,
    /// Mean |Q₁|.
    pub mean_abs_q: f64,
    /// Seconds since training began.
    pub wall_s: f64,
}

/// Updates in one epoch over `replay`: ⌈len / batch⌉.
pub fn updates_per_epoch(replay: &Replay, config: &Td3BcConfig) -> usize {
    replay.len.div_ceil(config.batch_size)
}

/// Running sums of an epoch's losses.
#[derive(Debug, Clone, Copy, Default)]
pub struct LossSums {
    critic: f64,
    actor: f64,
    mean_abs_q: f64,
    updates: usize,
    actor_updates: usize,
}

impl LossSums {
    /// Adds one update's losses.
    pub fn add(&mut self, l: &Losses) {
        self.critic += f64::from(l.critic);
        self.mean_abs_q += f64::from(l.mean_abs_q);
        self.updates += 1;
        if let Some(a) = l.actor {
            self.actor += f64::from(a);
            self.actor_updates += 1;
        }
    }

    /// The epoch's log line.
    pub fn log(&self, epoch: usize, wall_s: f64) -> EpochLog {
        EpochLog {
            epoch,
            critic_loss: self.critic / self.updates.max(1) as f64,
            actor_loss: self.actor / self.actor_updates.max(1) as f64,
            mean_abs_q: self.mean_abs_q / self.updates.max(1) as f64,
            wall_s,
        }
    }
}

/// One training-loop batch: uniform rows of `replay` and their target noise, both drawn
/// from `rng`.
pub fn sample_batch(config: &Td3BcConfig, replay: &Replay, rng: &mut ChaCha8Rng) -> Batch {
    let mut batch = replay.sample(config.batch_size, rng);
    batch.noise = config.target_noise(batch.n, rng);
    batch
}

/// One step of the training loop: [`sample_batch`] and one update with the actor's Q
/// weight `q_weight`.
pub fn train_step(agent: &mut dyn Learner, replay: &Replay, q_weight: f64, rng: &mut ChaCha8Rng) -> Losses {
    let batch = sample_batch(agent.config(), replay, rng);
    agent.update(&batch, q_weight)
}

/// Trains `agents` (an ensemble: one learner per Q weight in `q_weights`, α or λ, see
/// [`Agent::update`]) for the passes `epochs` over the replay, ⌈len / batch⌉ updates each.
/// Every member takes the same batch stream, so each ends exactly as it would trained
/// alone on `rng`; members update side by side on rayon's pool. Epochs are numbered from 1
/// over a whole stage, so a stage can run in segments: the same `rng` and agents over
/// `1..=10` then `11..=20` give exactly one run of `1..=20`. `on_epoch(member, log)`; the
/// logs' times count from `since`. Returns each member's logs.
#[allow(clippy::too_many_arguments)]
pub fn train<L: Learner + Send>(
    agents: &mut [L],
    q_weights: &[f64],
    replay: &Replay,
    epochs: std::ops::RangeInclusive<usize>,
    rng: &mut ChaCha8Rng,
    since: Instant,
    on_epoch: &mut dyn FnMut(usize, &EpochLog),
) -> Vec<Vec<EpochLog>> {
    use rayon::prelude::*;
    assert_eq!(agents.len(), q_weights.len(), "one Q weight per member");
    let Some(first) = agents.first() else { return Vec::new() };
    let config = first.config().clone();
    assert!(agents.iter().all(|a| *a.config() == config), "members share one TD3+BC config (one batch stream)");
    let per_epoch = updates_per_epoch(replay, &config);
    let mut logs = vec![Vec::with_capacity(epochs.clone().count()); agents.len()];
    for epoch in epochs {
        let mut sums = vec![LossSums::default(); agents.len()];
        for _ in 0..per_epoch {
            let batch = sample_batch(&config, replay, rng);
            if let [agent] = agents {
                sums[0].add(&agent.update(&batch, q_weights[0]));
            } else {
                agents
                    .par_iter_mut()
                    .zip(q_weights)
                    .zip(sums.par_iter_mut())
                    .for_each(|((agent, &w), sum)| sum.add(&agent.update(&batch, w)));
            }
        }
        for (member, (sum, log)) in sums.iter().zip(&mut logs).enumerate() {
            let line = sum.log(epoch, since.elapsed().as_secs_f64());
            on_epoch(member, &line);
            log.push(line);
        }
    }
    logs
}

#[cfg(test)]
mod tests {
    use super::*;
    use controller::checkpoint::Dense;

    fn mlp(layers: &[Dense], x: &[f32]) -> f32 {
        let mut h = x.to_vec();
        for (k, l) in layers.iter().enumerate() {
            let mut o = l.bias.clone();
            for (i, xi) in h.iter().enumerate() {
                for (j, oj) in o.iter_mut().enumerate() {
                    *oj += xi * l.weight[i * l.outputs + j];
                }
            }
            if k + 1 < layers.len() {
                o.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            h = o;
        }
        h[0]
    }

    fn with_action(s: &[f32], a: f32) -> Vec<f32> {
        let mut x = s.to_vec();
        x.push(a);
        x
    }

    fn tiny_batch() -> Batch {
        let f = N_FEATURES;
        Batch {
            n: 2,
            states: (0..2 * f).map(|k| ((k * 13 % 11) as f32 - 5.0) / 4.0).collect(),
            actions: vec![0.25, -0.6],
            returns: vec![-0.3, -1.2],
            discounts: vec![0.99, 0.0],
            bootstrap_states: (0..2 * f).map(|k| ((k * 7 % 9) as f32 - 4.0) / 3.0).collect(),
            noise: vec![0.1, -0.3],
        }
    }

    #[test]
    fn update_losses_match_a_hand_computed_case() {
        let config = Td3BcConfig { hidden: vec![3], policy_noise: 0.0, policy_delay: 1, ..Default::default() };
        let mut agent = Agent::new(config, 3);
        let actor0 = agent.actor.export();
        let (q1_0, q2_0) = (agent.critic.q1.to_dense(), agent.critic.q2.to_dense());
        let b = tiny_batch();
        let losses = agent.update(&b, 2.5);

        let f = N_FEATURES;
        let mut critic = 0.0f64;
        for i in 0..2 {
            let (s, s2) = (&b.states[i * f..(i + 1) * f], &b.bootstrap_states[i * f..(i + 1) * f]);
            let a2 = actor0.forward(s2).clamp(-1.0, 1.0);
            let target = mlp(&q1_0, &with_action(s2, a2)).min(mlp(&q2_0, &with_action(s2, a2)));
            let y = b.returns[i] + b.discounts[i] * target;
            let x = with_action(s, b.actions[i]);
            critic += (f64::from(mlp(&q1_0, &x) - y).powi(2) + f64::from(mlp(&q2_0, &x) - y).powi(2)) / 2.0;
        }
        assert!((f64::from(losses.critic) - critic).abs() < 1e-5 * critic.max(1.0), "{} vs {critic}", losses.critic);

        // The actor step uses the critic after its update.
        let q1_1 = agent.critic.q1.to_dense();
        let (mut q_sum, mut q_abs, mut bc) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..2 {
            let s = &b.states[i * f..(i + 1) * f];
            let pi = actor0.forward(s);
            let q = f64::from(mlp(&q1_1, &with_action(s, pi)));
            q_sum += q;
            q_abs += q.abs();
            bc += f64::from(pi - b.actions[i]).powi(2);
        }
        let actor = -2.5 * (q_sum / 2.0) / (q_abs / 2.0) + bc / 2.0;
        let got = f64::from(losses.actor.expect("actor trained every update"));
        assert!((got - actor).abs() < 1e-4, "{got} vs {actor}");
        assert!(agent.actor.export() != actor0, "the actor moved");
    }

    #[test]
    fn lambda_zero_tuning_returns_the_prior_actions() {
        let config = Td3BcConfig { hidden: vec![8, 8], ..Default::default() };
        let prior = Agent::new(config.clone(), 5);
        let before = prior.actor.export();
        let mut tuned = Agent::from_networks(config, &Learner::networks(&prior), true);
        for _ in 0..6 {
            tuned.update(&tiny_batch(), 0.0);
        }
        assert_eq!(tuned.actor.export(), before);
        // with λ > 0 the actor does move
        for _ in 0..2 {
            tuned.update(&tiny_batch(), 5.0);
        }
        assert_ne!(tuned.actor.export(), before);
    }

    #[test]
    fn behaviour_cloning_learns_the_data_action() {
        let config = Td3BcConfig { hidden: vec![16, 16], actor_lr: 3e-3, policy_delay: 1, ..Default::default() };
        let mut agent = Agent::new(config, 1);
        let mut b = tiny_batch();
        b.actions = vec![0.4, 0.4];
        for _ in 0..300 {
            agent.update(&b, 0.0);
        }
        for a in agent.act_normalized(&b.states) {
            assert!((a - 0.4).abs() < 0.02, "{a}");
        }
    }
}
