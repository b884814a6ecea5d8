//! Trained policies on disk (SPEC §5 "Checkpoint"): one folder holds everything needed to
//! serve the actor with no other input: `checkpoint.json` (format, patient, state layout,
//! normalisation statistics, action range, network shapes, the resolved training config)
//! and `actor.bin` (the actor's weights, little-endian f32). The trainer also writes both
//! critics' weights beside them (`critic.bin`, same format) to resume training; serving
//! needs only the first two files. Every failure is a [`CheckpointError`] naming the file.
//!
//! The actor runs here in plain Rust, not through burn: one observation costs a few
//! microseconds with no tensor set-up, and the controller service and the in-process
//! evaluator share this one forward pass, so they cannot disagree.

use std::path::{Path, PathBuf};

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

pub use crate::dense::Dense;
pub use crate::slider::{LambdaError, SliderSpec};
use crate::torch;

/// What can be wrong with a checkpoint folder or its use; each message names the folder or
/// file and the fix.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// No `checkpoint.json`.
    #[error("{dir} is not a checkpoint folder: {META_FILE} is missing (train one with `trainer train-prior` or `trainer tune`)")]
    NotACheckpoint {
        /// The folder.
        dir: PathBuf,
    },
    /// A file that cannot be read or written.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done.
        what: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A file that cannot be written atomically.
    #[error("{0}")]
    Write(#[from] sim_server::SimError),
    /// `checkpoint.json` is not valid JSON of the layout.
    #[error("{path} is not a valid checkpoint: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The error.
        source: serde_json::Error,
    },
    /// Something in the folder that this build cannot use (another format, layout, shape,
    /// damaged weights).
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong and how to fix it.
        problem: String,
    },
    /// The checkpoint belongs to another patient or action range than asked.
    #[error("checkpoint {dir} {problem}")]
    Mismatch {
        /// The folder.
        dir: PathBuf,
        /// What differs and how to fix it.
        problem: String,
    },
}

/// Result of the checkpoint functions.
pub type Result<T> = std::result::Result<T, CheckpointError>;

fn invalid(path: &Path, problem: String) -> CheckpointError {
    CheckpointError::Invalid { path: path.to_path_buf(), problem }
}

/// `checkpoint.json`'s format tag.
pub const FORMAT: &str = "paint-rs checkpoint";
/// Layout version of the checkpoint folder.
pub const FORMAT_VERSION: u32 = 1;
/// The state the actor expects: SPEC §3's 21 features in sim-server's order.
pub const STATE_LAYOUT: &str =
    "paint-state-v1 (SPEC §3: cgm, 8 cgm windows, 8 insulin windows, iob, cob, weight, mean basal)";
/// Metadata file.
pub const META_FILE: &str = "checkpoint.json";
/// Actor weights file.
pub const ACTOR_FILE: &str = "actor.bin";
/// Twin-critic weights file (training only).
pub const CRITIC_FILE: &str = "critic.bin";
/// π_priori's actor in a slider checkpoint (the anchor the conditioned actor departs from).
pub const PRIOR_ACTOR_FILE: &str = "prior_actor.bin";

/// z-score statistics of the state (a feature with sd 0 is centred only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateNormalization {
    /// Mean of each feature.
    pub mean: Vec<f32>,
    /// Standard deviation of each feature.
    pub std: Vec<f32>,
}

impl StateNormalization {
    /// The normalised state.
    pub fn apply(&self, state: &[f32; N_FEATURES]) -> [f32; N_FEATURES] {
        let mut out = [0.0f32; N_FEATURES];
        for (i, o) in out.iter_mut().enumerate() {
            let centred = state[i] - self.mean[i];
            *o = if self.std[i] > 0.0 { centred / self.std[i] } else { centred };
        }
        out
    }
}

/// Basal action range; the actor's tanh output −1…1 maps linearly onto it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionRange {
    /// Lower bound, U/min (0).
    pub min_u_per_min: f64,
    /// Upper bound, U/min.
    pub max_u_per_min: f64,
}

impl ActionRange {
    /// U/min → −1…1.
    pub fn normalize(&self, a: f64) -> f64 {
        2.0 * (a - self.min_u_per_min) / (self.max_u_per_min - self.min_u_per_min) - 1.0
    }
    /// −1…1 → U/min.
    pub fn denormalize(&self, a: f64) -> f64 {
        self.min_u_per_min + (a + 1.0) * 0.5 * (self.max_u_per_min - self.min_u_per_min)
    }
}

/// The actor: dense layers with ReLU between them and tanh after the last.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorNet {
    /// Layers, input first.
    pub layers: Vec<Dense>,
}

impl ActorNet {
    /// The tanh output (−1…1) for a normalised state.
    pub fn forward(&self, x: &[f32]) -> f32 {
        let mut a = x.to_vec();
        let mut b = Vec::new();
        for (i, layer) in self.layers.iter().enumerate() {
            layer.forward(&a, &mut b);
            if i + 1 < self.layers.len() {
                b.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            std::mem::swap(&mut a, &mut b);
        }
        a[0].tanh()
    }

    /// Layer shapes `[inputs, outputs]`.
    pub fn shapes(&self) -> Vec<[usize; 2]> {
        self.layers.iter().map(|l| [l.inputs, l.outputs]).collect()
    }
}

/// `checkpoint.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// [`STATE_LAYOUT`].
    pub state_layout: String,
    /// State features the actor takes.
    pub n_features: usize,
    /// Patient the policy was trained for.
    pub patient: String,
    /// `prior` (π_priori) or `tuned`.
    pub kind: String,
    /// λ of the tuning (α = 2.5 for π_priori).
    pub lambda: f64,
    /// State normalisation.
    pub normalization: StateNormalization,
    /// Action range.
    pub action: ActionRange,
    /// Actor layer shapes `[inputs, outputs]`, input first.
    pub actor_layers: Vec<[usize; 2]>,
    /// Layer shapes of each twin critic in `critic.bin` (Q₁'s layers, then Q₂'s), kept to
    /// resume training; serving does not read them.
    #[serde(default)]
    pub critic_layers: Vec<[usize; 2]>,
    /// What wrote it.
    pub created_by: String,
    /// The resolved training configuration and a summary of the training.
    pub training: serde_json::Value,
    /// Length and digest of each weights file (`actor.bin`, `critic.bin`): this file is the
    /// folder's commit point (`sim_server::commit`), so weights are never read beside
    /// another save's statistics. Empty in folders written before digests were recorded.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub files: std::collections::BTreeMap<String, sim_server::commit::FileDigest>,
    /// A λ-conditioned actor's slider (`crate::slider`): the actor reads the state and λ,
    /// and departs from π_priori (`prior_actor.bin`) by at most ρ(λ); `lambda` is the λ it
    /// serves. Absent for π_priori and the paper's tuned actors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slider: Option<SliderSpec>,
}

impl CheckpointMeta {
    /// What a safetensors file of this checkpoint holds (its `__metadata__`): `network` is
    /// `actor`, `prior_actor` (a slider's π_priori) or `critic`.
    fn tensor_about(&self, network: &str) -> BTreeMap<String, String> {
        let slider_input = if self.slider.is_some() { ", then λ / slider.lambda_max" } else { "" };
        let (layout, input, output) = match network {
            "critic" => (
                "two critics, q1.* and q2.*, each torch.nn.Sequential(Linear, ReLU, …, Linear)",
                format!("the normalised state as the actor's, then the normalised action (−1…1){slider_input}"),
                "Q(s, a), the discounted return of the reward it was trained on".to_string(),
            ),
            _ => (
                "torch.nn.Sequential(Linear, ReLU, …, Linear), then tanh",
                format!(
                    "the {} state features of state_layout, each (x − mean) / std (where std is 0: x − mean){}",
                    self.n_features,
                    if network == "actor" { slider_input } else { "" }
                ),
                "a ∈ (−1, 1); the dose in U/min is min + (a + 1) / 2 · (max − min) of `action`".to_string(),
            ),
        };
        let mut about = BTreeMap::from([
            ("format".to_string(), format!("{FORMAT} {FORMAT_VERSION}, {META_FILE} is the description")),
            ("network".to_string(), network.to_string()),
            ("layout".to_string(), layout.to_string()),
            ("input".to_string(), input),
            ("output".to_string(), output),
            ("state_layout".to_string(), self.state_layout.clone()),
            ("patient".to_string(), self.patient.clone()),
            ("kind".to_string(), self.kind.clone()),
            ("normalization".to_string(), torch::json_text(&self.normalization)),
            ("action".to_string(), torch::json_text(&self.action)),
        ]);
        if let Some(slider) = &self.slider {
            about.insert("slider".to_string(), torch::json_text(slider));
            about.insert(
                "slider_policy".to_string(),
                "a(s, λ) = clip(p(s) + radius_per_lambda · λ · t(s, λ), −1, 1) with p π_priori's output (prior_actor) and t this actor's; never above p(s) while the CGM, now or 30 min ahead on its trend, is below low_guard_mg_dl (controller/src/slider.rs)".to_string(),
            );
        }
        about
    }
}

/// A loaded checkpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// Metadata.
    pub meta: CheckpointMeta,
    /// The actor.
    pub actor: ActorNet,
    /// π_priori's actor, for a slider checkpoint (`meta.slider`).
    pub prior: Option<ActorNet>,
}

impl Checkpoint {
    /// The basal dose for a raw (unnormalised) state, U/min, inside the action range; a
    /// slider checkpoint acts at its λ (`meta.lambda`).
    pub fn act_u_per_min(&self, state: &[f64; N_FEATURES]) -> f64 {
        let s: [f32; N_FEATURES] = std::array::from_fn(|i| state[i] as f32);
        let x = self.meta.normalization.apply(&s);
        let a = match (&self.meta.slider, &self.prior) {
            (Some(slider), Some(prior)) => {
                let p = prior.forward(&x);
                let lambda = self.meta.lambda;
                if lambda == 0.0 {
                    p
                } else {
                    let mut input = x.to_vec();
                    input.push(slider.lambda_input(lambda));
                    let t = self.actor.forward(&input);
                    slider.compose(p, t, lambda, slider.guard_at(state[0], state[1])).0
                }
            }
            _ => self.actor.forward(&x),
        };
        self.meta.action.denormalize(f64::from(a))
    }

    /// Serves λ from the next action on: a slider checkpoint within its safe range (λ = 0,
    /// π_priori, always). Anything else is refused and the λ served stays as it was.
    pub fn set_lambda(&mut self, lambda: f64) -> std::result::Result<(), LambdaError> {
        let Some(slider) = &self.meta.slider else {
            return Err(LambdaError::NotASlider(self.meta.kind.clone()));
        };
        slider.check_servable(lambda)?;
        self.meta.lambda = lambda;
        Ok(())
    }

    /// This slider checkpoint at λ, whether or not λ is in its safe range: for the closed-loop
    /// evaluations that find the range, never for dosing.
    pub fn at_lambda_unchecked(&self, lambda: f64) -> Self {
        let mut c = self.clone();
        c.meta.lambda = lambda;
        c
    }

    /// Refuses to act for another patient or another action range: `dir` is where the
    /// checkpoint came from and `what` names what it is asked to serve (for the message).
    pub fn check_matches(&self, dir: &Path, what: &str, patient: &str, action_max_u_per_min: f64) -> Result<()> {
        let m = &self.meta;
        let mismatch = |problem: String| Err(CheckpointError::Mismatch { dir: dir.to_path_buf(), problem });
        if m.patient != patient {
            return mismatch(format!(
                "was trained for patient {}, but {what} is {patient}'s; use that patient's own checkpoint",
                m.patient
            ));
        }
        let max = m.action.max_u_per_min;
        if (max - action_max_u_per_min).abs() > 1e-9 * max.abs().max(1e-12) {
            return mismatch(format!(
                "maps actions onto 0..{max} U/min, but {what} gives 0..{action_max_u_per_min}; use the pump and features config it was trained with"
            ));
        }
        Ok(())
    }

    /// Writes `dir/checkpoint.json` and `dir/actor.bin` as one commit (`sim_server::commit`).
    pub fn save(&self, dir: &Path) -> Result<()> {
        self.save_with(dir, &[])
    }

    /// [`Checkpoint::save`] with more weights files (`critic.bin`) in the same commit. Each
    /// network is also written as safetensors in torch's layout (`crate::torch`), in the
    /// same commit.
    pub fn save_with(&self, dir: &Path, extra: &[(&str, &[u8])]) -> Result<()> {
        let mut meta = self.meta.clone();
        meta.actor_layers = self.actor.shapes();
        let tensors_error = |file: &str, problem: String| invalid(&dir.join(file), problem);
        let actor = layer_bytes(&self.actor.layers);
        let actor_tensors = torch::to_safetensors(&[("", &self.actor.layers)], &meta.tensor_about("actor"))
            .map_err(|p| tensors_error(torch::ACTOR_TENSORS, p))?;
        let prior = match &self.prior {
            Some(p) => {
                let tensors = torch::to_safetensors(&[("", &p.layers)], &meta.tensor_about("prior_actor"))
                    .map_err(|e| tensors_error(torch::PRIOR_ACTOR_TENSORS, e))?;
                Some((layer_bytes(&p.layers), tensors))
            }
            None => None,
        };
        let critic_tensors = match extra.iter().find(|(name, _)| *name == CRITIC_FILE) {
            Some((_, bytes)) => {
                let both: Vec<[usize; 2]> = meta.critic_layers.iter().chain(&meta.critic_layers).copied().collect();
                let mut q1 = layers_from_bytes(&dir.join(CRITIC_FILE), bytes, &both)?;
                let q2 = q1.split_off(meta.critic_layers.len());
                let about = meta.tensor_about("critic");
                Some(
                    torch::to_safetensors(&[("q1.", &q1), ("q2.", &q2)], &about)
                        .map_err(|p| tensors_error(torch::CRITIC_TENSORS, p))?,
                )
            }
            None => None,
        };
        let mut files: Vec<(&str, &[u8])> = vec![(ACTOR_FILE, &actor), (torch::ACTOR_TENSORS, &actor_tensors)];
        if let Some((bin, tensors)) = &prior {
            files.push((PRIOR_ACTOR_FILE, bin));
            files.push((torch::PRIOR_ACTOR_TENSORS, tensors));
        }
        files.extend_from_slice(extra);
        if let Some(tensors) = &critic_tensors {
            files.push((torch::CRITIC_TENSORS, tensors));
        }
        sim_server::commit::save_folder(dir, &files, META_FILE, |digests| {
            meta.files = digests;
            serde_json::to_vec_pretty(&meta).map_err(|e| format!("cannot write the metadata: {e}"))
        })?;
        Ok(())
    }

    /// Reads a checkpoint folder, checking its format, state layout and weights.
    pub fn load(dir: &Path) -> Result<Self> {
        let meta_path = dir.join(META_FILE);
        if !meta_path.is_file() {
            return Err(CheckpointError::NotACheckpoint { dir: dir.to_path_buf() });
        }
        let text = std::fs::read_to_string(&meta_path).map_err(|source| CheckpointError::Io {
            what: "reading",
            path: meta_path.clone(),
            source,
        })?;
        let meta: CheckpointMeta =
            serde_json::from_str(&text).map_err(|source| CheckpointError::Json { path: meta_path.clone(), source })?;
        if meta.format != FORMAT || meta.format_version != FORMAT_VERSION {
            return Err(invalid(
                &meta_path,
                format!(
                    "format '{}' version {}, this build reads '{FORMAT}' version {FORMAT_VERSION}; retrain the policy",
                    meta.format, meta.format_version
                ),
            ));
        }
        if meta.state_layout != STATE_LAYOUT || meta.n_features != N_FEATURES {
            return Err(invalid(
                &meta_path,
                format!(
                    "trained on state layout '{}' ({} features), this build builds '{STATE_LAYOUT}' ({N_FEATURES}); retrain on data from this build",
                    meta.state_layout, meta.n_features
                ),
            ));
        }
        let bad_norm = meta.normalization.mean.len() != N_FEATURES
            || meta.normalization.std.len() != N_FEATURES
            || meta.normalization.mean.iter().chain(&meta.normalization.std).any(|v| !v.is_finite());
        let a = meta.action;
        if bad_norm
            || !(a.min_u_per_min.is_finite() && a.max_u_per_min.is_finite() && a.max_u_per_min > a.min_u_per_min)
        {
            return Err(invalid(&meta_path, "the normalisation statistics or the action range are invalid".into()));
        }
        // a slider's actor reads λ after the state
        let inputs = N_FEATURES + usize::from(meta.slider.is_some());
        check_actor_shapes(&meta_path, &meta.actor_layers, inputs)?;
        let layers = read_layers_verified(&dir.join(ACTOR_FILE), &meta.actor_layers, meta.files.get(ACTOR_FILE))?;
        let prior = match &meta.slider {
            Some(slider) => {
                check_actor_shapes(&meta_path, &slider.prior_layers, N_FEATURES)?;
                let positive = |v: f64| v.is_finite() && v > 0.0;
                let bad = !(positive(slider.radius_per_lambda)
                    && positive(slider.lambda_max)
                    && meta.lambda.is_finite()
                    && meta.lambda >= 0.0);
                if bad {
                    return Err(invalid(&meta_path, "the slider's radius, λ range or λ is invalid".into()));
                }
                let path = dir.join(PRIOR_ACTOR_FILE);
                Some(ActorNet {
                    layers: read_layers_verified(&path, &slider.prior_layers, meta.files.get(PRIOR_ACTOR_FILE))?,
                })
            }
            None => None,
        };
        Ok(Self { meta, actor: ActorNet { layers }, prior })
    }
}

/// An actor's layers must chain from `inputs` to one action.
fn check_actor_shapes(meta_path: &Path, shapes: &[[usize; 2]], inputs: usize) -> Result<()> {
    let chained = shapes.windows(2).all(|w| w[0][1] == w[1][0]);
    if shapes.is_empty() || shapes[0][0] != inputs || shapes[shapes.len() - 1][1] != 1 || !chained {
        return Err(invalid(meta_path, format!("actor layers {shapes:?} do not map {inputs} inputs to one action")));
    }
    Ok(())
}

/// Layers as little-endian f32 bytes (each layer's weights, then its biases).
pub fn layer_bytes(layers: &[Dense]) -> Vec<u8> {
    let mut bytes = Vec::new();
    for l in layers {
        for v in l.weight.iter().chain(&l.bias) {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

/// Writes layers as [`layer_bytes`], atomically (a file on its own; a folder's weights go
/// through [`Checkpoint::save_with`] or `sim_server::commit`).
pub fn write_layers(path: &Path, layers: &[Dense]) -> Result<()> {
    Ok(sim_server::dataset::write_atomically(path, &layer_bytes(layers))?)
}

/// Reads layers of these `[inputs, outputs]` shapes written by [`write_layers`]; a file of
/// the wrong size or with non-finite values is an error naming it.
pub fn read_layers(path: &Path, shapes: &[[usize; 2]]) -> Result<Vec<Dense>> {
    read_layers_verified(path, shapes, None)
}

/// [`read_layers`] of the file its folder's metadata committed (`digest`): see
/// `sim_server::commit::read_verified`.
pub fn read_layers_verified(
    path: &Path,
    shapes: &[[usize; 2]],
    digest: Option<&sim_server::commit::FileDigest>,
) -> Result<Vec<Dense>> {
    let bytes = match digest {
        None => std::fs::read(path).map_err(|source| CheckpointError::Io {
            what: "reading",
            path: path.to_path_buf(),
            source,
        })?,
        Some(_) => sim_server::commit::read_verified(path, digest).map_err(|problem| invalid(path, problem))?,
    };
    layers_from_bytes(path, &bytes, shapes)
}

/// Layers of these shapes from [`layer_bytes`]' bytes (read from `path`, for the message).
fn layers_from_bytes(path: &Path, bytes: &[u8], shapes: &[[usize; 2]]) -> Result<Vec<Dense>> {
    let expected: usize = shapes.iter().map(|[i, o]| (i + 1) * o * 4).sum();
    if bytes.len() != expected {
        return Err(invalid(
            path,
            format!("{} bytes, the layers in {META_FILE} need {expected}; the checkpoint is damaged", bytes.len()),
        ));
    }
    let mut floats = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
    let layers: Vec<Dense> = shapes
        .iter()
        .map(|&[inputs, outputs]| Dense {
            inputs,
            outputs,
            weight: floats.by_ref().take(inputs * outputs).collect(),
            bias: floats.by_ref().take(outputs).collect(),
        })
        .collect();
    if layers.iter().any(|l| l.weight.iter().chain(&l.bias).any(|v| !v.is_finite())) {
        return Err(invalid(path, "the weights hold NaN or infinite values; retrain the policy".into()));
    }
    Ok(layers)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn tiny(patient: &str) -> Checkpoint {
        let layer = |inputs: usize, outputs: usize, scale: f32| Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(|k| ((k % 7) as f32 - 3.0) * scale).collect(),
            bias: (0..outputs).map(|k| k as f32 * 0.01).collect(),
        };
        Checkpoint {
            meta: CheckpointMeta {
                format: FORMAT.into(),
                format_version: FORMAT_VERSION,
                state_layout: STATE_LAYOUT.into(),
                n_features: N_FEATURES,
                patient: patient.into(),
                kind: "prior".into(),
                lambda: 2.5,
                normalization: StateNormalization { mean: vec![1.0; N_FEATURES], std: vec![2.0; N_FEATURES] },
                action: ActionRange { min_u_per_min: 0.0, max_u_per_min: 0.1 },
                actor_layers: vec![],
                critic_layers: vec![],
                created_by: "test".into(),
                training: serde_json::json!({}),
                files: Default::default(),
                slider: None,
            },
            actor: ActorNet { layers: vec![layer(N_FEATURES, 4, 0.01), layer(4, 1, 0.1)] },
            prior: None,
        }
    }

    #[test]
    fn forward_pass_by_hand() {
        let c = tiny("adult#003");
        let x = [0.5f32; N_FEATURES];
        let mut h = [0.0f32; 4];
        for (j, hj) in h.iter_mut().enumerate() {
            *hj = j as f32 * 0.01 + (0..N_FEATURES).map(|i| 0.5 * c.actor.layers[0].weight[i * 4 + j]).sum::<f32>();
            *hj = hj.max(0.0);
        }
        let out: f32 = h.iter().enumerate().map(|(j, v)| v * c.actor.layers[1].weight[j]).sum();
        assert!((c.actor.forward(&x) - out.tanh()).abs() < 1e-6);
        let dose = c.act_u_per_min(&[2.0; N_FEATURES]);
        assert!((0.0..=0.1).contains(&dose));
    }

    #[test]
    fn save_and_load_round_trip_and_damage_is_named() {
        let dir = tempfile::tempdir().expect("tmp");
        let c = tiny("adult#003");
        c.save(dir.path()).expect("save");
        let back = Checkpoint::load(dir.path()).expect("load");
        assert_eq!(back.actor, c.actor);
        assert_eq!(back.meta.actor_layers, vec![[N_FEATURES, 4], [4, 1]]);

        let weights = dir.path().join(ACTOR_FILE);
        std::fs::write(&weights, [0u8; 12]).expect("damage");
        let e = Checkpoint::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("actor.bin") && e.contains("damaged"), "{e}");

        c.save(dir.path()).expect("save");
        let meta = dir.path().join(META_FILE);
        let text = std::fs::read_to_string(&meta).expect("read").replace("paint-state-v1", "paint-state-v0");
        std::fs::write(&meta, text).expect("write");
        let e = Checkpoint::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("state layout") && e.contains("checkpoint.json"), "{e}");

        let e = Checkpoint::load(&dir.path().join("missing")).unwrap_err().to_string();
        assert!(e.contains("not a checkpoint folder"), "{e}");
    }

    /// `tiny`'s actor as π_priori under a conditioned actor (one more input, λ) with a slider.
    fn tiny_slider() -> Checkpoint {
        let mut c = tiny("adult#003");
        let prior = c.actor.clone();
        let mut first = c.actor.layers[0].clone();
        first.inputs += 1;
        first.weight.extend((0..first.outputs).map(|j| 0.3 + j as f32 * 0.1));
        c.actor.layers[0] = first;
        c.meta.kind = "tuned".into();
        c.meta.lambda = 0.0;
        c.meta.slider = Some(SliderSpec {
            radius_per_lambda: 0.1,
            lambda_max: 5.0,
            low_guard_mg_dl: 100.0,
            guard: Default::default(),
            high_guard_mg_dl: None,
            safe_lambda_max: Some(2.0),
            prior_layers: prior.shapes(),
        });
        c.prior = Some(prior);
        c
    }

    #[test]
    fn a_slider_checkpoint_round_trips_serves_the_prior_at_zero_and_refuses_beyond_its_safe_range() {
        let dir = tempfile::tempdir().expect("tmp");
        let c = tiny_slider();
        c.save(dir.path()).expect("save");
        assert!(dir.path().join(PRIOR_ACTOR_FILE).is_file());
        let mut back = Checkpoint::load(dir.path()).expect("load");
        assert_eq!(back, {
            let mut c = c.clone();
            c.meta.actor_layers = c.actor.shapes();
            c.meta.files = back.meta.files.clone();
            c
        });
        let state = [180.0; N_FEATURES];
        let prior_dose = {
            let mut p = tiny("adult#003");
            p.meta.lambda = 0.0;
            p.act_u_per_min(&state)
        };
        assert_eq!(back.act_u_per_min(&state), prior_dose, "λ = 0 is π_priori, bit for bit");
        back.set_lambda(2.0).expect("within the safe range");
        let moved = back.act_u_per_min(&state);
        assert_ne!(moved, prior_dose);
        // at most ρ(2) = 0.2 normalised units = 0.01 U/min on this 0…0.1 U/min range
        assert!((moved - prior_dose).abs() <= 0.2 * 0.05 + 1e-9, "{moved} vs {prior_dose}");
        let e = back.set_lambda(2.5).expect_err("beyond").to_string();
        assert!(e.contains("safe range"), "{e}");
        assert_eq!(back.meta.lambda, 2.0, "a refused λ leaves the served one");
        assert!(tiny("adult#003").set_lambda(1.0).is_err(), "no slider, no λ to move");
        // a damaged prior is named
        std::fs::write(dir.path().join(PRIOR_ACTOR_FILE), [0u8; 8]).expect("damage");
        let e = Checkpoint::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains(PRIOR_ACTOR_FILE), "{e}");
    }

    #[test]
    fn every_network_is_also_written_in_torch_s_layout_with_what_it_reads() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut c = tiny_slider();
        let critic =
            |k: f32| Dense { inputs: N_FEATURES + 2, outputs: 1, weight: vec![k; N_FEATURES + 2], bias: vec![-k] };
        c.meta.critic_layers = vec![[N_FEATURES + 2, 1]];
        c.save_with(dir.path(), &[(CRITIC_FILE, &layer_bytes(&[critic(0.5), critic(-2.0)]))]).expect("save");
        let read = |file: &str, prefix: &str, shapes: &[[usize; 2]]| {
            let bytes = std::fs::read(dir.path().join(file)).expect(file);
            torch::read_network(&bytes, prefix, shapes).expect(file)
        };
        assert_eq!(read(torch::ACTOR_TENSORS, "", &c.actor.shapes()), c.actor.layers);
        let prior = c.prior.as_ref().expect("prior");
        assert_eq!(read(torch::PRIOR_ACTOR_TENSORS, "", &prior.shapes()), prior.layers);
        assert_eq!(read(torch::CRITIC_TENSORS, "q1.", &c.meta.critic_layers), [critic(0.5)]);
        assert_eq!(read(torch::CRITIC_TENSORS, "q2.", &c.meta.critic_layers), [critic(-2.0)]);
        let bytes = std::fs::read(dir.path().join(torch::ACTOR_TENSORS)).expect("actor");
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).expect("header");
        let about = header.metadata().clone().expect("__metadata__");
        assert!(about["input"].contains("λ / slider.lambda_max") && about["slider_policy"].contains("clip"));
        let norm: StateNormalization = serde_json::from_str(&about["normalization"]).expect("normalization");
        assert_eq!(norm, c.meta.normalization);
        // the folder's commit covers them: a damaged one is caught by its digest
        let back = Checkpoint::load(dir.path()).expect("load");
        assert!(
            back.meta.files.contains_key(torch::ACTOR_TENSORS) && back.meta.files.contains_key(torch::CRITIC_TENSORS)
        );
        // a critic file that does not fit the critic shapes is refused before anything is written
        let other = tempfile::tempdir().expect("tmp");
        let e = c.save_with(other.path(), &[(CRITIC_FILE, &[0u8; 8])]).expect_err("short critics").to_string();
        assert!(e.contains(CRITIC_FILE) && e.contains("damaged"), "{e}");
        assert!(!other.path().join(META_FILE).exists());
    }
}
