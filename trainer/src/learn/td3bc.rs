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

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Distribution, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::learn::nets::{devices, matrix, values, Actor, Mlp, TwinCritic};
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
        ReturnSpec { n_step: self.n_step, gamma: self.gamma, reward_scale: self.reward_scale }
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
    /// Fresh networks, initialised from `seed`.
    pub fn new(config: Td3BcConfig, seed: u64) -> Self {
        let (dev, ad) = devices();
        dev.seed(seed);
        ad.seed(seed);
        let sizes = |inputs: usize| {
            let mut s = vec![inputs];
            s.extend(&config.hidden);
            s.push(1);
            s
        };
        let actor = Actor { net: Mlp::new(&sizes(N_FEATURES), &ad) };
        let critic =
            TwinCritic { q1: Mlp::new(&sizes(N_FEATURES + 1), &ad), q2: Mlp::new(&sizes(N_FEATURES + 1), &ad) };
        Self::from_networks(config, actor, critic, false, seed)
    }

    /// An agent starting from these networks (on any device); with `anchor_to_prior` the
    /// actor is anchored to a frozen copy of `actor` (PAINT's tuning) instead of the data.
    pub fn from_networks(
        config: Td3BcConfig,
        actor: Actor,
        critic: TwinCritic,
        anchor_to_prior: bool,
        seed: u64,
    ) -> Self {
        let (dev, ad) = devices();
        dev.seed(seed);
        ad.seed(seed);
        let actor = actor.train().fork(&ad);
        let critic = critic.train().fork(&ad);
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
            // ε ~ N(0, σ²) clipped to ±noise_clip; the smoothed action stays in [−1, 1].
            let noise = Tensor::<2>::random([n, 1], Distribution::Normal(0.0, c.policy_noise), &self.dev)
                .clamp(-c.noise_clip, c.noise_clip);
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

/// Trains for the passes `epochs` (numbered from 1 over a whole stage, so a stage can run in
/// segments: the same `rng` and agent over `1..=10` then `11..=20` give exactly one run of
/// `1..=20`) over the replay, ⌈len / batch⌉ updates each, with the actor's Q weight
/// `q_weight` (α or λ, see [`Agent::update`]); the logs' times count from `since`.
pub fn train(
    agent: &mut Agent,
    replay: &Replay,
    epochs: std::ops::RangeInclusive<usize>,
    q_weight: f64,
    rng: &mut ChaCha8Rng,
    since: Instant,
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Vec<EpochLog> {
    let per_epoch = updates_per_epoch(replay, &agent.config);
    let mut logs = Vec::with_capacity(epochs.clone().count());
    for epoch in epochs {
        let (mut critic, mut actor, mut q, mut actor_n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for _ in 0..per_epoch {
            let batch = replay.sample(agent.config.batch_size, rng);
            let l = agent.update(&batch, q_weight);
            critic += f64::from(l.critic);
            q += f64::from(l.mean_abs_q);
            if let Some(a) = l.actor {
                actor += f64::from(a);
                actor_n += 1;
            }
        }
        let log = EpochLog {
            epoch,
            critic_loss: critic / per_epoch as f64,
            actor_loss: actor / actor_n.max(1) as f64,
            mean_abs_q: q / per_epoch as f64,
            wall_s: since.elapsed().as_secs_f64(),
        };
        on_epoch(&log);
        logs.push(log);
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
        let mut tuned = Agent::from_networks(config, prior.actor.valid(), prior.critic.valid(), true, 6);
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
