//! `trainer bench-td3` and the criterion bench `td3_update`: TD3+BC updates of the paper's
//! networks (actor and twin critics 2 × 256, batch 256) on seeded synthetic batches, one
//! implementation for both. Set-up (networks, batches) stays outside the timing.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, StandardNormal};
use serde::Serialize;
use sim_server::controller::N_FEATURES;

use crate::learn::replay::Batch;
use crate::learn::stages::PRIOR_ALPHA;
use crate::learn::td3bc::{Agent, Td3BcConfig};

/// Result of [`bench_td3`].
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

/// `count` batches of `config.batch_size` rows with standard-normal states, actions in
/// [−1, 1], small returns and γ = 0.99 bootstraps, from `seed`.
pub fn synthetic_batches(config: &Td3BcConfig, count: usize, seed: u64) -> Vec<Batch> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal = |n: usize, scale: f32| -> Vec<f32> {
        (0..n)
            .map(|_| {
                let v: f64 = StandardNormal.sample(&mut rng);
                scale * v as f32
            })
            .collect()
    };
    let b = config.batch_size;
    (0..count)
        .map(|_| Batch {
            n: b,
            states: normal(b * N_FEATURES, 1.0),
            actions: normal(b, 0.5).into_iter().map(|v| v.clamp(-1.0, 1.0)).collect(),
            returns: normal(b, 0.01),
            discounts: vec![0.99; b],
            bootstrap_states: normal(b * N_FEATURES, 1.0),
        })
        .collect()
}

/// A π_priori-mode agent of the paper's networks and 16 synthetic batches to cycle.
pub fn bench_setup() -> (Agent, Vec<Batch>) {
    let config = Td3BcConfig::default();
    let batches = synthetic_batches(&config, 16, 0);
    (Agent::new(config, 0), batches)
}

/// Times `updates` TD3+BC updates (16 synthetic batches cycled) after `warmup`, on a pool
/// of `threads` rayon threads.
pub fn bench_td3(updates: u64, warmup: u64, threads: usize) -> anyhow::Result<BenchResult> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    pool.install(|| {
        let (mut agent, batches) = bench_setup();
        for k in 0..warmup {
            agent.update(&batches[k as usize % batches.len()], PRIOR_ALPHA);
        }
        let start = Instant::now();
        for k in 0..updates {
            agent.update(&batches[k as usize % batches.len()], PRIOR_ALPHA);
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
