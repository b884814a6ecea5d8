//! A TD3+BC stage's saved state, so that a stopped training goes on where it stopped and
//! ends with the checkpoints an uninterrupted run writes, bit for bit: every member's
//! networks, targets and Adam moments ([`LearnerState`]), the batch stream's position and
//! the epoch logs, after whole epochs.
//!
//! The folder holds `state.bin` (the layers, little-endian f32, member after member) and
//! `state.json` (the counters, the stream, the logs and the digest of `state.bin`, written
//! last as the commit point: `sim_server::commit`). A state is resumed only by the training
//! it came from: the same update hyperparameters, seed, Q weights, replay and starting
//! networks (its fingerprint); the epoch budget is not part of it, so a longer budget goes
//! on from a shorter run's state. Without a folder the training starts from the beginning;
//! a damaged or foreign state is reported and the training starts over.

use std::path::PathBuf;
use std::time::Duration;

use controller::checkpoint::{layer_bytes, read_layers_verified, Dense};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::commit::{FileDigest, Hasher};

use crate::learn::fast::{FastAgent, LearnerState};
use crate::learn::replay::Replay;
use crate::learn::td3bc::{EpochLog, Td3BcConfig};

const FORMAT: &str = "paint-rs-td3bc-resume";
/// The training code this trainer was built from (`build.rs`): a state of other code is
/// not resumed, since its arithmetic may differ.
const LEARN_DIGEST: &str = env!("PAINT_LEARN_DIGEST");
const FORMAT_VERSION: u32 = 1;
const META_FILE: &str = "state.json";
const LAYERS_FILE: &str = "state.bin";

/// Where a stage keeps its state and how often it writes it (at the end of an epoch, once
/// `every` has passed since the last write; never after the last epoch, whose checkpoints
/// are the result).
#[derive(Debug, Clone, PartialEq)]
pub struct Resume {
    /// The state's folder.
    pub dir: PathBuf,
    /// The least time between two writes.
    pub every: Duration,
}

impl Resume {
    /// A state folder written every two minutes of training (a paper-profile member's
    /// state is ≈ 3.4 MB).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into(), every: Duration::from_secs(120) }
    }

    /// Whether a state is saved here (its commit point is written last, so a folder without
    /// it is an unfinished write, not a state).
    pub fn is_saved(&self) -> bool {
        self.dir.join(META_FILE).is_file()
    }

    /// Removes the state (after the stage's result is safe), its commit point first, so
    /// that a stop halfway leaves no state rather than a damaged one. No folder is fine; a
    /// folder that cannot be removed is reported and left: the result is safe either way,
    /// and a later run of the same training that finds it still ends with the same
    /// checkpoints.
    pub fn clear(&self) {
        let _ = std::fs::remove_file(self.dir.join(META_FILE));
        match std::fs::remove_dir_all(&self.dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                tracing::warn!(
                    "the training state {} could not be removed ({e}); delete it by hand",
                    self.dir.display()
                );
            }
            _ => {}
        }
    }
}

/// The batch stream's position: ChaCha8's seed, stream and word position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RngState {
    seed: String,
    stream: u64,
    word_pos: String,
}

impl RngState {
    fn of(rng: &ChaCha8Rng) -> Self {
        let seed = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        Self { seed, stream: rng.get_stream(), word_pos: rng.get_word_pos().to_string() }
    }

    fn rng(&self) -> Result<ChaCha8Rng, String> {
        use rand::SeedableRng as _;
        let bytes: Vec<u8> = (0..self.seed.len())
            .step_by(2)
            .map(|i| self.seed.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok()))
            .collect::<Option<_>>()
            .ok_or("its stream seed is not hex")?;
        let seed: [u8; 32] = bytes.try_into().map_err(|_| "its stream seed is not 32 bytes")?;
        let word_pos: u128 = self.word_pos.parse().map_err(|_| "its stream position is not a number")?;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(word_pos);
        Ok(rng)
    }
}

/// An epoch log as its numbers' bits: JSON's decimal text does not read back every f64
/// exactly, and a resumed run's logs are an uninterrupted run's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct LogBits {
    epoch: usize,
    /// Critic loss, actor loss, mean |Q₁|, wall seconds (`f64::to_bits`).
    bits: [u64; 4],
}

impl LogBits {
    fn of(l: &EpochLog) -> Self {
        Self { epoch: l.epoch, bits: [l.critic_loss, l.actor_loss, l.mean_abs_q, l.wall_s].map(f64::to_bits) }
    }

    fn log(&self) -> EpochLog {
        let [critic_loss, actor_loss, mean_abs_q, wall_s] = self.bits.map(f64::from_bits);
        EpochLog { epoch: self.epoch, critic_loss, actor_loss, mean_abs_q, wall_s }
    }
}

/// One member's counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct MemberCounters {
    q_weight: f64,
    updates: u64,
    adam_steps: [i32; 3],
}

/// `state.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StateMeta {
    format: String,
    format_version: u32,
    /// What training this is the state of ([`fingerprint`]).
    fingerprint: String,
    /// Whole epochs trained.
    epochs_done: usize,
    /// Training seconds so far (the epoch logs' clock goes on from here).
    wall_s: f64,
    rng: RngState,
    members: Vec<MemberCounters>,
    /// Each member's epoch logs so far.
    logs: Vec<Vec<LogBits>>,
    files: std::collections::BTreeMap<String, FileDigest>,
}

/// A state read back: where the stage goes on from.
#[derive(Debug)]
pub struct Resumed {
    /// Whole epochs already trained.
    pub epochs_done: usize,
    /// Training seconds already spent.
    pub wall_s: f64,
    /// The batch stream at that point.
    pub rng: ChaCha8Rng,
    /// Each member's epoch logs so far.
    pub logs: Vec<Vec<EpochLog>>,
}

/// The digest of what makes two trainings the same from their first update on: the
/// training code (`PAINT_LEARN_DIGEST`), the update's hyperparameters, the stream's seed,
/// the Q weights (as bits), the replay and every member's starting networks, which also
/// hold the anchor (π_priori's actor in tuning mode). The epoch budget is not in it.
pub fn fingerprint(
    config: &Td3BcConfig,
    seed: u64,
    q_weights: &[f64],
    replay: &Replay,
    agents: &[FastAgent],
) -> String {
    let mut h = Hasher::default();
    h.update(LEARN_DIGEST.as_bytes());
    h.update(serde_json::to_string(config).unwrap_or_default().as_bytes());
    h.update(&seed.to_le_bytes());
    for w in q_weights {
        h.update(&w.to_le_bytes());
    }
    h.update(replay.digest().fnv1a64.as_bytes());
    for agent in agents {
        h.update(&layer_bytes(&agent.state().layers));
    }
    h.digest().fnv1a64
}

/// Where a stage is: what [`save`] writes beside the agents.
#[derive(Debug, Clone, Copy)]
pub struct Position<'a> {
    /// Whole epochs trained.
    pub epochs_done: usize,
    /// Training seconds so far.
    pub wall_s: f64,
    /// The batch stream.
    pub rng: &'a ChaCha8Rng,
    /// Each member's epoch logs so far.
    pub logs: &'a [Vec<EpochLog>],
}

/// Writes the state of `agents` (Q weights `q_weights`) at `at` (atomically: an interrupted
/// write leaves the previous state readable).
pub fn save(
    resume: &Resume,
    fingerprint: &str,
    agents: &[FastAgent],
    q_weights: &[f64],
    at: Position<'_>,
) -> anyhow::Result<()> {
    let states: Vec<LearnerState> = agents.iter().map(FastAgent::state).collect();
    let layers: Vec<Dense> = states.iter().flat_map(|s| s.layers.iter().cloned()).collect();
    let bytes = layer_bytes(&layers);
    let mut meta = StateMeta {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        fingerprint: fingerprint.into(),
        epochs_done: at.epochs_done,
        wall_s: at.wall_s,
        rng: RngState::of(at.rng),
        members: states
            .iter()
            .zip(q_weights)
            .map(|(s, &q_weight)| MemberCounters { q_weight, updates: s.updates, adam_steps: s.adam_steps })
            .collect(),
        logs: at.logs.iter().map(|l| l.iter().map(LogBits::of).collect()).collect(),
        files: Default::default(),
    };
    sim_server::commit::save_folder(&resume.dir, &[(LAYERS_FILE, &bytes)], META_FILE, |digests| {
        meta.files = digests;
        serde_json::to_vec_pretty(&meta).map_err(|e| format!("cannot write the training state: {e}"))
    })?;
    Ok(())
}

/// [`save`], a failure reported and not passed on: the training goes on without a state.
pub fn save_or_warn(resume: &Resume, fingerprint: &str, agents: &[FastAgent], q_weights: &[f64], at: Position<'_>) {
    if let Err(e) = save(resume, fingerprint, agents, q_weights, at) {
        tracing::warn!(
            "the training state {} could not be saved ({e:#}); training goes on, but a stop now starts it over",
            resume.dir.display()
        );
    }
}

/// Reads the state into `agents` (built from the stage's start), if there is one of this
/// training (`fingerprint`, `q_weights`) before the end of its budget of `total` epochs:
/// `Ok(None)` when there is none, `Err` (saying why) when one is there but cannot be
/// resumed — the agents are then untouched.
pub fn load(
    resume: &Resume,
    fingerprint: &str,
    agents: &mut [FastAgent],
    q_weights: &[f64],
    total: usize,
) -> Result<Option<Resumed>, String> {
    let meta_path = resume.dir.join(META_FILE);
    let text = match std::fs::read(&meta_path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{} cannot be read: {e}", meta_path.display())),
    };
    let meta: StateMeta =
        serde_json::from_slice(&text).map_err(|e| format!("{} is not a training state: {e}", meta_path.display()))?;
    if meta.format != FORMAT || meta.format_version != FORMAT_VERSION {
        return Err(format!(
            "{} is {} version {}, this build reads {FORMAT} version {FORMAT_VERSION}",
            meta_path.display(),
            meta.format,
            meta.format_version
        ));
    }
    let weights: Vec<f64> = meta.members.iter().map(|m| m.q_weight).collect();
    let members_ok = weights.len() == q_weights.len() && meta.logs.len() == agents.len();
    if meta.fingerprint != fingerprint || !members_ok {
        return Err(format!(
            "{} is the state of another training (other training code, data, seed, Q weights {weights:?} or hyperparameters)",
            meta_path.display()
        ));
    }
    if meta.logs.iter().any(|l| l.len() != meta.epochs_done) {
        return Err(format!("{}: its epoch logs do not cover its {} epochs", meta_path.display(), meta.epochs_done));
    }
    if !(meta.wall_s.is_finite() && meta.wall_s >= 0.0) {
        return Err(format!("{}: its training time {} is not a duration", meta_path.display(), meta.wall_s));
    }
    if meta.epochs_done >= total {
        return Err(format!(
            "{} is after epoch {}, past this budget of {total} epochs",
            meta_path.display(),
            meta.epochs_done
        ));
    }
    // every member's layers, in the agents' own shapes, through the checkpoints' reader
    // (its size, digest and finiteness checks)
    let layers_path = resume.dir.join(LAYERS_FILE);
    let shapes: Vec<[usize; 2]> = agents.iter().flat_map(FastAgent::layer_shapes).collect();
    let mut layers = read_layers_verified(&layers_path, &shapes, meta.files.get(LAYERS_FILE))
        .map_err(|e| e.to_string())?
        .into_iter();
    let mut restored = agents.to_vec();
    for (agent, counters) in restored.iter_mut().zip(&meta.members) {
        let per_member = agent.layer_shapes().len();
        let layers = layers.by_ref().take(per_member).collect();
        let state = LearnerState { layers, adam_steps: counters.adam_steps, updates: counters.updates };
        agent.restore(&state).map_err(|e| format!("{}: {e}", layers_path.display()))?;
    }
    let rng = meta.rng.rng().map_err(|e| format!("{}: {e}", meta_path.display()))?;
    agents.clone_from_slice(&restored);
    let logs = meta.logs.iter().map(|l| l.iter().map(LogBits::log).collect()).collect();
    Ok(Some(Resumed { epochs_done: meta.epochs_done, wall_s: meta.wall_s, rng, logs }))
}

/// [`load`], telling the user what happened: a state that cannot be resumed is reported
/// and the training starts over (its folder is overwritten by the next write).
pub fn load_or_start_over(
    resume: &Resume,
    fingerprint: &str,
    agents: &mut [FastAgent],
    q_weights: &[f64],
    what: &str,
    total: usize,
) -> Option<Resumed> {
    match load(resume, fingerprint, agents, q_weights, total) {
        Ok(Some(r)) => {
            tracing::info!("{what}: resuming after epoch {} of {total} from {}", r.epochs_done, resume.dir.display());
            Some(r)
        }
        Ok(None) => None,
        Err(why) => {
            tracing::info!("{what}: not resuming ({why}); training from the start");
            None
        }
    }
}
