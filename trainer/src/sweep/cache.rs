//! The sweep's cache: datasets, π_priori and reward models live under `SWEEP/cache/`,
//! keyed by a hash of the config that determines them, each built once under a file lock
//! and shared by every trial (and every worker or cluster task) that needs it.

use std::fs::File;
use std::path::Path;

use anyhow::Context;
use sim_server::SimConfig;

pub use crate::sweep::trial::hash_of;
use crate::sweep::trial::{PaintArm, Trial};

/// Cache key of a dataset: patient, seed, size and the simulation config.
pub fn data_key(patient: &str, seed: u64, samples: u64, sim: &SimConfig) -> String {
    hash_of(&("data", patient, seed, samples, sim))
}

/// Cache key of π_priori: its dataset, the TD3+BC config and the epochs.
pub fn prior_key(t: &Trial) -> String {
    hash_of(&("prior", data_key(&t.patient, t.seed, t.samples, &t.sim), &t.train.td3bc, t.train.prior_epochs))
}

/// Cache key of a PAINT trial's reward model: its dataset, the labels' config and the
/// model's config (the same values, as options, that earlier builds hashed).
pub fn reward_key(t: &Trial, arm: &PaintArm) -> String {
    hash_of(&(
        "reward",
        data_key(&t.patient, t.seed, t.samples, &t.sim),
        Some(&arm.preference),
        Some(arm.label_count),
        Some(arm.negated.to_bits()),
        Some(arm.noise.to_bits()),
        &t.train.reward_model,
    ))
}

/// Runs `build` into `dir` unless `dir/.done` exists, under an exclusive lock on
/// `dir.lock`, so concurrent workers build each cache entry once.
pub fn cached(dir: &Path, build: impl FnOnce(&Path) -> anyhow::Result<()>) -> anyhow::Result<()> {
    let done = dir.join(".done");
    if done.is_file() {
        return Ok(());
    }
    let parent = dir.parent().context("cache entry has a parent")?;
    std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
    let lock_path = dir.with_extension("lock");
    let lock = File::create(&lock_path).with_context(|| format!("creating {}", lock_path.display()))?;
    lock.lock().with_context(|| format!("locking {}", lock_path.display()))?;
    if !done.is_file() {
        if dir.exists() {
            std::fs::remove_dir_all(dir).with_context(|| format!("clearing the unfinished {}", dir.display()))?;
        }
        build(dir)?;
        std::fs::write(&done, b"").with_context(|| format!("writing {}", done.display()))?;
    }
    Ok(())
}
