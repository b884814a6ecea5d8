//! Policy checkpoints as the learning stages write and read them: the controller's folder
//! (`checkpoint.json` with the normalisation statistics, action range and training record,
//! the actor's weights in `actor.bin`) plus both critics in `critic.bin` so that tuning can
//! resume from π_priori. The format itself is `controller::checkpoint`'s.

use std::path::Path;

use anyhow::bail;
use controller::checkpoint::{
    read_layers, write_layers, ActionRange, Checkpoint, CheckpointMeta, Dense, CRITIC_FILE, FORMAT, FORMAT_VERSION,
    STATE_LAYOUT,
};
use sim_server::controller::N_FEATURES;

use crate::data::PatientData;
use crate::learn::inputs::Normalization;
use crate::learn::nets::{devices, Actor, Mlp, TwinCritic};
use crate::learn::td3bc::Agent;

/// What a checkpoint says about how it was made.
pub struct PolicyRecord<'a> {
    /// Patient.
    pub patient: &'a str,
    /// "prior" or "tuned".
    pub kind: &'a str,
    /// The actor's Q weight it was trained with (α or λ).
    pub q_weight: f64,
    /// State normalisation.
    pub normalization: &'a Normalization,
    /// Action range.
    pub action: ActionRange,
    /// The training config and summary.
    pub training: serde_json::Value,
}

fn critic_dense(c: &TwinCritic) -> Vec<Dense> {
    let mut v = c.q1.to_dense();
    v.extend(c.q2.to_dense());
    v
}

/// Writes `agent`'s actor and critics into checkpoint folder `out`.
pub fn save_policy(out: &Path, agent: &Agent, record: PolicyRecord<'_>) -> anyhow::Result<()> {
    let meta = CheckpointMeta {
        format: FORMAT.into(),
        format_version: FORMAT_VERSION,
        state_layout: STATE_LAYOUT.into(),
        n_features: N_FEATURES,
        patient: record.patient.into(),
        kind: record.kind.into(),
        lambda: record.q_weight,
        normalization: record.normalization.clone(),
        action: record.action,
        actor_layers: Vec::new(),
        critic_layers: agent.critic.q1.to_dense().iter().map(|d| [d.inputs, d.outputs]).collect(),
        created_by: format!("trainer {}", env!("CARGO_PKG_VERSION")),
        training: record.training,
    };
    Checkpoint { meta, actor: agent.actor.export() }.save(out)?;
    Ok(write_layers(&out.join(CRITIC_FILE), &critic_dense(&agent.critic))?)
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

/// Checks that a checkpoint (from `dir`) was trained for this dataset's patient and action range.
pub fn check_same_patient(checkpoint: &Checkpoint, dir: &Path, data: &PatientData) -> anyhow::Result<()> {
    let what = format!("the dataset {}", data.transitions.file.display());
    Ok(checkpoint.check_matches(dir, &what, &data.transitions.patient, data.action.max_u_per_min)?)
}
