//! The training configuration of one pipeline: the epoch budget (`quick` or the paper's),
//! TD3+BC's and the reward model's hyperparameters, and the safety slider λ with its rule.
//! Written into every checkpoint; read from `--config FILE.toml` or a sweep's `[train]`.

use std::path::Path;
use std::str::FromStr;

use controller::slider::GuardRule;
use serde::{Deserialize, Serialize};

use crate::learn::reward_model::RewardModelConfig;
use crate::learn::td3bc::Td3BcConfig;

/// Epoch budgets: `paper` is the paper's (300 π_priori, 150 tuning, ≤ 500 reward model);
/// `quick` (80 π_priori epochs, chosen from the measured curve in `docs/prior-curve/`; 40
/// tuning, the fewest that move the target-180 policy the labels' way,
/// `results/tuning-epochs/`; ≤ 60 reward model) finishes the whole pipeline in minutes on
/// 2 cores; `medium` (quick's epochs with the paper's reward model) is the sweeps' smaller
/// profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Reduced epochs: the README's pipeline in minutes.
    Quick,
    /// Quick's epochs with the paper's reward model: sweeps at a quarter of the paper's cost.
    Medium,
    /// The paper's epochs.
    Paper,
}

/// The resolved training configuration of one pipeline (written into every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Profile the epochs came from.
    pub profile: Profile,
    /// TD3+BC hyperparameters.
    pub td3bc: Td3BcConfig,
    /// π_priori epochs over the dataset.
    pub prior_epochs: usize,
    /// Tuning epochs over the dataset.
    pub tune_epochs: usize,
    /// Reward model.
    pub reward_model: RewardModelConfig,
    /// Where the paper's tuning's critics start (written only when not SPEC's, so a default
    /// configuration reads, and hashes, as before; the slider has its own, `slider.critics`).
    #[serde(skip_serializing_if = "TuneCritics::is_prior")]
    pub tune_critics: TuneCritics,
    /// The slider's tuning (docs/decisions/0033-the-slider.md), every profile's default: one actor
    /// conditioned on λ, departing from π_priori by at most `radius_per_lambda`·λ, its Q
    /// term divided by mean |∂Q/∂a|, its critics evaluating π_priori. Absent (a config file
    /// without `[slider]`, a sweep with `tuning = "paper"`): the paper's tuning, one actor
    /// per λ under SPEC §5's loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slider: Option<SliderTuning>,
    /// What the paper's tuning divides its actor's Q term by (SPEC's `mean-abs-q` is not
    /// written, so its configs hash as before). The slider always divides by the slope.
    #[serde(default, skip_serializing_if = "Normaliser::is_mean_abs_q")]
    pub tune_normaliser: Normaliser,
}

/// What the actor's Q term is divided by (detached, over the batch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Normaliser {
    /// mean |Q₁(s, π(s))|: SPEC §5 and the paper; the critic's value offset sets λ's pull.
    #[default]
    MeanAbsQ,
    /// mean |∂Q₁/∂a| at (s, π(s)): offset- and scale-free, λ reads as a departure in
    /// normalised action units (the two terms balance at π − anchor = λ/2 where the
    /// slope is average).
    Slope,
}

impl Normaliser {
    fn is_mean_abs_q(&self) -> bool {
        *self == Self::MeanAbsQ
    }
}

/// The slider's settings (`controller::slider::SliderSpec` without the safe range, which
/// is found in closed loop after the tuning).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SliderTuning {
    /// The largest departure from π_priori at any state per unit λ, normalised action
    /// units (1 unit = half the action range): 0.1, so λ = 5, the paper's largest, bounds
    /// the departure at 0.5 units and moves the policy by about 0.25 units where the
    /// critic's slope is average — the departures at which the measured critic starts
    /// reached target 100 (docs/decisions/0029-the-tunings-critics.md, λ·push/2 ≈ 0.12–0.2).
    pub radius_per_lambda: f64,
    /// The largest λ tuned (drawn uniformly over (0, this] per batch row): the paper's grid's 5.
    pub lambda_max: f64,
    /// Below this CGM (mg/dL), now or extrapolated 30 min ahead, no more insulin than
    /// π_priori (predictive low-glucose suspend's rule).
    pub low_guard_mg_dl: f64,
    /// When the guard holds and what it does: `predictive-low` (the default: no more insulin
    /// than π_priori while low or heading low), `falling` (also on any fall) or `hold`
    /// (π_priori's dose while low or heading low, no cut either;
    /// docs/decisions/0040-the-guard-on-a-fall.md). Left out of the serialised config at its
    /// default (trial ids unchanged).
    #[serde(skip_serializing_if = "GuardRule::is_predictive_low")]
    pub guard: GuardRule,
    /// At or above this CGM (mg/dL), now and extrapolated 30 min ahead, no less insulin than
    /// π_priori (the high guard, docs/decisions/0044-the-high-guard.md): a number (250 where
    /// it was measured) or `"off"`, the profiles' default (the guard did not pass its
    /// cohort rule). Left out when off, so configs and trials read and hash as before it.
    #[serde(default = "HighGuard::off", skip_serializing_if = "HighGuard::is_off")]
    pub high_guard_mg_dl: HighGuard,
    /// Where its critics start before they learn π_priori's value on the labels: `fitted`
    /// (the default: regressed onto the labels' return first, so they start on the labels'
    /// value), `prior` (π_priori's Magni critics) or `fresh`. The paper's tuning reads
    /// `tune_critics` instead.
    pub critics: TuneCritics,
    /// Whose value the critics learn: `slider` (the slider's own at each row's λ; they read
    /// λ) or `prior` (π_priori's: one bounded step of improvement on it).
    pub critic_policy: CriticPolicy,
    /// Tune for this one λ only (every batch row at it) instead of the whole range: a
    /// separately tuned member, the benchmark the conditioned actor is measured against.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fixed_lambda: Option<f64>,
    /// How far the actor moves where the critic's slope is the batch's average, as a
    /// fraction of the radius ρ(λ): the actor's loss per row over ρ² is
    /// t² − 2·push·t·(∂Q₁/∂a)/mean|∂Q₁/∂a|, minimised at t = push·slope/mean slope.
    /// Left out of the serialised config at its default, so that rows written before it
    /// existed keep their trial ids.
    #[serde(skip_serializing_if = "is_default_push")]
    pub push: f64,
    /// Which slope the actor follows: `q1` (Q₁'s, TD3's actor critic; the default) or
    /// `agreement` (the twin critics' mean slope, weighted per state by how far the two
    /// agree: 2·g₁·g₂/(g₁² + g₂²) where they share a sign, 0 where they do not, so that the
    /// actor stays at π_priori where its critics do not know which way the dose helps).
    /// Left out of the serialised config at its default (trial ids unchanged).
    #[serde(skip_serializing_if = "is_default_step")]
    pub step: SliderStep,
}

/// The slider's high guard in a config or sweep file: a CGM threshold (mg/dL) or `"off"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum HighGuard {
    /// At or above this CGM, now and 30 min ahead, no less insulin than π_priori.
    At(f64),
    /// No high guard (every slider before it existed).
    Off(Off),
}

/// The word `"off"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Off {
    /// `"off"`.
    Off,
}

impl HighGuard {
    /// No high guard.
    pub fn off() -> Self {
        Self::Off(Off::Off)
    }

    /// Whether there is none.
    pub fn is_off(&self) -> bool {
        matches!(self, Self::Off(_))
    }

    /// The threshold, if any (the checkpoint's `slider.high_guard_mg_dl`).
    pub fn mg_dl(&self) -> Option<f64> {
        match self {
            Self::At(h) => Some(*h),
            Self::Off(_) => None,
        }
    }
}

/// Which critic slope the slider's actor follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SliderStep {
    /// Q₁'s slope.
    #[default]
    Q1,
    /// The twin critics' mean slope, weighted by their agreement.
    Agreement,
}

fn is_default_step(step: &SliderStep) -> bool {
    *step == SliderStep::Q1
}

/// Whose value the slider's critics learn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CriticPolicy {
    /// The slider at each row's λ (the critics read λ).
    #[default]
    Slider,
    /// π_priori.
    Prior,
}

const DEFAULT_PUSH: f64 = 0.5;

fn is_default_push(push: &f64) -> bool {
    *push == DEFAULT_PUSH
}

impl Default for SliderTuning {
    fn default() -> Self {
        Self {
            radius_per_lambda: 0.1,
            lambda_max: 5.0,
            low_guard_mg_dl: 100.0,
            guard: GuardRule::PredictiveLow,
            high_guard_mg_dl: HighGuard::off(),
            critics: TuneCritics::Fitted,
            critic_policy: CriticPolicy::Slider,
            fixed_lambda: None,
            push: DEFAULT_PUSH,
            step: SliderStep::Q1,
        }
    }
}

impl SliderTuning {
    /// The checkpoint's slider for an actor tuned with these settings, π_priori's layer
    /// shapes `prior_layers`, not yet checked in closed loop.
    pub fn spec(&self, prior_layers: Vec<[usize; 2]>) -> controller::slider::SliderSpec {
        controller::slider::SliderSpec {
            radius_per_lambda: self.radius_per_lambda,
            lambda_max: self.lambda_max,
            low_guard_mg_dl: self.low_guard_mg_dl,
            guard: self.guard,
            high_guard_mg_dl: self.high_guard_mg_dl.mg_dl(),
            safe_lambda_max: None,
            prior_layers,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), String> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if let Some(l) = self.fixed_lambda {
            if !(l.is_finite() && l > 0.0 && l <= self.lambda_max) {
                return Err(format!("[slider]: fixed_lambda = {l} must be in (0, lambda_max = {}]", self.lambda_max));
            }
        }
        if !(positive(self.push) && self.push <= 1.0) {
            return Err(format!("[slider]: push = {} must be in (0, 1] (a fraction of the radius)", self.push));
        }
        if !(positive(self.radius_per_lambda) && positive(self.lambda_max) && positive(self.low_guard_mg_dl)) {
            return Err(format!(
                "[slider]: radius_per_lambda ({}), lambda_max ({}) and low_guard_mg_dl ({}) must be numbers > 0",
                self.radius_per_lambda, self.lambda_max, self.low_guard_mg_dl
            ));
        }
        if let Some(h) = self.high_guard_mg_dl.mg_dl() {
            if !(h.is_finite() && h > self.low_guard_mg_dl) {
                return Err(format!(
                    "[slider]: high_guard_mg_dl = {h} must be a number above the low guard (low_guard_mg_dl = {})",
                    self.low_guard_mg_dl
                ));
            }
        }
        Ok(())
    }
}

/// Where PAINT's tuning starts its critics. SPEC §5: from π_priori's, which learnt the
/// Magni reward's value and re-learn the labels' (docs/decisions/0029-the-tunings-critics.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TuneCritics {
    /// π_priori's critics (SPEC).
    #[default]
    Prior,
    /// Freshly initialised critics (seeded by the tuning seed): nothing of the Magni value
    /// to unlearn; the actor still starts from π_priori and is anchored to it.
    Fresh,
    /// π_priori's critics first regressed onto the labels' Monte Carlo return of the
    /// data's own actions ([`FIT_EPOCHS`] epochs, no bootstrap), so the tuning starts from
    /// critics on the labels' value instead of unlearning the Magni value by TD.
    Fitted,
}

/// Epochs of the `fitted` critics' regression onto the labels' Monte Carlo return.
pub const FIT_EPOCHS: usize = 10;

impl TuneCritics {
    fn is_prior(&self) -> bool {
        *self == Self::Prior
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self::for_profile(Profile::Quick)
    }
}

impl TrainConfig {
    /// The configuration of a profile.
    pub fn for_profile(profile: Profile) -> Self {
        let (prior_epochs, tune_epochs, max_epochs, patience) = match profile {
            Profile::Quick => (80, 40, 60, 10),
            Profile::Medium => (80, 40, 500, 20),
            Profile::Paper => (300, 150, 500, 20),
        };
        Self {
            profile,
            td3bc: Td3BcConfig::default(),
            prior_epochs,
            tune_epochs,
            reward_model: RewardModelConfig { max_epochs, patience, ..RewardModelConfig::default() },
            tune_critics: TuneCritics::Prior,
            slider: Some(SliderTuning::default()),
            tune_normaliser: Normaliser::MeanAbsQ,
        }
    }

    /// This configuration with the paper's tuning (SPEC §5: one actor per λ, −λ·Q/mean|Q|,
    /// π_priori's critics), as the sweeps of the paper's method run it.
    pub fn paper_tuning(mut self) -> Self {
        self.slider = None;
        self
    }

    /// `profile`'s configuration, or the file's (TOML) when one is given, checked. A file
    /// names what it changes: every value it leaves out is its `profile`'s (else
    /// `profile`'s), except the slider, which a file turns on by its `[slider]` table
    /// (without one it runs the paper's tuning).
    pub fn resolve(profile: Profile, file: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = file else { return Ok(Self::for_profile(profile)) };
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
        let config = Self::from_toml(profile, &text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        config.validate().map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(config)
    }

    /// A config file's text over its profile's values (see `resolve`).
    fn from_toml(profile: Profile, text: &str) -> Result<Self, String> {
        let file: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let profile = match file.get("profile") {
            Some(v) => v.clone().try_into::<Profile>().map_err(|e| format!("profile: {e}"))?,
            None => profile,
        };
        let mut merged = toml::Table::try_from(Self::for_profile(profile).paper_tuning()).map_err(|e| e.to_string())?;
        sim_server::config::merge_toml(&mut merged, file);
        merged.try_into::<Self>().map_err(|e| e.to_string())
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<(), String> {
        self.td3bc.validate()?;
        if let Some(slider) = &self.slider {
            slider.validate()?;
        }
        self.reward_model.validate()
    }
}

/// The safety slider λ ≥ 0 of PAINT's tuning (0 gives π_priori back): the weight of the
/// actor's Q term against staying near π_priori. The rule lives here: a `Lambda` is always
/// a finite number ≥ 0, whether it came from the command line, a sweep file or a trial.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct Lambda(f64);

impl Lambda {
    /// λ = 0: π_priori itself.
    pub const ZERO: Lambda = Lambda(0.0);

    /// A checked λ.
    pub fn new(value: f64) -> Result<Self, String> {
        if value.is_finite() && value >= 0.0 {
            Ok(Self(value))
        } else {
            Err(format!("λ = {value}: λ must be a number >= 0 (0 gives π_priori back)"))
        }
    }

    /// The value.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for Lambda {
    type Error = String;
    fn try_from(value: f64) -> Result<Self, String> {
        Self::new(value)
    }
}

impl From<Lambda> for f64 {
    fn from(l: Lambda) -> f64 {
        l.0
    }
}

impl FromStr for Lambda {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let v: f64 = s.trim().parse().map_err(|_| format!("λ '{s}' is not a number"))?;
        Self::new(v)
    }
}

impl std::fmt::Display for Lambda {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambda_is_checked_wherever_it_comes_from() {
        assert_eq!("2.5".parse::<Lambda>().map(Lambda::get), Ok(2.5));
        for bad in ["-1", "NaN", "inf", "x"] {
            let e = bad.parse::<Lambda>().expect_err(bad);
            assert!(e.contains("λ"), "{e}");
        }
        assert!(Lambda::new(-0.5).expect_err("negative").contains("λ must be a number >= 0"));
        let l: Vec<Lambda> = serde_json::from_str("[0, 1, 2.5]").expect("json");
        assert_eq!(serde_json::to_string(&l).expect("json"), "[0.0,1.0,2.5]");
        assert!(serde_json::from_str::<Lambda>("-2").is_err());
        assert_eq!(Lambda::new(2.5).expect("λ").to_string(), "2.5");
        assert_eq!(Lambda::ZERO.to_string(), "0");
    }

    #[test]
    fn medium_is_quick_with_the_papers_reward_model() {
        let (quick, medium, paper) = (
            TrainConfig::for_profile(Profile::Quick),
            TrainConfig::for_profile(Profile::Medium),
            TrainConfig::for_profile(Profile::Paper),
        );
        assert_eq!((medium.prior_epochs, medium.tune_epochs), (quick.prior_epochs, quick.tune_epochs));
        assert_eq!(medium.reward_model, paper.reward_model);
        assert_ne!(medium.reward_model, quick.reward_model);
        // a checkpoint names its profile and reads back; the CLI takes the name
        let text = toml::to_string(&medium).expect("toml");
        assert!(text.contains("profile = \"medium\""), "{text}");
        assert_eq!(toml::from_str::<TrainConfig>(&text).expect("toml"), medium);
        assert_eq!(<Profile as clap::ValueEnum>::from_str("medium", false), Ok(Profile::Medium));
    }

    #[test]
    fn a_config_file_changes_only_what_it_names_over_its_profile() {
        let paper = TrainConfig::for_profile(Profile::Paper);
        let c = TrainConfig::from_toml(Profile::Quick, "profile = \"paper\"\n[slider]\npush = 1.0\n").expect("toml");
        assert_eq!((c.prior_epochs, c.tune_epochs, &c.reward_model), (300, 150, &paper.reward_model));
        assert_eq!(c.slider.as_ref().map(|s| s.push), Some(1.0));
        assert_eq!(c.slider.as_ref().map(|s| s.radius_per_lambda), Some(0.1));
        assert_eq!(c.slider.as_ref().map(|s| s.high_guard_mg_dl), Some(HighGuard::off()), "the profile's");
        let at = TrainConfig::from_toml(Profile::Quick, "[slider]\nhigh_guard_mg_dl = 250\n").expect("toml");
        let at = at.slider.expect("a slider");
        assert_eq!((at.high_guard_mg_dl.mg_dl(), at.push), (Some(250.0), 0.5), "the rest the profile's");
        let off = TrainConfig::from_toml(Profile::Quick, "[slider]\nhigh_guard_mg_dl = \"off\"\n").expect("toml");
        assert_eq!(off.slider.as_ref().map(|s| s.high_guard_mg_dl), Some(HighGuard::off()));
        // off is not written: configs and trials from before the high guard read and hash as before
        let plain = serde_json::to_value(SliderTuning::default()).expect("json");
        assert!(plain.get("high_guard_mg_dl").is_none(), "{plain}");
        let with = serde_json::to_value(&at).expect("json");
        assert_eq!(serde_json::from_value::<SliderTuning>(with).expect("json"), at);
        // no profile in the file: the command line's; no [slider]: the paper's tuning
        let c = TrainConfig::from_toml(Profile::Medium, "tune_epochs = 7\n").expect("toml");
        assert_eq!((c.profile, c.prior_epochs, c.tune_epochs, c.slider.is_none()), (Profile::Medium, 80, 7, true));
        assert_eq!(c.reward_model, paper.reward_model);
        for bad in ["tune_epoch = 7\n", "profile = \"fast\"\n", "[slider]\nradius = 1\n"] {
            assert!(TrainConfig::from_toml(Profile::Quick, bad).is_err(), "{bad}");
        }
        let e = TrainConfig::from_toml(Profile::Quick, "[slider]\npush = 2.0\n").expect("toml").validate();
        assert!(e.expect_err("push 2").contains("push"));
    }

    #[test]
    fn standardised_rewards_have_mean_zero_and_sd_one_and_the_default_is_not_written() {
        use crate::learn::td3bc::RewardNorm;
        let r = [-12.0f32, -3.0, -7.5, -40.0, -1.0];
        assert_eq!(RewardNorm::None.apply(&r), r.to_vec());
        let z = RewardNorm::Standardise.apply(&r);
        let mean = z.iter().map(|&v| f64::from(v)).sum::<f64>() / 5.0;
        let sd = (z.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / 5.0).sqrt();
        assert!(mean.abs() < 1e-6 && (sd - 1.0).abs() < 1e-6, "mean {mean}, sd {sd}");
        // the order is kept: the worst reward stays the worst
        assert_eq!(z.iter().copied().fold(f32::INFINITY, f32::min), z[3]);
        // a constant reward centres to zeros (no division by a zero SD)
        assert_eq!(RewardNorm::Standardise.apply(&[0.5; 3]), vec![0.0; 3]);
        // SPEC's default is left out of the JSON (cache keys and checkpoints stay); the other is
        // written and read back from a config file
        let default = TrainConfig::default();
        assert!(!serde_json::to_string(&default).expect("json").contains("reward_norm"));
        let text = "[td3bc]\nreward_norm = \"standardise\"\n";
        let c: TrainConfig = toml::from_str(text).expect("toml");
        assert_eq!(c.td3bc.reward_norm, RewardNorm::Standardise);
        assert!(serde_json::to_string(&c).expect("json").contains("\"reward_norm\":\"standardise\""));
        assert!(toml::from_str::<TrainConfig>("[td3bc]\nreward_norm = \"centre\"\n").is_err());
    }
}
