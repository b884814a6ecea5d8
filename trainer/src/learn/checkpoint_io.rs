//! Policy checkpoints as the learning stages write and read them: the controller's folder
//! (`checkpoint.json` with the normalisation statistics, action range and training record,
//! the actor's weights in `actor.bin`) plus both critics in `critic.bin` so that tuning can
//! resume from π_priori. The format itself is `controller::checkpoint`'s.

use std::path::Path;

use anyhow::bail;
use controller::checkpoint::{
    layer_bytes, read_layers_verified, ActionRange, ActorNet, Checkpoint, CheckpointMeta, Dense, CRITIC_FILE, FORMAT,
    FORMAT_VERSION, STATE_LAYOUT,
};
use sim_server::controller::N_FEATURES;

use crate::data::PatientData;
use crate::learn::inputs::Normalization;
use crate::learn::td3bc::{Learner, Networks};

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
    /// A slider actor's spec and π_priori's layers (its anchor).
    pub slider: Option<(controller::slider::SliderSpec, Vec<Dense>)>,
}

/// Writes `agent`'s actor and critics into checkpoint folder `out`.
pub fn save_policy(out: &Path, agent: &dyn Learner, record: PolicyRecord<'_>) -> anyhow::Result<()> {
    let nets = agent.networks();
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
        critic_layers: nets.q1.iter().map(|d| [d.inputs, d.outputs]).collect(),
        files: Default::default(),
        created_by: format!("trainer {}", env!("CARGO_PKG_VERSION")),
        training: record.training,
        slider: record.slider.as_ref().map(|(spec, _)| spec.clone()),
    };
    let critics: Vec<Dense> = nets.q1.iter().chain(&nets.q2).cloned().collect();
    let critics = layer_bytes(&critics);
    let prior = record.slider.map(|(_, layers)| ActorNet { layers });
    Ok(Checkpoint { meta, actor: ActorNet { layers: nets.actor }, prior }.save_with(out, &[(CRITIC_FILE, &critics)])?)
}

/// Loads a checkpoint with its critics (to resume training).
pub fn load_networks(dir: &Path) -> anyhow::Result<(Checkpoint, Networks)> {
    let checkpoint = Checkpoint::load(dir)?;
    if checkpoint.meta.slider.is_some() {
        bail!("{}: this is a slider policy (a λ-conditioned actor), not a π_priori; tune from the π_priori it was tuned from (its `training.prior`)", dir.display());
    }
    let (q1, q2) = load_critics(&checkpoint, dir)?;
    let nets = Networks { actor: checkpoint.actor.layers.clone(), q1, q2 };
    Ok((checkpoint, nets))
}

/// The two critics' layers of the checkpoint `checkpoint`, read from its folder `dir` (a
/// slider policy's critics read λ beside the action).
pub fn load_critics(checkpoint: &Checkpoint, dir: &Path) -> anyhow::Result<(Vec<Dense>, Vec<Dense>)> {
    let shapes = &checkpoint.meta.critic_layers;
    if shapes.is_empty() {
        bail!("{}: the checkpoint holds no critics (critic_layers is empty); it cannot be tuned", dir.display());
    }
    let both: Vec<[usize; 2]> = shapes.iter().chain(shapes).copied().collect();
    let mut q1 = read_layers_verified(&dir.join(CRITIC_FILE), &both, checkpoint.meta.files.get(CRITIC_FILE))?;
    let q2 = q1.split_off(shapes.len());
    Ok((q1, q2))
}

/// Checks the π_priori in `dir` before a tuning starts from it: one without critics, or
/// trained for another patient or action range, is an error; one trained on another
/// dataset of this patient is a warning on stderr (see [`other_data`]).
pub fn check_prior(dir: &Path, data: &PatientData) -> anyhow::Result<()> {
    let (checkpoint, _) = load_networks(dir)?;
    check_same_patient(&checkpoint, dir, data)?;
    if let Some(problem) = other_data(&checkpoint, dir, data) {
        tracing::warn!("{problem}");
    }
    Ok(())
}

/// Whether a checkpoint (from `dir`) was trained on another dataset than `data` (its saved
/// state statistics differ from the dataset's): a warning for the user, not an error, since
/// starting from a π_priori of other records of the same patient may be meant. The message
/// names the first statistic that differs and the fix.
fn other_data(checkpoint: &Checkpoint, dir: &Path, data: &PatientData) -> Option<String> {
    let diff = crate::learn::inputs::fitted_elsewhere(&checkpoint.meta.normalization, &data.transitions)?;
    Some(format!(
        "{}: the policy was trained on another dataset than {} (state {diff}); its critics and its anchor come from those records, not these — train π_priori on this dataset (`trainer train-prior` with this --data) unless that is meant",
        dir.display(),
        data.transitions.file.display()
    ))
}

/// Checks that a checkpoint (from `dir`) was trained for this dataset's patient and action range.
pub fn check_same_patient(checkpoint: &Checkpoint, dir: &Path, data: &PatientData) -> anyhow::Result<()> {
    let what = format!("the dataset {}", data.transitions.file.display());
    Ok(checkpoint.check_matches(dir, &what, &data.transitions.patient, data.action.max_u_per_min)?)
}
