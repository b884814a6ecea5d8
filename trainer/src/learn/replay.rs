//! The training data in the form the TD3+BC updates read: normalised states and actions,
//! n-step returns (already divided by the reward scale), bootstrap discounts and the
//! normalised states bootstrapped from; uniform batches drawn from it with a seeded stream.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::data::Transitions;
use crate::learn::inputs::{ModelInputs, Normalization};
use crate::learn::nstep::n_step;
use controller::checkpoint::ActionRange;

/// Every transition, ready for the updates.
#[derive(Debug, Clone)]
pub struct Replay {
    /// Rows.
    pub len: usize,
    inputs: ModelInputs,
    returns: Vec<f32>,
    discounts: Vec<f32>,
    bootstrap_states: Vec<f32>,
}

/// One batch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Rows.
    pub n: usize,
    /// Normalised states `[n, F]`.
    pub states: Vec<f32>,
    /// Normalised actions `[n]`.
    pub actions: Vec<f32>,
    /// Scaled n-step returns R⁽ⁿ⁾ `[n]`.
    pub returns: Vec<f32>,
    /// Bootstrap discounts γ^m·(1 − done) `[n]` (0 when the episode terminated within the m steps).
    pub discounts: Vec<f32>,
    /// Normalised states s_{t+m} bootstrapped from `[n, F]`.
    pub bootstrap_states: Vec<f32>,
    /// Target-policy smoothing noise ε `[n]` (clipped; empty when the config has none),
    /// drawn by `Td3BcConfig::target_noise` (td3bc.rs).
    pub noise: Vec<f32>,
}

/// How rewards become the critics' n-step targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReturnSpec {
    /// n of the n-step returns.
    pub n_step: usize,
    /// Discount.
    pub gamma: f64,
    /// Rewards are divided by this,
    pub reward_scale: f64,
    /// after this rule.
    pub norm: RewardNorm,
}

impl Replay {
    /// Builds the replay of `t` with per-row `rewards` (Magni or reward-model labels).
    pub fn build(
        t: &Transitions,
        rewards: &[f32],
        norm: &Normalization,
        action: ActionRange,
        returns: ReturnSpec,
    ) -> Self {
        assert_eq!(rewards.len(), t.len(), "one reward per transition");
        // `RewardNorm::None` copies the rewards as they are, so the default's bits are those
        // of earlier builds
        let scaled: Vec<f32> =
            returns.norm.apply(rewards).iter().map(|&r| (f64::from(r) / returns.reward_scale) as f32).collect();
        // after a termination every step costs the data's worst reward (see `nstep`)
        let worst = scaled.iter().copied().fold(0.0f32, f32::min);
        let ns = n_step(&scaled, &t.terminated, &t.truncated, returns.n_step, returns.gamma, worst);
        let mut bootstrap_states = Vec::with_capacity(t.len() * N_FEATURES);
        for n in &ns {
            bootstrap_states.extend_from_slice(&norm.apply(&t.next_state[n.bootstrap_row]));
        }
        Self {
            len: t.len(),
            inputs: ModelInputs::of(t, norm, action),
            returns: ns.iter().map(|n| n.discounted_return).collect(),
            discounts: ns.iter().map(|n| n.bootstrap_discount).collect(),
            bootstrap_states,
        }
    }

    /// A digest of every number the updates read from the replay: a training stage's
    /// saved state is only resumed on the same data and targets.
    pub fn digest(&self) -> sim_server::commit::FileDigest {
        let mut h = sim_server::commit::Hasher::default();
        let parts = [&self.inputs.states, &self.inputs.actions, &self.returns, &self.discounts, &self.bootstrap_states];
        for v in parts.iter().flat_map(|p| p.iter()) {
            h.update(&v.to_le_bytes());
        }
        h.digest()
    }

    /// The rows `idx`.
    pub fn batch(&self, idx: &[usize]) -> Batch {
        let mut b = Batch { n: idx.len(), ..Default::default() };
        for &i in idx {
            b.states.extend_from_slice(self.inputs.state(i));
            b.actions.push(self.inputs.actions[i]);
            b.returns.push(self.returns[i]);
            b.discounts.push(self.discounts[i]);
            b.bootstrap_states.extend_from_slice(&self.bootstrap_states[i * N_FEATURES..(i + 1) * N_FEATURES]);
        }
        b
    }

    /// A uniform random batch (with replacement).
    pub fn sample(&self, batch_size: usize, rng: &mut ChaCha8Rng) -> Batch {
        let idx: Vec<usize> = (0..batch_size).map(|_| rng.random_range(0..self.len)).collect();
        self.batch(&idx)
    }
}

/// How rewards are put on the critics' scale before the division by `reward_scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardNorm {
    /// The rewards as they are (Magni, or the labels in [−1, 1]): a critic's value carries
    /// the reward's mean as an offset, which sets mean|Q| and so λ's strength.
    #[default]
    None,
    /// (r − mean)/sd over the dataset's rewards (sd 0 counts as 1): every reward has mean 0
    /// and SD 1 before the division, Magni's and the labels' alike.
    Standardise,
}

impl RewardNorm {
    pub(crate) fn is_none(&self) -> bool {
        *self == Self::None
    }

    /// `rewards` under this rule (before the division by the reward scale).
    pub fn apply(self, rewards: &[f32]) -> Vec<f32> {
        match self {
            Self::None => rewards.to_vec(),
            Self::Standardise => {
                let n = rewards.len().max(1) as f64;
                let mean = rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / n;
                let var = rewards.iter().map(|&r| (f64::from(r) - mean).powi(2)).sum::<f64>() / n;
                let sd = if var > 0.0 { var.sqrt() } else { 1.0 };
                rewards.iter().map(|&r| ((f64::from(r) - mean) / sd) as f32).collect()
            }
        }
    }
}
