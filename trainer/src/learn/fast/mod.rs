//! The TD3+BC update written out by hand (SPEC §5, the same equations as
//! [`crate::learn::td3bc::Agent`], which stays as the reference it is tested against):
//! forward and backward passes of the paper's MLPs on preallocated buffers, burn's Adam,
//! and the twin critics (and π_priori's forward beside the actor's) as independent pieces
//! of work that `rayon::join` runs side by side on a multi-thread pool. Only what the
//! update needs is computed: the actor step back-propagates through Q₁ to its action input
//! only, not into Q₁'s weights.
//!
//! The numbers do not depend on the thread count: each product is one gemm call on one
//! thread (see [`linalg`]), and the pieces that run side by side share nothing.

pub mod linalg;
pub mod mlp;
pub mod slider;

use controller::checkpoint::Dense;
use sim_server::controller::N_FEATURES;

use crate::learn::config::Normaliser;
use crate::learn::replay::Batch;
use crate::learn::td3bc::{Learner, Losses, Networks, Td3BcConfig};
use mlp::{Activations, Adam, Mlp, Scratch};
use slider::SliderTraining;

/// A network trained by the update: online weights, target weights, optimiser and buffers.
#[derive(Debug, Clone)]
struct Trained {
    net: Mlp,
    target: Mlp,
    adam: Adam,
    grads: Vec<Dense>,
    acts: Activations,
    target_acts: Activations,
    scratch: Scratch,
}

impl Trained {
    fn new(net: Mlp) -> Self {
        Self {
            target: net.clone(),
            adam: Adam::new(&net),
            grads: net.zeros_like(),
            acts: Activations::default(),
            target_acts: Activations::default(),
            scratch: Scratch::default(),
            net,
        }
    }

    /// ∂Q/∂a per row of the critic's inputs `x` (`n` rows, the action at column
    /// `N_FEATURES`), through the online network.
    fn action_slope(&mut self, x: &[f32], n: usize) -> Vec<f32> {
        self.net.forward(x, n, &mut self.acts);
        let mut slope = vec![0.0f32; n];
        self.net.backward(x, n, &self.acts, &vec![1.0; n], None, Some((N_FEATURES, &mut slope)), &mut self.scratch);
        slope
    }

    /// One critic step on inputs `x` towards targets `y`: returns (MSE, mean |Q|).
    fn critic_step(&mut self, x: &[f32], y: &[f32], lr: f32) -> (f64, f64) {
        let n = y.len();
        self.net.forward(x, n, &mut self.acts);
        let q = self.acts.output();
        let (mut mse, mut abs) = (0.0f64, 0.0f64);
        let mut d_q = vec![0.0f32; n];
        for ((d, q), y) in d_q.iter_mut().zip(q).zip(y) {
            let e = q - y;
            mse += f64::from(e * e);
            abs += f64::from(q.abs());
            *d = 2.0 * e / n as f32;
        }
        self.net.backward(x, n, &self.acts, &d_q, Some(&mut self.grads), None, &mut self.scratch);
        self.adam.step(&mut self.net, &self.grads, lr);
        (mse / n as f64, abs / n as f64)
    }

    /// Online layers, target layers, Adam's first and second moments, in that order.
    fn state(&self) -> impl Iterator<Item = &Dense> {
        let (m, v, _) = self.adam.parts();
        self.net.layers.iter().chain(&self.target.layers).chain(m).chain(v)
    }

    /// [`Self::state`], to overwrite.
    fn state_mut(&mut self) -> impl Iterator<Item = &mut Dense> {
        let (m, v, _) = self.adam.parts_mut();
        self.net.layers.iter_mut().chain(self.target.layers.iter_mut()).chain(m.iter_mut()).chain(v.iter_mut())
    }
}

/// What a learner's next update reads besides the batch, its config and (in tuning mode)
/// the frozen π_priori it was built with; its buffers are overwritten by every update. A
/// training stage saves it to go on later exactly where it stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerState {
    /// The actor's, Q₁'s and Q₂'s online layers, target layers and Adam moments (first,
    /// then second), network after network.
    pub layers: Vec<Dense>,
    /// Adam's step count of the actor, Q₁ and Q₂.
    pub adam_steps: [i32; 3],
    /// Critic updates so far (the policy delay counts them).
    pub updates: u64,
}

/// `[s | a]`, `n × (F + 1)`: the critics' input.
fn state_action(states: &[f32], actions: &[f32], out: &mut Vec<f32>) {
    out.clear();
    for (s, a) in states.chunks_exact(N_FEATURES).zip(actions) {
        out.extend_from_slice(s);
        out.push(*a);
    }
}

/// The critics' input: `[s | a]`, or `[s | a | λ input]` for critics that read λ.
fn critic_input(states: &[f32], actions: &[f32], lambda_inputs: Option<&[f32]>, out: &mut Vec<f32>) {
    match lambda_inputs {
        None => state_action(states, actions, out),
        Some(l) => {
            out.clear();
            for ((s, a), l) in states.chunks_exact(N_FEATURES).zip(actions).zip(l) {
                out.extend_from_slice(s);
                out.push(*a);
                out.push(*l);
            }
        }
    }
}

/// The hand-written TD3+BC learner: π_priori mode (anchor: the data's action) or tuning
/// mode (anchor: a frozen π_priori), exactly as [`crate::learn::td3bc::Agent::update`].
#[derive(Debug, Clone)]
pub struct FastAgent {
    config: Td3BcConfig,
    actor: Trained,
    q1: Trained,
    q2: Trained,
    prior: Option<(Mlp, Activations)>,
    /// The slider's tuning (λ-conditioned actor, critics of π_priori), if this is one.
    slider: Option<SliderTraining>,
    /// What the paper-method tuning divides the actor's Q term by.
    normaliser: Normaliser,
    /// A regression of the critics onto the batch's returns (every discount 0): no
    /// bootstrap, no actor or target update ([`Self::critics_only`]).
    critics_only: bool,
    updates: u64,
    x: Vec<f32>,
    x_boot: Vec<f32>,
}

impl FastAgent {
    /// Fresh networks, initialised from `seed` as burn's reference initialises them
    /// ([`Networks::init`]).
    pub fn new(config: Td3BcConfig, seed: u64) -> Self {
        let nets = Networks::init(&config, seed);
        Self::from_networks(config, &nets, false)
    }

    /// An agent starting from these weights; with `anchor_to_prior` the actor is anchored
    /// to a frozen copy of the actor (PAINT's tuning) instead of the data.
    pub fn from_networks(config: Td3BcConfig, nets: &Networks, anchor_to_prior: bool) -> Self {
        let actor = Mlp { layers: nets.actor.clone() };
        assert_eq!(actor.inputs(), N_FEATURES, "the actor reads the {N_FEATURES} features");
        let prior = anchor_to_prior.then(|| (actor.clone(), Activations::default()));
        Self {
            config,
            actor: Trained::new(actor),
            q1: Trained::new(Mlp { layers: nets.q1.clone() }),
            q2: Trained::new(Mlp { layers: nets.q2.clone() }),
            prior,
            slider: None,
            normaliser: Normaliser::MeanAbsQ,
            critics_only: false,
            updates: 0,
            x: Vec::new(),
            x_boot: Vec::new(),
        }
    }

    /// This agent with the actor's Q term divided by `normaliser` (the paper's method;
    /// SPEC's is [`Normaliser::MeanAbsQ`]).
    pub fn with_normaliser(mut self, normaliser: Normaliser) -> Self {
        self.normaliser = normaliser;
        self
    }

    /// This agent as a regression of its critics onto the returns of a replay built with
    /// γ = 0 (every bootstrap discount 0, asserted per batch): each update takes the
    /// critic steps only. The full update would compute bootstraps it multiplies by 0 and
    /// actor steps that do not move an actor anchored to itself with a Q weight of 0, so
    /// the critics end bit for bit as under [`Self::update`] (a unit test), at about half
    /// the work.
    pub fn critics_only(mut self) -> Self {
        self.critics_only = true;
        self
    }

    /// A slider learner (see [`slider`]): π_priori's actor `nets.actor` frozen as the
    /// anchor, a conditioned actor that starts as π_priori exactly (its hidden layers are
    /// π_priori's, λ's input weights and the output layer zero, so t = 0 everywhere), and
    /// the critics `nets.q1`, `nets.q2`.
    pub fn slider(config: Td3BcConfig, nets: &Networks, training: SliderTraining) -> Self {
        let mut layers = nets.actor.clone();
        let first = &mut layers[0];
        assert_eq!(first.inputs, N_FEATURES, "π_priori reads the {N_FEATURES} features");
        // weights are inputs × outputs row-major: λ's row goes last
        first.inputs += 1;
        first.weight.extend(std::iter::repeat_n(0.0, first.outputs));
        if let Some(last) = layers.last_mut() {
            last.weight.iter_mut().chain(last.bias.iter_mut()).for_each(|v| *v = 0.0);
        }
        let prior = Mlp { layers: nets.actor.clone() };
        let mut critics = nets.clone();
        if training.critics_read_lambda {
            // λ's input row goes after the action's, zero: the critics start as they were
            for q in [&mut critics.q1, &mut critics.q2] {
                let first = &mut q[0];
                assert_eq!(first.inputs, N_FEATURES + 1, "a critic reads the features and the action");
                first.inputs += 1;
                first.weight.extend(std::iter::repeat_n(0.0, first.outputs));
            }
        }
        let mut agent = Self::from_networks(config, &critics, false);
        agent.actor = Trained::new(Mlp { layers });
        agent.prior = Some((prior, Activations::default()));
        agent.slider = Some(training);
        agent
    }

    /// The slider's training, if this is a slider learner.
    pub fn slider_training(&self) -> Option<&SliderTraining> {
        self.slider.as_ref()
    }

    /// π_priori's layers (a slider learner's anchor).
    pub fn prior_layers(&self) -> Option<&[Dense]> {
        self.prior.as_ref().map(|(net, _)| net.layers.as_slice())
    }

    /// The state a later [`Self::restore`] continues from (π_priori's frozen copy is not in
    /// it: a resumed agent is built from the same start first).
    pub fn state(&self) -> LearnerState {
        let nets = [&self.actor, &self.q1, &self.q2];
        LearnerState {
            layers: nets.iter().flat_map(|t| t.state()).cloned().collect(),
            adam_steps: nets.map(|t| t.adam.parts().2),
            updates: self.updates,
        }
    }

    /// The `[inputs, outputs]` of every layer of [`Self::state`], in its order, without
    /// copying the weights.
    pub fn layer_shapes(&self) -> Vec<[usize; 2]> {
        [&self.actor, &self.q1, &self.q2].into_iter().flat_map(|t| t.state()).map(|l| [l.inputs, l.outputs]).collect()
    }

    /// Continues from `state` (of an agent of the same shapes): the next update is the one
    /// the agent that saved it would have made. An error names the mismatch.
    pub fn restore(&mut self, state: &LearnerState) -> Result<(), String> {
        let ours = self.layer_shapes();
        let theirs: Vec<[usize; 2]> = state.layers.iter().map(|l| [l.inputs, l.outputs]).collect();
        if ours != theirs {
            return Err(format!("its layers {theirs:?} are not this learner's {ours:?}"));
        }
        let mut saved = state.layers.iter();
        for (trained, steps) in [&mut self.actor, &mut self.q1, &mut self.q2].into_iter().zip(state.adam_steps) {
            for (layer, from) in trained.state_mut().zip(saved.by_ref()) {
                layer.weight.copy_from_slice(&from.weight);
                layer.bias.copy_from_slice(&from.bias);
            }
            *trained.adam.parts_mut().2 = steps;
        }
        self.updates = state.updates;
        Ok(())
    }

    /// Hyperparameters.
    pub fn config(&self) -> &Td3BcConfig {
        &self.config
    }

    /// The online actor's layers.
    pub fn actor_layers(&self) -> &[Dense] {
        &self.actor.net.layers
    }

    /// The online critics' layers (Q₁, Q₂).
    pub fn critic_layers(&self) -> (&[Dense], &[Dense]) {
        (&self.q1.net.layers, &self.q2.net.layers)
    }

    /// One critic update, and every `policy_delay`-th an actor and target update, with the
    /// actor's Q weight `q_weight` (α or λ); the target-policy noise is the batch's.
    pub fn update(&mut self, b: &Batch, q_weight: f64) -> Losses {
        let c = &self.config;
        let n = b.n;
        if self.critics_only {
            return self.critics_regression(b);
        }
        if c.policy_noise > 0.0 {
            assert_eq!(b.noise.len(), n, "the batch carries one target-noise draw per row");
        }
        // Critic target: y = R⁽ⁿ⁾ + γ^m(1 − done)·min_j Q′_j(s_{t+m}, clip(π′(s_{t+m}) + ε)),
        // with π′ for the slider either π_priori (its critics evaluate π_priori) or the
        // slider's target actor at the row's λ (its critics read λ).
        let lambdas = self.slider.as_ref().filter(|s| s.critics_read_lambda).map(|s| s.critic_lambdas(self.updates, n));
        let a_boot = match (&self.slider, &lambdas) {
            (Some(_), Some(lambdas)) => self.slider_target_actions(&b.bootstrap_states, lambdas, &b.noise.clone()),
            (Some(_), None) => self.prior_actions(&b.bootstrap_states, n, &b.noise.clone()),
            (None, _) => {
                self.actor.target.forward(&b.bootstrap_states, n, &mut self.actor.target_acts);
                let mut a_boot = self.actor.target_acts.tanh_output();
                for (a, e) in a_boot.iter_mut().zip(&b.noise) {
                    *a = (*a + e).clamp(-1.0, 1.0);
                }
                a_boot
            }
        };
        let lambda_inputs = self.slider.as_ref().zip(lambdas.as_ref()).map(|(s, l)| s.lambda_inputs(l));
        critic_input(&b.bootstrap_states, &a_boot, lambda_inputs.as_deref(), &mut self.x_boot);
        let (q1, q2, x_boot) = (&mut self.q1, &mut self.q2, &self.x_boot);
        rayon::join(
            || q1.target.forward(x_boot, n, &mut q1.target_acts),
            || q2.target.forward(x_boot, n, &mut q2.target_acts),
        );
        let y: Vec<f32> = (0..n)
            .map(|i| {
                let target = q1.target_acts.output()[i].min(q2.target_acts.output()[i]);
                b.returns[i] + b.discounts[i] * target
            })
            .collect();

        // Critic loss MSE(Q₁(s, a), y) + MSE(Q₂(s, a), y); each critic's own gradient.
        critic_input(&b.states, &b.actions, lambda_inputs.as_deref(), &mut self.x);
        let (critic, mean_abs_q) = self.critic_steps(&y);

        let mut actor_loss = None;
        if self.updates.is_multiple_of(self.config.policy_delay) {
            let loss = if self.slider.is_some() { self.slider_actor_step(b) } else { self.actor_step(b, q_weight) };
            actor_loss = Some(loss as f32);
        }
        Losses { critic, actor: actor_loss, mean_abs_q }
    }

    /// Both critics stepped towards `y` at the inputs in `self.x`, in parallel; counts the
    /// update. Returns the summed MSE and Q₁'s mean |Q|.
    fn critic_steps(&mut self, y: &[f32]) -> (f32, f32) {
        let (q1, q2, x, lr) = (&mut self.q1, &mut self.q2, &self.x, self.config.critic_lr as f32);
        let ((mse1, mean_abs_q), (mse2, _)) = rayon::join(|| q1.critic_step(x, y, lr), || q2.critic_step(x, y, lr));
        self.updates += 1;
        ((mse1 + mse2) as f32, mean_abs_q as f32)
    }

    /// [`Self::critics_only`]'s update: both critics stepped towards the returns.
    fn critics_regression(&mut self, b: &Batch) -> Losses {
        assert!(
            b.discounts.iter().all(|&d| d == 0.0),
            "a critics-only regression needs a replay without bootstrap (γ = 0)"
        );
        // y = R + 0·Q′ as the full update forms it: the sum is R itself
        state_action(&b.states, &b.actions, &mut self.x);
        let (critic, mean_abs_q) = self.critic_steps(&b.returns);
        Losses { critic, actor: None, mean_abs_q }
    }

    /// Actor loss −w·mean Q₁(s, π(s)) / mean|Q₁(s, π(s))| + mean (π(s) − anchor)², its
    /// step, and the soft target updates.
    fn actor_step(&mut self, b: &Batch, q_weight: f64) -> f64 {
        let c = &self.config;
        let n = b.n;
        let (actor, prior) = (&mut self.actor, &mut self.prior);
        rayon::join(
            || actor.net.forward(&b.states, n, &mut actor.acts),
            || {
                if let Some((net, acts)) = prior {
                    net.forward(&b.states, n, acts);
                }
            },
        );
        let pi = actor.acts.tanh_output();
        let anchor: Vec<f32> = match prior {
            Some((_, acts)) => acts.tanh_output(),
            None => b.actions.clone(),
        };
        state_action(&b.states, &pi, &mut self.x);
        let q1 = &mut self.q1;
        q1.net.forward(&self.x, n, &mut q1.acts);
        let q = q1.acts.output();
        let (q_sum, q_abs) = q.iter().fold((0.0f64, 0.0f64), |(s, a), &v| (s + f64::from(v), a + f64::from(v.abs())));
        let bc: f64 = pi.iter().zip(&anchor).map(|(p, a)| f64::from((p - a) * (p - a))).sum::<f64>() / n as f64;
        let mut d_pi = vec![0.0f32; n];
        let loss = match self.normaliser {
            Normaliser::MeanAbsQ => {
                let q_scale = ((q_abs / n as f64) as f32).max(1e-6);
                // dL/dQ₁ is the same for every row; back through Q₁ to its action input only.
                let d_q = vec![(-q_weight as f32) / (n as f32 * q_scale); n];
                q1.net.backward(&self.x, n, &q1.acts, &d_q, None, Some((N_FEATURES, &mut d_pi)), &mut q1.scratch);
                -q_weight * (q_sum / n as f64) / f64::from(q_scale) + bc
            }
            Normaliser::Slope => {
                // ∂Q₁/∂a per row, then the Q term divided by its batch mean magnitude
                q1.net.backward(
                    &self.x,
                    n,
                    &q1.acts,
                    &vec![1.0; n],
                    None,
                    Some((N_FEATURES, &mut d_pi)),
                    &mut q1.scratch,
                );
                let norm = (d_pi.iter().map(|g| f64::from(g.abs())).sum::<f64>() / n as f64).max(1e-12);
                d_pi.iter_mut().for_each(|g| *g *= (-q_weight / (n as f64 * norm)) as f32);
                -q_weight * (q_sum / n as f64) / norm + bc
            }
        };
        // … plus the anchor term, through tanh.
        let d_z: Vec<f32> = d_pi
            .iter()
            .zip(&pi)
            .zip(&anchor)
            .map(|((d, p), a)| (d + 2.0 * (p - a) / n as f32) * (1.0 - p * p))
            .collect();
        actor.net.backward(&b.states, n, &actor.acts, &d_z, Some(&mut actor.grads), None, &mut actor.scratch);
        actor.adam.step(&mut actor.net, &actor.grads, c.actor_lr as f32);

        // Targets: θ′ ← τ·θ + (1 − τ)·θ′.
        let tau = c.tau as f32;
        actor.target.soft_update(&actor.net, tau);
        let (q1, q2) = (&mut self.q1, &mut self.q2);
        rayon::join(|| q1.target.soft_update(&q1.net, tau), || q2.target.soft_update(&q2.net, tau));
        loss
    }

    /// The online actor's normalised actions for normalised states (row-major).
    pub fn act_normalized(&self, states: &[f32]) -> Vec<f32> {
        let mut acts = Activations::default();
        self.actor.net.forward(states, states.len() / N_FEATURES, &mut acts);
        acts.tanh_output()
    }
}

/// Fitted-Q evaluation of a fixed policy (Le et al. 2019): one critic regressed on
/// y = R⁽ⁿ⁾ + γ^m(1 − done)·Q′(s_{t+m}, π(s_{t+m})) with π's action at the bootstrap state
/// given (no smoothing noise: π is evaluated, not improved), a soft-updated target every
/// step. The same MLP, Adam and arithmetic as the TD3+BC critics.
#[derive(Debug, Clone)]
pub struct Fqe {
    q: Trained,
    lr: f32,
    tau: f32,
    x: Vec<f32>,
    x_boot: Vec<f32>,
}

impl Fqe {
    /// A fresh critic of `config`'s shape, initialised from `seed` (as TD3+BC's Q₁), with
    /// `config`'s critic learning rate and τ.
    pub fn new(config: &Td3BcConfig, seed: u64) -> Self {
        let nets = Networks::init(config, seed);
        Self {
            q: Trained::new(Mlp { layers: nets.q1 }),
            lr: config.critic_lr as f32,
            tau: config.tau as f32,
            x: Vec::new(),
            x_boot: Vec::new(),
        }
    }

    /// One regression step on batch `b`, π's normalised action at each bootstrap state in
    /// `policy_boot`; returns (MSE, mean |Q|).
    pub fn update(&mut self, b: &Batch, policy_boot: &[f32]) -> (f64, f64) {
        let n = b.n;
        assert_eq!(policy_boot.len(), n, "one policy action per bootstrap state");
        state_action(&b.bootstrap_states, policy_boot, &mut self.x_boot);
        self.q.target.forward(&self.x_boot, n, &mut self.q.target_acts);
        let y: Vec<f32> = (0..n).map(|i| b.returns[i] + b.discounts[i] * self.q.target_acts.output()[i]).collect();
        state_action(&b.states, &b.actions, &mut self.x);
        let out = self.q.critic_step(&self.x, &y, self.lr);
        self.q.target.soft_update(&self.q.net, self.tau);
        out
    }

    /// Q(s, a) for normalised states (row-major) and normalised actions.
    pub fn q(&self, states: &[f32], actions: &[f32]) -> Vec<f32> {
        let mut x = Vec::new();
        state_action(states, actions, &mut x);
        let mut acts = Activations::default();
        self.q.net.forward(&x, actions.len(), &mut acts);
        acts.output().to_vec()
    }
}

impl Learner for FastAgent {
    fn config(&self) -> &Td3BcConfig {
        FastAgent::config(self)
    }
    fn update(&mut self, b: &Batch, q_weight: f64) -> Losses {
        FastAgent::update(self, b, q_weight)
    }
    fn networks(&self) -> Networks {
        let (q1, q2) = self.critic_layers();
        Networks { actor: self.actor_layers().to_vec(), q1: q1.to_vec(), q2: q2.to_vec() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A batch of `n` rows without bootstrap (γ = 0), its values drawn from `k`.
    fn no_bootstrap_batch(n: usize, k: usize) -> Batch {
        let f = N_FEATURES;
        let v = |i: usize, m: usize| ((i * 13 + k * 7) % m) as f32 / m as f32 - 0.5;
        Batch {
            n,
            states: (0..n * f).map(|i| v(i, 17)).collect(),
            actions: (0..n).map(|i| v(i, 5)).collect(),
            returns: (0..n).map(|i| -v(i, 11).abs() - 0.1).collect(),
            discounts: vec![0.0; n],
            bootstrap_states: (0..n * f).map(|i| v(i, 19)).collect(),
            noise: (0..n).map(|i| v(i, 7) * 0.2).collect(),
        }
    }

    #[test]
    fn critics_only_ends_with_the_critics_of_the_full_update() {
        let config = Td3BcConfig { hidden: vec![16, 16], ..Default::default() };
        let nets = Networks::init(&config, 9);
        let mut full = FastAgent::from_networks(config.clone(), &nets, true);
        let mut regression = FastAgent::from_networks(config, &nets, true).critics_only();
        for k in 0..7 {
            let b = no_bootstrap_batch(24, k);
            let (a, b) = (full.update(&b, 0.0), regression.update(&b, 0.0));
            assert_eq!((a.critic, a.mean_abs_q), (b.critic, b.mean_abs_q), "update {k}");
            assert_eq!(b.actor, None, "no actor step");
        }
        assert_eq!(full.critic_layers(), regression.critic_layers(), "bit for bit");
        assert_eq!(full.actor_layers(), nets.actor.as_slice(), "the full update's actor did not move either");
        assert_ne!(regression.critic_layers().0, nets.q1.as_slice(), "the critics learnt");
    }

    #[test]
    #[should_panic(expected = "without bootstrap")]
    fn critics_only_refuses_a_bootstrapped_batch() {
        let config = Td3BcConfig { hidden: vec![4], ..Default::default() };
        let nets = Networks::init(&config, 1);
        let mut b = no_bootstrap_batch(4, 0);
        b.discounts[2] = 0.99;
        FastAgent::from_networks(config, &nets, true).critics_only().update(&b, 0.0);
    }
}
