//! Sweep files (`sweeps/*.toml`): a grid — patients × training seeds × preferences × λ ×
//! label counts × negated fractions × label-noise levels, plus PID benchmarks at given
//! targets — checked as a whole before any work starts and expanded into trials in grid order.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sim_server::{Catalog, SimConfig};

use crate::labels::{LabelFaults, Preference};
use crate::learn::config::TuneCritics;
use crate::learn::{Lambda, Profile, TrainConfig};
use crate::sweep::trial::{Arm, PaintArm, Trial};

/// Layout version of sweep files.
pub const SWEEP_FORMAT_VERSION: u32 = 1;

/// What can be wrong with a sweep file; each message names the file and the fix.
#[derive(Debug, thiserror::Error)]
pub enum SweepFileError {
    /// The file cannot be read.
    #[error("reading sweep file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// Not TOML, or not the sweep layout (the TOML error names the key and line).
    #[error("{path}: {source}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The error.
        source: toml::de::Error,
    },
    /// Another layout version, or none (an older layout).
    #[error("{}", version_message(path, *found))]
    Version {
        /// The file.
        path: PathBuf,
        /// The `format_version` it has.
        found: Option<i64>,
    },
    /// A value the grid cannot run.
    #[error("{path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key.
        problem: String,
    },
}

fn version_message(path: &Path, found: Option<i64>) -> String {
    match found {
        Some(v) => format!(
            "{}: sweep layout version {v}; this build reads version {SWEEP_FORMAT_VERSION} (see sweeps/*.toml for the current layout)",
            path.display()
        ),
        None => format!(
            "{}: no format_version; an older sweep layout? Add `format_version = {SWEEP_FORMAT_VERSION}` and the [grid] table (see sweeps/*.toml)",
            path.display()
        ),
    }
}

/// The grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// Patients.
    pub patients: Vec<String>,
    /// Training seeds (data, labels, networks; the evaluation seed derives from each).
    pub seeds: Vec<u64>,
    /// Preferences (as `trainer label --preference` takes them); may be empty for a PID-only sweep.
    #[serde(default)]
    pub preferences: Vec<String>,
    /// λ values (each checked on reading: λ ≥ 0).
    #[serde(default)]
    pub lambdas: Vec<Lambda>,
    /// Label counts.
    #[serde(default = "default_label_counts")]
    pub label_counts: Vec<usize>,
    /// Negated-label fractions.
    #[serde(default = "zero")]
    pub negated: Vec<f64>,
    /// Label noise, in units of the labels' SD.
    #[serde(default = "zero")]
    pub noise: Vec<f64>,
    /// PID benchmark targets evaluated for every patient and seed.
    #[serde(default)]
    pub pid_targets: Vec<f64>,
}

fn default_label_counts() -> Vec<usize> {
    vec![10_000]
}

fn zero() -> Vec<f64> {
    vec![0.0]
}

/// A sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// [`SWEEP_FORMAT_VERSION`].
    pub format_version: u32,
    /// Name (used in reports).
    pub name: String,
    /// What the sweep reproduces.
    #[serde(default)]
    pub description: String,
    /// Demonstrator transitions per dataset.
    #[serde(default = "default_samples")]
    pub samples: u64,
    /// Evaluation episodes per trial.
    #[serde(default = "default_episodes")]
    pub episodes: u32,
    /// Days per evaluation episode.
    #[serde(default = "default_days")]
    pub days: u32,
    /// The grid.
    pub grid: Grid,
    /// Training config overriding the profile's (optional).
    #[serde(default)]
    pub train: Option<TrainConfig>,
    /// Where the tunings' critics start, over the profile's (or `[train]`'s) config:
    /// `prior` (SPEC), `fresh` or `fitted` (docs/decisions/0029-the-tunings-critics.md).
    /// π_priori and the reward models do not depend on it, so a sweep on the same cache
    /// reuses them.
    #[serde(default)]
    pub tune_critics: Option<TuneCritics>,
    /// The tuning's method: `slider` (the default: one λ-conditioned actor for the whole
    /// grid of λ, docs/decisions/0033-the-slider.md) or `paper` (SPEC §5's, one actor per λ with
    /// π_priori's critics, as every sweep before the slider ran).
    #[serde(default)]
    pub tuning: Option<TuningMethod>,
    /// Which critic slope the slider's actor follows, over the profile's (or `[train]`'s)
    /// config: `q1` (the default) or `agreement` (the twin critics' agreed slope,
    /// docs/decisions/0038-the-sliders-direction.md). π_priori and the reward models do
    /// not depend on it, so a sweep on the same cache reuses them.
    #[serde(default)]
    pub slider_step: Option<crate::learn::config::SliderStep>,
    /// When the slider's guard refuses more insulin than π_priori, over the profile's (or
    /// `[train]`'s) config: `predictive-low` (the default), `falling` (also on any fall) or
    /// `hold` (π_priori's dose while guarded, no cut; docs/decisions/0040-the-guard-on-a-fall.md). π_priori and the reward models do not
    /// depend on it, so a sweep on the same cache reuses them.
    #[serde(default)]
    pub slider_guard: Option<controller::slider::GuardRule>,
    /// The slider's high guard over the profile's (or `[train]`'s) config: a CGM in mg/dL
    /// (at or above it, now and 30 min ahead, no less insulin than π_priori) or `"off"`, as
    /// every slider sweep ran before it existed (docs/decisions/0044-the-high-guard.md).
    /// π_priori and the reward models do not depend on it, so a sweep on the same cache
    /// reuses them.
    #[serde(default)]
    pub slider_high_guard_mg_dl: Option<crate::learn::config::HighGuard>,
    /// How rewards reach the critics, over the profile's (or `[train]`'s) config: `none`
    /// (ours, the default) or `standardise` (the authors' `(r − mean)/sd`;
    /// docs/decisions/0030-the-rewards-offset.md). It changes π_priori too, so such a sweep
    /// trains its own priors.
    #[serde(default)]
    pub reward_norm: Option<crate::learn::td3bc::RewardNorm>,
    /// The simulation preset the `[sim]` table starts from (`spec`, the default, or
    /// `paper`: the demonstrator the paper's numbers came from).
    #[serde(default)]
    pub sim_preset: Option<String>,
    /// Simulation config of the data and the evaluation (the preset's, with this table's
    /// keys over it); the compression-lows case study sets `[sim.compression_lows]`.
    #[serde(default)]
    pub sim: SimConfig,
}

/// The sweep file's TOML with its `[sim]` table laid over its `sim_preset`'s (key by key,
/// tables merged), so a file can take the paper's demonstrator and still set, say, its
/// compression lows.
fn with_sim_preset(mut value: toml::Value) -> Result<toml::Value, String> {
    let Some(name) = value.get("sim_preset") else {
        return Ok(value);
    };
    let name = name.as_str().ok_or("sim_preset must be a string: \"spec\" or \"paper\"")?.to_owned();
    let preset = SimConfig::preset_toml(&name).map_err(|e| format!("sim_preset: {e}"))?;
    let mut sim: toml::Value = toml::from_str(preset).map_err(|e| format!("sim_preset '{name}': {e}"))?;
    match (sim.as_table_mut(), value.get("sim")) {
        (Some(base), Some(toml::Value::Table(over))) => sim_server::config::merge_toml(base, over.clone()),
        (_, Some(over)) => sim = over.clone(),
        (_, None) => {}
    }
    if let Some(table) = value.as_table_mut() {
        table.insert("sim".into(), sim);
    }
    Ok(value)
}

fn default_samples() -> u64 {
    100_000
}
fn default_episodes() -> u32 {
    5
}
fn default_days() -> u32 {
    10
}

/// The tuning's method a sweep file names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TuningMethod {
    /// One λ-conditioned actor per trial (the default).
    Slider,
    /// SPEC §5's tuning, one actor per λ.
    Paper,
}

impl SweepFile {
    /// Reads and checks a sweep file: every error comes before any work starts.
    pub fn load(path: &Path) -> Result<Self, SweepFileError> {
        let path_buf = || path.to_path_buf();
        let text = std::fs::read_to_string(path).map_err(|source| SweepFileError::Read { path: path_buf(), source })?;
        let value: toml::Value =
            toml::from_str(&text).map_err(|source| SweepFileError::Toml { path: path_buf(), source })?;
        match value.get("format_version").and_then(toml::Value::as_integer) {
            Some(v) if v == i64::from(SWEEP_FORMAT_VERSION) => {}
            found => return Err(SweepFileError::Version { path: path_buf(), found }),
        }
        let value = with_sim_preset(value).map_err(|problem| SweepFileError::Invalid { path: path_buf(), problem })?;
        let sweep: SweepFile = value.try_into().map_err(|source| SweepFileError::Toml { path: path_buf(), source })?;
        sweep.validate().map_err(|problem| SweepFileError::Invalid { path: path_buf(), problem })?;
        Ok(sweep)
    }

    /// Checks the grid (λ is checked as it is read); the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let g = &self.grid;
        let catalog = Catalog::embedded();
        for p in &g.patients {
            catalog.select(p).map_err(|e| format!("grid.patients: {e}"))?;
        }
        for p in &g.preferences {
            p.parse::<Preference>().map_err(|e| format!("grid.preferences: {e}"))?;
        }
        for &negated_fraction in &g.negated {
            for &noise_sd in &g.noise {
                LabelFaults { negated_fraction, noise_sd }
                    .validate()
                    .map_err(|e| format!("grid.negated / grid.noise: {e}"))?;
            }
        }
        if g.label_counts.contains(&0) {
            return Err("grid.label_counts: 0 labels cannot train a reward model".into());
        }
        for &t in &g.pid_targets {
            controller::policy::check_glucose_target(t).map_err(|e| format!("grid.pid_targets: {e}"))?;
        }
        if self.samples == 0 || self.episodes == 0 || self.days == 0 {
            return Err("samples, episodes and days must be at least 1".into());
        }
        if let Some(t) = &self.train {
            t.validate().map_err(|e| format!("[train]: {e}"))?;
        }
        self.sim.validate().map_err(|e| format!("[sim]: {e}"))?;
        let paper_tuning =
            self.tuning == Some(TuningMethod::Paper) || self.train.as_ref().is_some_and(|t| t.slider.is_none());
        for (set, key) in [
            (self.slider_step.is_some(), "slider_step"),
            (self.slider_guard.is_some(), "slider_guard"),
            (self.slider_high_guard_mg_dl.is_some(), "slider_high_guard_mg_dl"),
        ] {
            if set && paper_tuning {
                return Err(format!("{key} is a setting of the slider's tuning, and this file tunes the paper's way: drop {key} or the paper tuning"));
            }
        }
        let trials = self.expand(Path::new("."), Profile::Quick);
        if trials.is_empty() {
            return Err(
                "the grid is empty: it needs patients and seeds, and preferences with lambdas (PAINT trials) or pid_targets".into()
            );
        }
        // the slider as the file's slider_* settings leave it, checked as a config's is
        if let Some(slider) = trials.iter().find_map(|t| t.train.slider.as_ref()) {
            slider.validate().map_err(|e| format!("with the file's slider_* settings: {e}"))?;
        }
        Ok(())
    }

    /// The trials, in grid order (patient, seed, preference, label count, negated, noise, λ;
    /// then the PID benchmarks).
    pub fn expand(&self, sweep_dir: &Path, profile: Profile) -> Vec<Trial> {
        let g = &self.grid;
        let mut train = self.train.clone().unwrap_or_else(|| TrainConfig::for_profile(profile));
        if self.tuning == Some(TuningMethod::Paper) {
            train = train.paper_tuning();
        }
        if let Some(critics) = self.tune_critics {
            train.tune_critics = critics;
        }
        if let Some(slider) = train.slider.as_mut() {
            slider.step = self.slider_step.unwrap_or(slider.step);
            slider.guard = self.slider_guard.unwrap_or(slider.guard);
            slider.high_guard_mg_dl = self.slider_high_guard_mg_dl.unwrap_or(slider.high_guard_mg_dl);
        }
        if let Some(norm) = self.reward_norm {
            train.td3bc.reward_norm = norm;
        }
        let catalog = Catalog::embedded();
        let patients: Vec<String> = g
            .patients
            .iter()
            .flat_map(|p| {
                catalog.select(p).map(|v| v.iter().map(|q| q.name.clone()).collect::<Vec<_>>()).unwrap_or_default()
            })
            .collect::<Vec<String>>();
        let mut out = Vec::new();
        let trial = |patient: &str, seed: u64, arm: Arm| Trial {
            id: String::new(),
            index: 0,
            sweep: self.name.clone(),
            sweep_dir: sweep_dir.to_path_buf(),
            patient: patient.to_string(),
            seed,
            arm,
            samples: self.samples,
            episodes: self.episodes,
            days: self.days,
            train: train.clone(),
            sim: self.sim.clone(),
        };
        for patient in &patients {
            for &seed in &g.seeds {
                for pref in &g.preferences {
                    for &labels in &g.label_counts {
                        for &negated in &g.negated {
                            for &noise in &g.noise {
                                for &lambda in &g.lambdas {
                                    let arm = PaintArm {
                                        preference: pref.clone(),
                                        lambda,
                                        label_count: labels,
                                        negated,
                                        noise,
                                    };
                                    out.push(trial(patient, seed, Arm::Paint(arm)));
                                }
                            }
                        }
                    }
                }
                for &target in &g.pid_targets {
                    out.push(trial(patient, seed, Arm::Pid { target_mg_dl: target }));
                }
            }
        }
        for (i, t) in out.iter_mut().enumerate() {
            t.index = i;
            t.id = t.compute_id();
        }
        out
    }

    /// The trials of `--patients` and `--seeds`: where both name only what the file's grid
    /// already holds (the patients as the catalog selects them), the file's own trials with
    /// the others left out, so a trial keeps its index and id whatever the restriction and
    /// a sweep run seed by seed (or patient by patient) resumes as the whole grid, one
    /// folder shared by processes on disjoint restrictions; otherwise (patients or seeds
    /// the file does not list, `--patients all`) the grid with those lists put in.
    pub fn expand_restricted(
        &self,
        sweep_dir: &Path,
        profile: Profile,
        patients: Option<&[String]>,
        seeds: Option<&[u64]>,
    ) -> Result<Vec<Trial>, String> {
        let catalog = Catalog::embedded();
        let names = |list: &[String]| -> Result<Vec<String>, String> {
            let mut out = Vec::new();
            for p in list {
                out.extend(catalog.select(p).map_err(|e| format!("--patients: {e}"))?.iter().map(|q| q.name.clone()));
            }
            Ok(out)
        };
        let in_file = names(&self.grid.patients)?;
        let wanted = patients.map(names).transpose()?;
        let subset = wanted.as_ref().is_none_or(|w| w.iter().all(|p| in_file.contains(p)))
            && seeds.is_none_or(|s| s.iter().all(|x| self.grid.seeds.contains(x)));
        if subset {
            let mut trials = self.expand(sweep_dir, profile);
            trials.retain(|t| {
                wanted.as_ref().is_none_or(|w| w.contains(&t.patient)) && seeds.is_none_or(|s| s.contains(&t.seed))
            });
            return Ok(trials);
        }
        let mut other = self.clone();
        if let Some(p) = patients {
            other.grid.patients = p.to_vec();
        }
        if let Some(s) = seeds {
            other.grid.seeds = s.to_vec();
        }
        other.validate()?;
        Ok(other.expand(sweep_dir, profile))
    }
}
