//! Simulation configuration: one struct per section, serde + `Default`, every field with
//! its unit and source. `generate`, `bench` and `serve` (as the run config's `[sim]`) read it from TOML; every
//! run writes the resolved config beside its outputs.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::patient::Integrator;

/// Minutes in one control step (SPEC §1: 3 model minutes with the action held).
pub const STEP_MINUTES: u32 = 3;
/// Control steps in a day.
pub const STEPS_PER_DAY: u32 = 1440 / STEP_MINUTES;

/// The whole simulation configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Episode length and termination.
    pub episode: EpisodeConfig,
    /// Patient model.
    pub model: ModelConfig,
    /// Meal scenario.
    pub scenario: ScenarioConfig,
    /// CGM sensor.
    pub sensor: SensorConfig,
    /// Insulin pump.
    pub pump: PumpConfig,
    /// The patient's meal bolus calculator.
    pub bolus: BolusConfig,
    /// Compression-low sensor artefacts.
    pub compression_lows: CompressionLowConfig,
    /// The PID demonstrator.
    pub demonstrator: DemonstratorConfig,
    /// State features.
    pub features: FeatureConfig,
}

/// Episode length and termination (SPEC §1–2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpisodeConfig {
    /// Episode length, days (SPEC §2: continuous 10-day episodes, 4,800 steps).
    pub days: u32,
    /// True BG below this ends the episode, mg/dL (SPEC §1: 10).
    pub termination_low_mg_dl: f64,
    /// True BG above this ends the episode, mg/dL (SPEC §1: 1000, not simglucose's 600).
    pub termination_high_mg_dl: f64,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self { days: 10, termination_low_mg_dl: 10.0, termination_high_mg_dl: 1000.0 }
    }
}

impl EpisodeConfig {
    /// Control steps per episode.
    pub fn steps(&self) -> u32 {
        self.days * STEPS_PER_DAY
    }
}

/// Patient model settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// ODE integrator (`exact` = simglucose's DOPRI5; the only one so far).
    pub integrator: Integrator,
    /// Folder with the simglucose parameter tables; `None` = the copies compiled in.
    pub params_dir: Option<PathBuf>,
}

/// Which meal scenario drives the patient.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ScenarioKind {
    /// SPEC §1: the authors' random daily scenario (six slots, regenerated each midnight).
    #[default]
    PaintRandom,
    /// simglucose's own `RandomScenario` table (PORTING.md §9), drawn from our streams.
    SimglucoseRandom,
    /// Meals read from `scenario.file`.
    Scripted,
    /// Each day's meals one of the recorded days in `scenario.file` (`day,minute,carbs_g`, as
    /// `trainer twin` writes a person's), drawn with replacement from the scenario stream.
    RecordedDays,
    /// No meals.
    None,
}

/// Meal scenario settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Scenario kind.
    pub kind: ScenarioKind,
    /// For `scripted`: CSV with columns `minute,carbs_g` (minutes from the episode start);
    /// for `recorded-days`: CSV with columns `day,minute,carbs_g` (minutes of the day).
    pub file: Option<PathBuf>,
    /// For `scripted`: read `minute` as minute of the day and repeat the meals every day.
    pub repeat_daily: bool,
}

/// CGM sensor settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Sensor name in `sensor_params.csv` (SPEC §1: Dexcom, 3-minute samples).
    pub name: String,
    /// Whether readings carry the Johnson SU noise (off = the CGM equals Gsub, clipped).
    pub noise: bool,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self { name: "Dexcom".into(), noise: true }
    }
}

/// Pump settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PumpConfig {
    /// Pump name in `pump_params.csv` (SPEC §1: Insulet).
    pub name: String,
    /// Whether the pump rounds its rates to its increments (SPEC §1: yes); off, it delivers
    /// what is asked within its limits, as simglucose's scripted inputs to the patient do.
    /// Left out of the serialised config when on (earlier configs and trial ids unchanged).
    #[serde(skip_serializing_if = "is_true")]
    pub quantise: bool,
}

impl Default for PumpConfig {
    fn default() -> Self {
        Self { name: "Insulet".into(), quantise: true }
    }
}

/// The patient's bolus calculator (SPEC §1, paper appendix).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BolusConfig {
    /// Whether the patient boluses for meals.
    pub enabled: bool,
    /// Correction target, mg/dL (SPEC §1: 144).
    pub target_mg_dl: f64,
    /// The PID benchmark's target replaces `target_mg_dl` while a PID with a target is
    /// evaluated (the authors' code had one target for both); off by default.
    pub target_follows_pid: bool,
    /// Half-width of the uniform carb-estimate error, as a fraction (SPEC §1: 0.1 = ±10 %).
    pub carb_estimate_error: f64,
    /// The correction term applies only if no carbs were announced in this many minutes
    /// before the meal (SPEC §1: 3 h).
    pub correction_lockout_min: u32,
    /// Where CR and CF come from (SPEC §1: `Quest.csv`).
    pub ratios: BolusRatios,
    /// Fraction of the carb part ĉ/CR delivered (SPEC §1: 1; the authors' code: 1/3).
    pub carb_fraction: f64,
    /// When the bolus is given (SPEC §1: in the meal's minute).
    pub timing: BolusTiming,
    /// Whether the calculator adds the correction term (CGM − target)/CF (SPEC §1: yes);
    /// off, it gives the carb part alone, as simglucose's scripted inputs do. Left out of
    /// the serialised config when on, so earlier configs and trial ids are unchanged.
    #[serde(skip_serializing_if = "is_true")]
    pub correction: bool,
}

fn is_true(v: &bool) -> bool {
    *v
}

/// Where the bolus calculator's carb ratio and correction factor come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BolusRatios {
    /// `Quest.csv`'s CR and CF columns (SPEC §1).
    Quest,
    /// The 500 and 1800 rules on `Quest.csv`'s TDI: CR = 500/TDI g/U, CF = 1800/TDI
    /// mg/dL/U (the authors' `utils/parameters.py`).
    Tdi,
}

/// When the meal bolus is delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BolusTiming {
    /// All of it in the minute the meal is announced (SPEC §1).
    MealMinute,
    /// Spread evenly over the control step after the meal's, computed from the CGM at
    /// that step's start (the authors' code: the step's mean carbs read from the
    /// simulator's info after the step).
    NextStep,
}

impl Default for BolusConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            target_mg_dl: 144.0,
            target_follows_pid: false,
            carb_estimate_error: 0.1,
            correction_lockout_min: 180,
            ratios: BolusRatios::Quest,
            carb_fraction: 1.0,
            timing: BolusTiming::MealMinute,
            correction: true,
        }
    }
}

/// Compression lows (SPEC §1, case study 2): a drop subtracted from the CGM reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompressionLowConfig {
    /// Probability per night-time step that an event starts (SPEC §1: 0 by default).
    pub probability_per_step: f64,
    /// Multiplier of that probability outside the night window (events are mostly
    /// nocturnal: lying on the sensor).
    pub day_probability_factor: f64,
    /// Night window start, hour of day.
    pub night_start_hour: f64,
    /// Night window end, hour of day.
    pub night_end_hour: f64,
    /// Smallest drop, mg/dL.
    pub min_drop_mg_dl: f64,
    /// Largest drop, mg/dL (SPEC §1: up to 30).
    pub max_drop_mg_dl: f64,
    /// Shortest event, steps (SPEC §1: 1).
    pub min_steps: u32,
    /// Longest event, steps (SPEC §1: 9).
    pub max_steps: u32,
}

impl Default for CompressionLowConfig {
    fn default() -> Self {
        Self {
            probability_per_step: 0.0,
            day_probability_factor: 0.1,
            night_start_hour: 23.0,
            night_end_hour: 7.0,
            min_drop_mg_dl: 10.0,
            max_drop_mg_dl: 30.0,
            min_steps: 1,
            max_steps: 9,
        }
    }
}

/// The names [`SimConfig::preset`] knows.
pub const PRESETS: [&str; 2] = ["spec", "paper"];

/// The PID demonstrator (SPEC §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemonstratorConfig {
    /// PID target, mg/dL (SPEC §2: 144; the PID benchmark moves it over 100–200).
    pub target_mg_dl: f64,
    /// SD of the per-episode multiplicative gain noise (SPEC §2: 0.1).
    pub gain_noise_sd: f64,
    /// Ornstein–Uhlenbeck mean reversion per step (SPEC §2: 0.15).
    pub ou_theta: f64,
    /// Ornstein–Uhlenbeck noise per step, in units of the basal rate (SPEC §2: 0.2).
    pub ou_sigma: f64,
    /// How the OU process is stepped (SPEC §2: `spec`).
    pub ou_form: OuForm,
    /// The OU time step of the `authors` form (their `ou_dt`, 0.9).
    pub ou_dt: f64,
    /// The signs of the PID's terms (SPEC §2: the authors' code).
    pub pid_form: PidForm,
    /// Multipliers of the authors' per-patient gains (SPEC §2: 1, 1, 1).
    pub gain_scale: GainScale,
}

/// How the demonstrator's Ornstein–Uhlenbeck action noise is stepped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OuForm {
    /// SPEC §2: n ← n − θ·n + σ·z, added as n × the basal rate.
    Spec,
    /// The authors' `utils/data_collection.py`: n ← (n + θ·(0 − n)·dt + σ·√dt·z) × b, added
    /// as n, where b is the basal in units per 3-minute step — the scaled value is fed back,
    /// so with b ≪ 1 the noise is nearly white, of SD ≈ 3·σ·√dt × the basal rate.
    Authors,
}

/// Multipliers of the PID gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GainScale {
    /// Of k_p.
    pub kp: f64,
    /// Of k_i.
    pub ki: f64,
    /// Of k_d.
    pub kd: f64,
}

impl Default for GainScale {
    fn default() -> Self {
        Self { kp: 1.0, ki: 1.0, kd: 1.0 }
    }
}

/// The signs of the PID's integral and derivative terms, with e = target − CGM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PidForm {
    /// The authors' code (SPEC §2): u = basal + (k_p·e + k_i·Σe + k_d·Δe)/3.
    Code,
    /// The paper's appendix equation as printed: k_p·(g_targ − g) + k_i·Σ(g − g_targ) +
    /// k_d·(g_t − g_{t−1}), i.e. u = basal + (k_p·e − k_i·Σe − k_d·Δe)/3 — with the
    /// authors' negative gains the integral and derivative terms act the other way.
    PaperEquation,
}

impl Default for DemonstratorConfig {
    fn default() -> Self {
        Self {
            target_mg_dl: 144.0,
            gain_noise_sd: 0.1,
            ou_theta: 0.15,
            ou_sigma: 0.2,
            ou_form: OuForm::Spec,
            ou_dt: 0.9,
            pid_form: PidForm::Code,
            gain_scale: GainScale::default(),
        }
    }
}

impl DemonstratorConfig {
    /// The noise-free PID benchmark of this demonstrator with target `target_mg_dl`
    /// (SPEC §7): the same form, without gain or action noise.
    pub fn benchmark(&self, target_mg_dl: f64) -> Self {
        Self { target_mg_dl, gain_noise_sd: 0.0, ou_sigma: 0.0, ..self.clone() }
    }
}

/// State features (SPEC §3) and the action range (SPEC §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    /// The last feature, ā, U/min: the patient's mean basal action in the data. `None` =
    /// the scheduled basal u2ss·BW/6000, which the demonstrator's actions average around.
    pub mean_basal_u_per_min: Option<f64>,
    /// Largest basal action as a multiple of the scheduled basal (SPEC §2: 9).
    pub action_max_basal_multiple: f64,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self { mean_basal_u_per_min: None, action_max_basal_multiple: 9.0 }
    }
}

impl FeatureConfig {
    /// Largest basal action for a patient with this scheduled basal, U/min.
    pub fn action_max_u_per_min(&self, basal_u_per_min: f64, pump_max_u_per_min: f64) -> f64 {
        (self.action_max_basal_multiple * basal_u_per_min).min(pump_max_u_per_min)
    }
}

/// `over`'s values into `base`, table by table (a table in both merges key by key, anything
/// else in `over` replaces `base`'s): how presets, profiles and sweep files take overrides.
pub fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_toml(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

impl SimConfig {
    /// Preset `name` with `over` merged into it ([`merge_toml`]), checked as a config file is.
    pub fn preset_with(name: &str, over: toml::Table) -> Result<Self> {
        let bad = |e: String| SimError::InvalidConfig(format!("simulation preset '{name}': {e}"));
        let mut base: toml::Table = toml::from_str(Self::preset_toml(name)?).map_err(|e| bad(e.to_string()))?;
        merge_toml(&mut base, over);
        let text = toml::to_string(&base).map_err(|e| bad(e.to_string()))?;
        Self::from_toml(Path::new(&format!("simulation preset '{name}' with overrides")), &text)
    }

    /// Parses a TOML config; unknown keys are errors.
    pub fn from_toml(path: &std::path::Path, text: &str) -> Result<Self> {
        let config: Self =
            toml::from_str(text).map_err(|e| SimError::InvalidConfig(format!("{}: {e}", path.display())))?;
        config.validate().map_err(|e| match e {
            SimError::InvalidConfig(m) => SimError::InvalidConfig(format!("{}: {m}", path.display())),
            e => e,
        })?;
        Ok(config)
    }

    /// Reads and validates a TOML config file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
        Self::from_toml(path, &text)
    }

    /// A named preset: `spec` (SPEC §1–2, the default) or `paper` (the demonstrator the
    /// paper's numbers came from, `sim-server/presets/paper.toml`).
    pub fn preset(name: &str) -> Result<Self> {
        Self::from_toml(Path::new(&format!("simulation preset '{name}'")), Self::preset_toml(name)?)
    }

    /// The TOML of preset `name` (the changes from the defaults; empty for `spec`).
    pub fn preset_toml(name: &str) -> Result<&'static str> {
        match name {
            "spec" => Ok(""),
            "paper" => Ok(include_str!("../presets/paper.toml")),
            _ => Err(SimError::InvalidConfig(format!(
                "unknown simulation preset '{name}'; the presets are {}",
                PRESETS.join(", ")
            ))),
        }
    }

    /// The config as TOML (what runs write beside their outputs).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config serialises")
    }

    /// Checks every range; the message names the key and the allowed values.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(SimError::InvalidConfig(m));
        let e = &self.episode;
        if e.days == 0 {
            return bad("episode.days must be >= 1".into());
        }
        if !(e.termination_low_mg_dl >= 0.0 && e.termination_low_mg_dl < e.termination_high_mg_dl) {
            return bad("episode.termination_low_mg_dl must be >= 0 and below termination_high_mg_dl".into());
        }
        if self.scenario.kind == ScenarioKind::Scripted && self.scenario.file.is_none() {
            return bad(
                "scenario.kind = \"scripted\" needs scenario.file = \"meals.csv\" (columns minute,carbs_g)".into()
            );
        }
        if self.scenario.kind == ScenarioKind::RecordedDays && self.scenario.file.is_none() {
            return bad(
                "scenario.kind = \"recorded-days\" needs scenario.file = \"meals.csv\" (columns day,minute,carbs_g; a twin folder has one)".into()
            );
        }
        let b = &self.bolus;
        if !(b.target_mg_dl > 0.0 && (0.0..1.0).contains(&b.carb_estimate_error)) {
            return bad("bolus.target_mg_dl must be > 0 and bolus.carb_estimate_error in [0, 1)".into());
        }
        if !(b.carb_fraction > 0.0 && b.carb_fraction <= 1.0) {
            return bad(format!("bolus.carb_fraction must be in (0, 1], got {}", b.carb_fraction));
        }
        let c = &self.compression_lows;
        if !((0.0..=1.0).contains(&c.probability_per_step)
            && c.day_probability_factor >= 0.0
            && c.probability_per_step * c.day_probability_factor <= 1.0)
        {
            return bad("compression_lows.probability_per_step must be in [0, 1] and day_probability_factor >= 0 with their product <= 1".into());
        }
        if !(0.0 <= c.min_drop_mg_dl
            && c.min_drop_mg_dl <= c.max_drop_mg_dl
            && 1 <= c.min_steps
            && c.min_steps <= c.max_steps)
        {
            return bad(
                "compression_lows: need 0 <= min_drop_mg_dl <= max_drop_mg_dl and 1 <= min_steps <= max_steps".into()
            );
        }
        if !((0.0..=24.0).contains(&c.night_start_hour) && (0.0..=24.0).contains(&c.night_end_hour)) {
            return bad("compression_lows.night_start_hour and night_end_hour must be in [0, 24]".into());
        }
        let d = &self.demonstrator;
        if !(d.target_mg_dl > 0.0 && d.gain_noise_sd >= 0.0 && d.ou_theta >= 0.0 && d.ou_sigma >= 0.0 && d.ou_dt > 0.0)
        {
            return bad("demonstrator: target_mg_dl and ou_dt must be > 0 and the noise parameters >= 0".into());
        }
        let g = d.gain_scale;
        if ![g.kp, g.ki, g.kd].iter().all(|k| k.is_finite() && *k >= 0.0) {
            return bad("demonstrator.gain_scale: kp, ki and kd must be finite and >= 0".into());
        }
        let f = &self.features;
        if f.action_max_basal_multiple.is_nan() || f.action_max_basal_multiple <= 0.0 {
            return bad("features.action_max_basal_multiple must be > 0".into());
        }
        if let Some(a) = f.mean_basal_u_per_min {
            if !(a.is_finite() && a >= 0.0) {
                return bad(format!("features.mean_basal_u_per_min must be finite and >= 0, got {a}"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_preset_takes_overrides_key_by_key_and_they_are_checked() {
        let over: toml::Table = toml::from_str("[sensor]\nnoise = false\n[pump]\nquantise = false\n").expect("toml");
        let c = SimConfig::preset_with("paper", over).expect("valid");
        let paper = SimConfig::preset("paper").expect("paper");
        assert!(!c.sensor.noise && !c.pump.quantise);
        assert_eq!(
            (c.sensor.name.as_str(), &c.bolus, &c.scenario),
            (paper.sensor.name.as_str(), &paper.bolus, &paper.scenario)
        );
        let bad: toml::Table = toml::from_str("[sensor]\nnois = false\n").expect("toml");
        let e = SimConfig::preset_with("paper", bad).expect_err("unknown key").to_string();
        assert!(e.contains("nois"), "{e}");
    }

    #[test]
    fn default_round_trips_through_toml() {
        let c = SimConfig::default();
        let back = SimConfig::from_toml(Path::new("x.toml"), &c.to_toml()).expect("parse");
        assert_eq!(c, back);
        assert_eq!(c.episode.steps(), 4800);
    }

    #[test]
    fn the_paper_preset_is_the_authors_calculator_with_its_fitted_integral() {
        assert_eq!(SimConfig::preset("spec").expect("spec"), SimConfig::default());
        let p = SimConfig::preset("paper").expect("paper");
        assert_eq!((p.bolus.ratios, p.bolus.timing), (BolusRatios::Tdi, BolusTiming::NextStep));
        assert!((p.bolus.carb_fraction - 1.0 / 3.0).abs() < 1e-15 && !p.bolus.target_follows_pid);
        assert_eq!(
            (p.demonstrator.ou_form, p.demonstrator.ou_theta, p.demonstrator.ou_dt),
            (OuForm::Authors, 0.0015, 0.9)
        );
        assert_eq!(p.demonstrator.gain_scale, GainScale { kp: 1.0, ki: 5.0, kd: 1.0 });
        assert_eq!(
            (p.episode.clone(), p.scenario.clone(), p.sensor.clone()),
            (SimConfig::default().episode, SimConfig::default().scenario, SimConfig::default().sensor)
        );
    }

    #[test]
    fn bad_configs_are_named() {
        let e = SimConfig::preset("papers").unwrap_err().to_string();
        assert!(e.contains("unknown simulation preset 'papers'") && e.contains("spec, paper"), "{e}");
        let e = SimConfig::from_toml(Path::new("x.toml"), "[episode]\nday = 3\n").unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("day"), "{e}");
        let e = SimConfig::from_toml(Path::new("x.toml"), "[scenario]\nkind = \"scripted\"\n").unwrap_err().to_string();
        assert!(e.contains("scenario.file"), "{e}");
        let e = SimConfig::from_toml(Path::new("x.toml"), "[scenario]\nkind = \"recorded-days\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("recorded-days") && e.contains("day,minute,carbs_g"), "{e}");
        let e = SimConfig::from_toml(Path::new("x.toml"), "[compression_lows]\nprobability_per_step = 2.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("compression_lows"), "{e}");
    }
}
