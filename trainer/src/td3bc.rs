//! TD3+BC with n-step returns (SPEC §5), in two modes that differ only in the behaviour
//! anchor of the actor loss:
//! - π_priori: `−α·Q₁(s, π(s))/mean|Q₁| + (π(s) − a)²` with the dataset's action a, α = 2.5,
//!   on the Magni reward;
//! - tuning (PAINT): `−λ·Q₁(s, π(s))/mean|Q₁| + (π(s) − π_priori(s))²`, starting from
//!   π_priori's actor and critics, on the reward model's labels.
//!
//! Critic target: `y = R⁽ⁿ⁾ + γ^m·(1 − done)·min_j Q′_j(s_{t+m}, clip(π′(s_{t+m}) + ε))`
//! with R⁽ⁿ⁾ and m from [`crate::nstep`] (cut at episode ends) and ε ~ N(0, 0.2²) clipped to
//! ±0.5 in normalised action units. Rewards are divided by `reward_scale` before the
//! critics see them (see [`Td3BcConfig::reward_scale`]).

use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::dataset::Transitions;
use crate::nets::{devices, matrix, Actor, Mlp, TwinCritic};
use crate::normalization::Normalization;
use crate::nstep::n_step;
use controller::checkpoint::ActionRange;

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
    pub fn validate(&self) -> anyhow::Result<()> {
        let positive = [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("tau", self.tau),
            ("gamma", self.gamma),
            ("reward_scale", self.reward_scale),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                anyhow::bail!("td3bc.{key} = {v}: must be a positive number");
            }
        }
        if self.tau > 1.0 || self.gamma > 1.0 {
            anyhow::bail!("td3bc.tau and td3bc.gamma must be at most 1");
        }
        if !(self.policy_noise >= 0.0 && self.noise_clip >= 0.0) {
            anyhow::bail!("td3bc.policy_noise and td3bc.noise_clip must be >= 0");
        }
        if self.batch_size == 0 || self.policy_delay == 0 || self.n_step == 0 || self.hidden.contains(&0) {
            anyhow::bail!("td3bc.batch_size, policy_delay, n_step and every hidden size must be at least 1");
        }
        Ok(())
    }
}

/// The training data in the form the updates read: normalised states and actions, n-step
/// returns (already divided by the reward scale), bootstrap discounts and bootstrap states.
#[derive(Debug, Clone)]
pub struct Replay {
    /// Rows.
    pub len: usize,
    states: Vec<f32>,
    actions: Vec<f32>,
    returns: Vec<f32>,
    discounts: Vec<f32>,
    next_states: Vec<f32>,
}

/// One batch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Rows.
    pub n: usize,
    /// Normalised states `[n, F]`.
    pub s: Vec<f32>,
    /// Normalised actions `[n]`.
    pub a: Vec<f32>,
    /// Scaled n-step returns `[n]`.
    pub r: Vec<f32>,
    /// Bootstrap discounts `[n]` (0 at a termination).
    pub d: Vec<f32>,
    /// Normalised bootstrap states `[n, F]`.
    pub s2: Vec<f32>,
}

impl Replay {
    /// Builds the replay of `t` with per-row `rewards` (Magni or reward-model labels).
    pub fn build(
        t: &Transitions,
        rewards: &[f32],
        norm: &Normalization,
        action: ActionRange,
        config: &Td3BcConfig,
    ) -> Self {
        assert_eq!(rewards.len(), t.len(), "one reward per transition");
        let scaled: Vec<f32> = rewards.iter().map(|&r| (f64::from(r) / config.reward_scale) as f32).collect();
        let ns = n_step(&scaled, &t.terminated, &t.truncated, config.n_step, config.gamma);
        let mut out = Self {
            len: t.len(),
            states: Vec::with_capacity(t.len() * N_FEATURES),
            actions: Vec::with_capacity(t.len()),
            returns: Vec::with_capacity(t.len()),
            discounts: Vec::with_capacity(t.len()),
            next_states: Vec::with_capacity(t.len() * N_FEATURES),
        };
        for (i, n) in ns.iter().enumerate() {
            out.states.extend_from_slice(&norm.apply(&t.state[i]));
            out.actions.push(action.normalize(f64::from(t.action[i])).clamp(-1.0, 1.0) as f32);
            out.returns.push(n.discounted_return);
            out.discounts.push(n.bootstrap_discount);
            out.next_states.extend_from_slice(&norm.apply(&t.next_state[n.bootstrap_row]));
        }
        out
    }

    /// The rows `idx`.
    pub fn batch(&self, idx: &[usize]) -> Batch {
        let mut b = Batch { n: idx.len(), ..Default::default() };
        for &i in idx {
            b.s.extend_from_slice(&self.states[i * N_FEATURES..(i + 1) * N_FEATURES]);
            b.a.push(self.actions[i]);
            b.r.push(self.returns[i]);
            b.d.push(self.discounts[i]);
            b.s2.extend_from_slice(&self.next_states[i * N_FEATURES..(i + 1) * N_FEATURES]);
        }
        b
    }

    /// A uniform random batch (with replacement).
    pub fn sample(&self, batch_size: usize, rng: &mut ChaCha8Rng) -> Batch {
        let idx: Vec<usize> = (0..batch_size).map(|_| rng.random_range(0..self.len)).collect();
        self.batch(&idx)
    }

    /// Normalised states, row-major (for evaluating networks on the whole dataset).
    pub fn states(&self) -> &[f32] {
        &self.states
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
    actor_opt: burn::optim::ModuleOptimizer,
    critic_opt: burn::optim::ModuleOptimizer,
    prior: Option<Actor>,
    updates: u64,
}

fn adam() -> burn::optim::ModuleOptimizer {
    // PyTorch's ε (burn's default is 1e-5), as the paper's implementation used.
    AdamConfig::new().with_epsilon(1e-8).init()
}

fn empty_actor() -> Actor {
    Actor { net: Mlp { layers: Vec::new() } }
}

fn empty_critic() -> TwinCritic {
    TwinCritic { q1: Mlp { layers: Vec::new() }, q2: Mlp { layers: Vec::new() } }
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

    /// One critic update, and every `policy_delay`-th an actor and target update, with the
    /// actor's Q weight `lambda`.
    pub fn update(&mut self, b: &Batch, lambda: f64) -> Losses {
        let c = &self.config;
        let (n, f) = (b.n, N_FEATURES);
        // Target on the plain device.
        let s2 = matrix(b.s2.clone(), n, f, &self.dev);
        let mut a2 = self.actor_target.forward(s2.clone());
        if c.policy_noise > 0.0 {
            let noise = Tensor::<2>::random([n, 1], Distribution::Normal(0.0, c.policy_noise), &self.dev)
                .clamp(-c.noise_clip, c.noise_clip);
            a2 = (a2 + noise).clamp(-1.0, 1.0);
        }
        let (t1, t2) = self.critic_target.forward(s2, a2);
        let y = matrix(b.r.clone(), n, 1, &self.dev) + matrix(b.d.clone(), n, 1, &self.dev) * t1.min_pair(t2);
        let y = y.autodiff();

        let s = matrix(b.s.clone(), n, f, &self.ad);
        let a = matrix(b.a.clone(), n, 1, &self.ad);
        let (q1, q2) = self.critic.forward(s.clone(), a.clone());
        let mean_abs_q = q1.clone().abs().mean().into_scalar::<f32>();
        let critic_loss = (q1 - y.clone()).powi_scalar(2).mean() + (q2 - y).powi_scalar(2).mean();
        let critic_loss_value = critic_loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(critic_loss.backward(), &self.critic);
        let critic = std::mem::replace(&mut self.critic, empty_critic());
        self.critic = self.critic_opt.step(c.critic_lr, critic, grads);
        self.updates += 1;

        let mut actor_loss_value = None;
        if self.updates.is_multiple_of(c.policy_delay) {
            let pi = self.actor.forward(s.clone());
            let q = self.critic.q1(s, pi.clone());
            let anchor = match &self.prior {
                Some(prior) => prior.forward(matrix(b.s.clone(), n, f, &self.dev)).autodiff(),
                None => a,
            };
            let scale = q.clone().abs().mean().detach().clamp_min(1e-6);
            let actor_loss = (q.mean() / scale) * (-lambda) + (pi - anchor).powi_scalar(2).mean();
            actor_loss_value = Some(actor_loss.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(actor_loss.backward(), &self.actor);
            let actor = std::mem::replace(&mut self.actor, empty_actor());
            self.actor = self.actor_opt.step(c.actor_lr, actor, grads);

            let tau = c.tau as f32;
            let at = std::mem::replace(&mut self.actor_target, empty_actor());
            self.actor_target = Actor { net: at.net.soft_update(&self.actor.net, tau) };
            let ct = std::mem::replace(&mut self.critic_target, empty_critic());
            self.critic_target = ct.soft_update(&self.critic, tau);
        }
        Losses { critic: critic_loss_value, actor: actor_loss_value, mean_abs_q }
    }

    /// The online actor's normalised actions for normalised states (row-major).
    pub fn act_normalized(&self, states: &[f32]) -> Vec<f32> {
        let n = states.len() / N_FEATURES;
        let actor = self.actor.valid();
        crate::nets::values(actor.forward(matrix(states.to_vec(), n, N_FEATURES, &self.dev)))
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

/// Trains for `epochs` passes over the replay (⌈len / batch⌉ updates each).
pub fn train(
    agent: &mut Agent,
    replay: &Replay,
    epochs: usize,
    lambda: f64,
    rng: &mut ChaCha8Rng,
    on_epoch: &mut dyn FnMut(&EpochLog),
) -> Vec<EpochLog> {
    let per_epoch = replay.len.div_ceil(agent.config.batch_size);
    let start = Instant::now();
    let mut logs = Vec::with_capacity(epochs);
    for epoch in 1..=epochs {
        let (mut critic, mut actor, mut q, mut actor_n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for _ in 0..per_epoch {
            let batch = replay.sample(agent.config.batch_size, rng);
            let l = agent.update(&batch, lambda);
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
            wall_s: start.elapsed().as_secs_f64(),
        };
        on_epoch(&log);
        logs.push(log);
    }
    logs
}

/// Result of [`bench`].
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// "burn-flex".
    pub r#impl: String,
    /// rayon threads.
    pub threads: usize,
    /// Timed updates.
    pub updates: u64,
    /// Seconds.
    pub seconds: f64,
    /// Updates per second.
    pub updates_per_s: f64,
}

/// Times `updates` TD3+BC updates (the paper's networks, batch 256, 16 pre-generated
/// batches cycled) after `warmup`, on a pool of `threads` rayon threads.
pub fn bench(updates: u64, warmup: u64, threads: usize) -> anyhow::Result<BenchResult> {
    use rand::SeedableRng;
    use rand_distr::{Distribution as _, StandardNormal};
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let config = Td3BcConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut normal = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    let v: f64 = StandardNormal.sample(&mut rng);
                    scale * v as f32
                })
                .collect::<Vec<f32>>()
        };
        let b = config.batch_size;
        let batches: Vec<Batch> = (0..16)
            .map(|_| Batch {
                n: b,
                s: normal(b * N_FEATURES, 1.0),
                a: normal(b, 0.5).into_iter().map(|v| v.clamp(-1.0, 1.0)).collect(),
                r: normal(b, 0.01),
                d: vec![0.99; b],
                s2: normal(b * N_FEATURES, 1.0),
            })
            .collect();
        let mut agent = Agent::new(config, 0);
        for k in 0..warmup {
            agent.update(&batches[k as usize % 16], 2.5);
        }
        let start = Instant::now();
        for k in 0..updates {
            agent.update(&batches[k as usize % 16], 2.5);
        }
        let seconds = start.elapsed().as_secs_f64();
        Ok(BenchResult {
            r#impl: "burn-flex".into(),
            threads,
            updates,
            seconds,
            updates_per_s: updates as f64 / seconds,
        })
    })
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
            s: (0..2 * f).map(|k| ((k * 13 % 11) as f32 - 5.0) / 4.0).collect(),
            a: vec![0.25, -0.6],
            r: vec![-0.3, -1.2],
            d: vec![0.99, 0.0],
            s2: (0..2 * f).map(|k| ((k * 7 % 9) as f32 - 4.0) / 3.0).collect(),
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
            let (s, s2) = (&b.s[i * f..(i + 1) * f], &b.s2[i * f..(i + 1) * f]);
            let a2 = actor0.forward(s2).clamp(-1.0, 1.0);
            let target = mlp(&q1_0, &with_action(s2, a2)).min(mlp(&q2_0, &with_action(s2, a2)));
            let y = b.r[i] + b.d[i] * target;
            let x = with_action(s, b.a[i]);
            critic += (f64::from(mlp(&q1_0, &x) - y).powi(2) + f64::from(mlp(&q2_0, &x) - y).powi(2)) / 2.0;
        }
        assert!((f64::from(losses.critic) - critic).abs() < 1e-5 * critic.max(1.0), "{} vs {critic}", losses.critic);

        // The actor step uses the critic after its update.
        let q1_1 = agent.critic.q1.to_dense();
        let (mut q_sum, mut q_abs, mut bc) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..2 {
            let s = &b.s[i * f..(i + 1) * f];
            let pi = actor0.forward(s);
            let q = f64::from(mlp(&q1_1, &with_action(s, pi)));
            q_sum += q;
            q_abs += q.abs();
            bc += f64::from(pi - b.a[i]).powi(2);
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
        b.a = vec![0.4, 0.4];
        for _ in 0..300 {
            agent.update(&b, 0.0);
        }
        for a in agent.act_normalized(&b.s) {
            assert!((a - 0.4).abs() < 0.02, "{a}");
        }
    }
}
