//! `trainer bench-td3` and the criterion bench `td3_update`: TD3+BC updates of the paper's
//! networks (actor and twin critics 2 × 256, batch 256).
//!
//! `bench_td3` times the real training loop — batches sampled from a replay of real
//! demonstrator data (adult#003, SPEC's calculator), the target noise drawn per batch, the
//! update with its anchor (the data's action, or π_priori in tuning mode) and the loss
//! bookkeeping of [`crate::learn::td3bc::train`] — for either learner. The criterion bench
//! times the update alone on prepared synthetic batches. Set-up stays outside the timing.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, StandardNormal};
use serde::Serialize;
use sim_server::controller::N_FEATURES;

use crate::data::demonstrator::generate_demonstrator_data;
use crate::data::load_data;
use crate::learn::fast::FastAgent;
use crate::learn::inputs::fit;
use crate::learn::replay::{Batch, Replay};
use crate::learn::stages::PRIOR_ALPHA;
use crate::learn::td3bc::{train_step, Agent, Learner, Networks, Td3BcConfig};

/// Which TD3+BC implementation a bench runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// The hand-written update ([`FastAgent`]) that training uses.
    Fast,
    /// burn 0.22's autodiff reference ([`Agent`]).
    Burn,
}

impl Engine {
    /// A learner of this engine from these weights.
    pub fn learner(self, config: Td3BcConfig, nets: &Networks, anchor_to_prior: bool) -> Box<dyn Learner> {
        match self {
            Self::Fast => Box::new(FastAgent::from_networks(config, nets, anchor_to_prior)),
            Self::Burn => Box::new(Agent::from_networks(config, nets, anchor_to_prior)),
        }
    }
}

/// Result of [`bench_td3`].
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// "fast" or "burn".
    pub r#impl: Engine,
    /// "prior" (anchor: the data's action) or "tune" (anchor: π_priori).
    pub mode: &'static str,
    /// rayon threads.
    pub threads: usize,
    /// Timed updates.
    pub updates: u64,
    /// Seconds.
    pub seconds: f64,
    /// Updates per second.
    pub updates_per_s: f64,
}

/// `count` batches of `config.batch_size` rows with standard-normal states, actions in
/// [−1, 1], small returns, γ = 0.99 bootstraps and the config's target noise, from `seed`.
pub fn synthetic_batches(config: &Td3BcConfig, count: usize, seed: u64) -> Vec<Batch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let normal = |n: usize, scale: f32, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n)
            .map(|_| {
                let v: f64 = StandardNormal.sample(rng);
                scale * v as f32
            })
            .collect()
    };
    let b = config.batch_size;
    (0..count)
        .map(|_| Batch {
            n: b,
            states: normal(b * N_FEATURES, 1.0, &mut rng),
            actions: normal(b, 0.5, &mut rng).into_iter().map(|v| v.clamp(-1.0, 1.0)).collect(),
            returns: normal(b, 0.01, &mut rng),
            discounts: vec![0.99; b],
            bootstrap_states: normal(b * N_FEATURES, 1.0, &mut rng),
            noise: config.target_noise(b, &mut rng),
        })
        .collect()
}

/// A π_priori-mode learner of the paper's networks and 16 synthetic batches to cycle.
pub fn bench_setup(engine: Engine) -> (Box<dyn Learner>, Vec<Batch>) {
    let config = Td3BcConfig::default();
    let batches = synthetic_batches(&config, 16, 0);
    let nets = Networks::init(&config, 0);
    (engine.learner(config, &nets, false), batches)
}

/// The replay of 20,000 rows of adult#003's demonstrator data (seed 0, default simulator).
pub fn bench_replay(config: &Td3BcConfig) -> anyhow::Result<Replay> {
    let dir = std::env::temp_dir().join(format!("paint-rs-bench-td3-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let catalog = sim_server::Catalog::embedded();
    generate_demonstrator_data(&catalog, "adult#003", 20_000, 0, sim_server::SimConfig::default(), &dir)?;
    let data = load_data(&dir, "adult#003");
    let _ = std::fs::remove_dir_all(&dir);
    let data = data?;
    let t = &data.transitions;
    Ok(Replay::build(t, &t.reward, &fit(&t.state), data.action, config.returns()))
}

/// Times `updates` steps of the training loop (after `warmup`) of `engine` on a pool of
/// `threads` rayon threads, in π_priori mode or (with `tune`) tuning mode at λ = 1.
pub fn bench_td3(engine: Engine, updates: u64, warmup: u64, threads: usize, tune: bool) -> anyhow::Result<BenchResult> {
    let config = Td3BcConfig::default();
    let replay = bench_replay(&config)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let nets = Networks::init(&config, 0);
        let mut agent = engine.learner(config.clone(), &nets, tune);
        let q_weight = if tune { 1.0 } else { PRIOR_ALPHA };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut sum = crate::learn::td3bc::LossSums::default();
        for _ in 0..warmup {
            sum.add(&train_step(agent.as_mut(), &replay, q_weight, &mut rng));
        }
        let start = Instant::now();
        for _ in 0..updates {
            sum.add(&train_step(agent.as_mut(), &replay, q_weight, &mut rng));
        }
        let seconds = start.elapsed().as_secs_f64();
        std::hint::black_box(sum);
        Ok(BenchResult {
            r#impl: engine,
            mode: if tune { "tune" } else { "prior" },
            threads,
            updates,
            seconds,
            updates_per_s: updates as f64 / seconds,
        })
    })
}

/// Result of [`bench_ensemble`].
#[derive(Debug, Clone, Serialize)]
pub struct EnsembleBench {
    /// Members (λ).
    pub members: usize,
    /// rayon threads.
    pub threads: usize,
    /// Updates per member.
    pub updates_per_member: u64,
    /// Seconds for the members one after the other, each alone.
    pub separate_s: f64,
    /// Seconds for the ensemble.
    pub ensemble_s: f64,
    /// `separate_s / ensemble_s`.
    pub speedup: f64,
    /// Whether every member's weights equal its separate run's, bit for bit.
    pub same_weights: bool,
}

/// Tuning-mode learners for λ = 0.5, 1, 2.5, 5, 0.5, … (`members` of them) on the bench
/// replay: at least `updates` each, in whole epochs, first one after the other (a separate
/// run per λ, each on the same seeded batch stream), then as one ensemble, on `threads`
/// threads.
pub fn bench_ensemble(members: usize, updates: u64, threads: usize) -> anyhow::Result<EnsembleBench> {
    use crate::learn::td3bc::{train, updates_per_epoch};
    let config = Td3BcConfig::default();
    let replay = bench_replay(&config)?;
    let per_epoch = updates_per_epoch(&replay, &config);
    let epochs = usize::try_from(updates)?.div_ceil(per_epoch).max(1);
    let nets = Networks::init(&config, 0);
    let lambdas: Vec<f64> = [0.5, 1.0, 2.5, 5.0].into_iter().cycle().take(members).collect();
    let agents = || -> Vec<FastAgent> {
        lambdas.iter().map(|_| FastAgent::from_networks(config.clone(), &nets, true)).collect()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let since = Instant::now();
        let mut quiet = |_: usize, _: &crate::learn::td3bc::EpochLog| {};
        let mut separate = agents();
        let start = Instant::now();
        for (agent, &w) in separate.iter_mut().zip(&lambdas) {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            train(std::slice::from_mut(agent), &[w], &replay, 1..=epochs, &mut rng, since, &mut quiet);
        }
        let separate_s = start.elapsed().as_secs_f64();
        let mut ensemble = agents();
        let start = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        train(&mut ensemble, &lambdas, &replay, 1..=epochs, &mut rng, since, &mut quiet);
        let ensemble_s = start.elapsed().as_secs_f64();
        let same_weights = separate.iter().zip(&ensemble).all(|(a, b)| a.networks() == b.networks());
        Ok(EnsembleBench {
            members,
            threads,
            updates_per_member: (per_epoch * epochs) as u64,
            separate_s,
            ensemble_s,
            speedup: separate_s / ensemble_s,
            same_weights,
        })
    })
}
