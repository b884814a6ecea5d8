//! The reward model (SPEC §4): an MLP on (normalised state, normalised action) with three
//! hidden layers of 256 and a scalar output, trained with MSE and Adam (4e-5) on batches of
//! 128 drawn equally from the non-empty bins of 10 equal-width label bins; 10 % of the
//! labelled rows are held out and training stops when their MSE has not improved for
//! `patience` epochs (at most 500); the best held-out weights are kept. It then labels the
//! whole dataset (D′), its predictions clipped to the label range [−1, 1].
//!
//! Saved as a folder: `reward_model.json` (normalisation, action range, shapes, training
//! summary) and `reward_model.bin` (weights, the checkpoint layer format), the same weights
//! also as `reward_model.safetensors` (torch's layout, `controller::torch`).

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use controller::checkpoint::{layer_bytes, read_layers_verified, ActionRange, StateNormalization};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim_server::controller::N_FEATURES;

use crate::data::Transitions;
use crate::learn::inputs::ModelInputs;
use crate::learn::nets::{devices, matrix, seeded_init, values, Mlp};
use crate::learn::stratified::StratifiedSampler;

/// Metadata file of a reward-model folder.
pub const META_FILE: &str = "reward_model.json";
/// Weights file of a reward-model folder.
pub const WEIGHTS_FILE: &str = "reward_model.bin";
/// The same weights as safetensors in torch's layout (`controller::torch`).
pub const TENSORS_FILE: &str = "reward_model.safetensors";
/// Inputs: the state and the action.
pub const INPUTS: usize = N_FEATURES + 1;

/// Reward-model hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardModelConfig {
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Adam learning rate.
    pub lr: f64,
    /// Rows per batch.
    pub batch_size: usize,
    /// Equal-width label bins for stratified batches.
    pub bins: usize,
    /// Most epochs (one epoch = ⌈training rows / batch⌉ batches).
    pub max_epochs: usize,
    /// Stop after this many epochs without a better held-out MSE.
    pub patience: usize,
    /// Fraction of labelled rows held out.
    pub holdout_fraction: f64,
}

impl Default for RewardModelConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256],
            lr: 4e-5,
            batch_size: 128,
            bins: 10,
            max_epochs: 500,
            patience: 20,
            holdout_fraction: 0.1,
        }
    }
}

impl RewardModelConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_epochs == 0 || self.batch_size == 0 || self.bins == 0 || self.hidden.contains(&0) {
            return Err("reward_model.max_epochs, batch_size, bins and every hidden size must be at least 1".into());
        }
        if !(self.lr.is_finite() && self.lr > 0.0 && self.holdout_fraction > 0.0 && self.holdout_fraction < 1.0) {
            return Err("reward_model.lr must be > 0 and reward_model.holdout_fraction in (0, 1)".into());
        }
        Ok(())
    }
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardTraining {
    /// Labelled rows used for training.
    pub train_rows: usize,
    /// Held-out rows.
    pub holdout_rows: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its held-out MSE.
    pub best_holdout_mse: f64,
    /// Seconds.
    pub wall_s: f64,
}

/// `reward_model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardModelMeta {
    /// Patient.
    pub patient: String,
    /// State normalisation.
    pub normalization: StateNormalization,
    /// Action range.
    pub action: ActionRange,
    /// Layer shapes.
    pub layers: Vec<[usize; 2]>,
    /// Config.
    pub config: RewardModelConfig,
    /// Training summary.
    pub training: RewardTraining,
    /// Where the labels came from.
    pub labels: String,
    /// The transitions file it was trained on, as given (in a sweep's cache it names the
    /// data's cache entry, whose `dataset.json` says which demonstrator made it). Absent in
    /// models written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
    /// Length and digest of the weights file: this file commits the folder
    /// (`sim_server::commit`). Empty in folders written before digests were recorded.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub files: std::collections::BTreeMap<String, sim_server::commit::FileDigest>,
}

/// A trained reward model.
#[derive(Debug)]
pub struct RewardModel {
    /// Metadata.
    pub meta: RewardModelMeta,
    net: Mlp,
    dev: Device,
}

fn mse(net: &Mlp, x: &[f32], y: &[f32], dev: &Device) -> f64 {
    let p = predict_raw(net, x, dev);
    p.iter().zip(y).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>() / y.len().max(1) as f64
}

fn predict_raw(net: &Mlp, x: &[f32], dev: &Device) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len() / INPUTS);
    for chunk in x.chunks(8192 * INPUTS) {
        out.extend(values(net.forward(matrix(chunk.to_vec(), chunk.len() / INPUTS, INPUTS, dev))));
    }
    out
}

fn gather(x: &[f32], y: &[f32], rows: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let mut xs = Vec::with_capacity(rows.len() * INPUTS);
    for &r in rows {
        xs.extend_from_slice(&x[r * INPUTS..(r + 1) * INPUTS]);
    }
    (xs, rows.iter().map(|&r| y[r]).collect())
}

/// The labelled rows split, in a seeded order, into held-out and training rows.
struct LabelledSplit {
    train_rows: Vec<usize>,
    holdout_rows: Vec<usize>,
    /// The training rows' labels.
    train_y: Vec<f32>,
}

impl LabelledSplit {
    /// Checks the labels (finite, one per row, at least 10) and holds out
    /// `holdout_fraction` of them (at least one), shuffled with `rng`.
    fn new(rows: &[usize], labels: &[f32], holdout_fraction: f64, rng: &mut ChaCha8Rng) -> anyhow::Result<Self> {
        if rows.len() != labels.len() {
            bail!("{} labelled rows but {} labels", rows.len(), labels.len());
        }
        if let Some(v) = labels.iter().find(|v| !v.is_finite()) {
            bail!("label {v} is not a finite number");
        }
        let holdout = ((rows.len() as f64 * holdout_fraction).round() as usize).max(1);
        if rows.len() < holdout + 1 || rows.len() < 10 {
            bail!("{} labelled samples are too few to train and hold out {holdout}; label at least 10", rows.len());
        }
        let mut order: Vec<usize> = (0..rows.len()).collect();
        order.shuffle(rng);
        let (ho, tr) = order.split_at(holdout);
        Ok(Self {
            train_rows: tr.iter().map(|&i| rows[i]).collect(),
            holdout_rows: ho.iter().map(|&i| rows[i]).collect(),
            train_y: tr.iter().map(|&i| labels[i]).collect(),
        })
    }
}

impl RewardModel {
    /// Trains on the labelled `rows` of `t` with `labels` (same order).
    #[allow(clippy::too_many_arguments)]
    pub fn train(
        t: &Transitions,
        rows: &[usize],
        labels: &[f32],
        norm: &StateNormalization,
        action: ActionRange,
        config: &RewardModelConfig,
        seed: u64,
        labels_source: &str,
        on_epoch: &mut dyn FnMut(usize, f64, f64, f64),
    ) -> anyhow::Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7265_7761_7264); // "reward"
        let LabelledSplit { train_rows, holdout_rows, train_y } =
            LabelledSplit::new(rows, labels, config.holdout_fraction, &mut rng)?;
        let all_x = ModelInputs::of(t, norm, action).state_action_rows();
        let dense_y = {
            let mut y = vec![0.0f32; t.len()];
            for (&r, &v) in rows.iter().zip(labels) {
                y[r] = v;
            }
            y
        };
        let (hx, hy) = gather(&all_x, &dense_y, &holdout_rows);

        let (dev, ad) = devices();
        let mut sizes = vec![INPUTS];
        sizes.extend(&config.hidden);
        sizes.push(1);
        let mut net = seeded_init(seed, |ad| Mlp::new(&sizes, ad));
        let mut opt = AdamConfig::new().with_epsilon(1e-8).init();
        let sampler = StratifiedSampler::new(&train_y, config.bins);
        let per_epoch = train_rows.len().div_ceil(config.batch_size);
        let start = Instant::now();
        let mut best = (f64::INFINITY, 0usize, net.valid());
        let mut epochs = 0;
        for epoch in 1..=config.max_epochs {
            epochs = epoch;
            let mut loss_sum = 0.0;
            for _ in 0..per_epoch {
                let batch: Vec<usize> =
                    sampler.batch(config.batch_size, &mut rng).into_iter().map(|i| train_rows[i]).collect();
                let (bx, by) = gather(&all_x, &dense_y, &batch);
                let n = batch.len();
                let pred = net.forward(matrix(bx, n, INPUTS, &ad));
                let loss = (pred - matrix(by, n, 1, &ad)).powi_scalar(2).mean();
                loss_sum += f64::from(loss.clone().into_scalar::<f32>());
                let grads = GradientsParams::from_grads(loss.backward(), &net);
                net = opt.step(config.lr, net, grads);
            }
            let plain = net.valid();
            let holdout_mse = mse(&plain, &hx, &hy, &dev);
            on_epoch(epoch, loss_sum / per_epoch as f64, holdout_mse, start.elapsed().as_secs_f64());
            if holdout_mse < best.0 {
                best = (holdout_mse, epoch, plain);
            } else if epoch - best.1 >= config.patience {
                break;
            }
        }
        let (best_holdout_mse, best_epoch, net) = best;
        let meta = RewardModelMeta {
            patient: t.patient.clone(),
            normalization: norm.clone(),
            action,
            layers: net.to_dense().iter().map(|d| [d.inputs, d.outputs]).collect(),
            config: config.clone(),
            training: RewardTraining {
                train_rows: train_rows.len(),
                holdout_rows: holdout_rows.len(),
                epochs,
                best_epoch,
                best_holdout_mse,
                wall_s: start.elapsed().as_secs_f64(),
            },
            labels: labels_source.to_string(),
            data: Some(t.file.display().to_string()),
            files: Default::default(),
        };
        Ok(Self { meta, net, dev })
    }

    /// Updates (batches) per second of its training.
    pub fn updates_per_s(&self) -> f64 {
        let tr = &self.meta.training;
        (tr.epochs * tr.train_rows.div_ceil(self.meta.config.batch_size)) as f64 / tr.wall_s
    }

    /// The model's reward for every transition of `t`, clipped to [−1, 1].
    pub fn label_all(&self, t: &Transitions) -> anyhow::Result<Vec<f32>> {
        if t.patient != self.meta.patient {
            bail!(
                "the reward model was trained for patient {}, the dataset is {}'s; train one on this patient's labels",
                self.meta.patient,
                t.patient
            );
        }
        let x = ModelInputs::of(t, &self.meta.normalization, self.meta.action).state_action_rows();
        Ok(predict_raw(&self.net, &x, &self.dev).into_iter().map(|v| v.clamp(-1.0, 1.0)).collect())
    }

    /// The model's slope in the dose, ∂r̂/∂a per normalised action unit, at every
    /// transition's recorded dose (central difference of ±`step` units, unclipped): what
    /// the critics learn as the immediate reward's dependence on the dose.
    pub fn dose_slopes(&self, t: &Transitions, step: f32) -> Vec<f32> {
        let inputs = ModelInputs::of(t, &self.meta.normalization, self.meta.action);
        let at = |shift: f32| {
            let mut x = inputs.state_action_rows();
            for a in x.iter_mut().skip(N_FEATURES).step_by(INPUTS) {
                *a += shift;
            }
            predict_raw(&self.net, &x, &self.dev)
        };
        let (up, down) = (at(step), at(-step));
        up.iter().zip(&down).map(|(u, d)| (u - d) / (2.0 * step)).collect()
    }

    /// Whether the model was trained on another dataset than `t`: its state statistics (fitted
    /// on its training data) against `t`'s, which for one dataset are the same numbers. A
    /// reward model of another dataset (another demonstrator, seed or stretch of records) labels
    /// states it has not seen; the message names the data it was trained on (where recorded),
    /// the first statistic that differs, and the fix.
    pub fn other_data(&self, t: &Transitions) -> Option<String> {
        let diff = crate::learn::inputs::fitted_elsewhere(&self.meta.normalization, t)?;
        let from = self.meta.data.as_ref().map(|d| format!("trained on {d}; ")).unwrap_or_default();
        Some(format!(
            "the reward model was trained on another dataset than this one ({from}state {diff}): its labels here extrapolate; train one on this dataset's labels (`trainer label` and `trainer train-reward` with this --data)"
        ))
    }

    /// Writes the folder.
    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        let dense = self.net.to_dense();
        let weights = layer_bytes(&dense);
        let tensors = controller::torch::to_safetensors(&[("", &dense)], &self.tensor_about())
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join(TENSORS_FILE).display()))?;
        let mut meta = self.meta.clone();
        let files: [(&str, &[u8]); 2] = [(WEIGHTS_FILE, &weights), (TENSORS_FILE, &tensors)];
        sim_server::commit::save_folder(dir, &files, META_FILE, |digests| {
            meta.files = digests;
            serde_json::to_vec_pretty(&meta).map_err(|e| e.to_string())
        })?;
        Ok(())
    }

    /// What `reward_model.safetensors` holds (its `__metadata__`).
    fn tensor_about(&self) -> std::collections::BTreeMap<String, String> {
        let m = &self.meta;
        std::collections::BTreeMap::from([
            ("format".into(), format!("paint-rs reward model, {META_FILE} is the description")),
            ("network".into(), "reward_model".into()),
            ("layout".into(), "torch.nn.Sequential(Linear, ReLU, …, Linear), no output activation".into()),
            (
                "input".into(),
                format!("the {N_FEATURES} state features, each (x − mean) / std (where std is 0: x − mean), then the action normalised to −1…1 over `action`"),
            ),
            ("output".into(), "the predicted label; the dataset's rewards are it clipped to [−1, 1]".into()),
            ("patient".into(), m.patient.clone()),
            ("labels".into(), m.labels.clone()),
            ("normalization".into(), controller::torch::json_text(&m.normalization)),
            ("action".into(), controller::torch::json_text(&m.action)),
        ])
    }

    /// Reads a folder written by [`RewardModel::save`].
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(META_FILE);
        if !path.is_file() {
            bail!(
                "{} is not a reward-model folder: {META_FILE} is missing (train one with `trainer train-reward`)",
                dir.display()
            );
        }
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
        let meta: RewardModelMeta =
            serde_json::from_str(&text).with_context(|| format!("{} is not a valid reward model", path.display()))?;
        if meta.layers.first().map(|l| l[0]) != Some(INPUTS) || meta.normalization.mean.len() != N_FEATURES {
            bail!(
                "{}: the model takes another state layout than this build's {N_FEATURES} features; retrain it",
                path.display()
            );
        }
        let dense = read_layers_verified(&dir.join(WEIGHTS_FILE), &meta.layers, meta.files.get(WEIGHTS_FILE))?;
        let (dev, _) = devices();
        let net = Mlp::from_dense(&dense, &dev);
        Ok(Self { meta, net, dev })
    }
}
