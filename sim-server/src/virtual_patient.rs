//! One virtual patient in closed loop: the patient model with its sensor, pump, meal
//! scenario, bolus calculator and sensor artefacts, and the feature history. A basal dose
//! comes in; one 3-minute control step runs as named stages in order — scenario → bolus →
//! pump → patient ODE → sensor → features → reward — and a transition goes out.

use std::sync::Arc;

use crate::bolus::BolusCalculator;
use crate::compression::CompressionLows;
use crate::config::{SimConfig, STEP_MINUTES};
use crate::controller::{Observation, FLAG_COMPRESSION, FLAG_EPISODE_START, FLAG_MEAL, N_FEATURES};
use crate::error::{Result, SimError};
use crate::features::FeatureHistory;
use crate::params::{Catalog, PatientParams, SensorParams};
use crate::patient::PatientModel;
use crate::pump::Pump;
use crate::risk::magni_reward;
use crate::rng::{SlotSeed, Stream};
use crate::scenario::{MealFiles, MealScenario};
use crate::sensor::CgmSensor;

/// One control step's record (SPEC §3; the dataset's row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Cohort slot.
    pub slot: u32,
    /// Episode number.
    pub episode: u32,
    /// Step within the episode (of `state`).
    pub step: u32,
    /// State before the step.
    pub state: [f64; N_FEATURES],
    /// Basal action applied, U/min (after the fail-safe, before pump quantisation).
    pub action_u_per_min: f64,
    /// Magni reward of the reading at the end of the step, −risk(CGM).
    pub reward: f64,
    /// State after the step.
    pub next_state: [f64; N_FEATURES],
    /// True BG left [termination_low, termination_high]: the episode ended.
    pub terminated: bool,
    /// The episode reached its time limit (or the requested sample count) here.
    pub truncated: bool,
    /// True BG (Gsub) at the end of the step, mg/dL.
    pub bg_mg_dl: f64,
    /// CGM reading at the end of the step, mg/dL.
    pub cgm_mg_dl: f64,
    /// Carbohydrate announced during the step, g.
    pub carbs_g: f64,
    /// Insulin delivered during the step (basal + bolus), U.
    pub insulin_u: f64,
    /// Of which bolus, U.
    pub bolus_u: f64,
    /// Whether the requested dose was invalid and the scheduled basal was given instead.
    pub dose_fallback: bool,
}

/// Shared, read-only inputs of every slot.
#[derive(Debug, Clone)]
pub struct World {
    /// The resolved configuration.
    pub config: Arc<SimConfig>,
    /// The CGM model.
    pub sensor: SensorParams,
    /// The pump.
    pub pump: Pump,
    /// The meal files of the scripted and recorded-days scenarios.
    pub meals: MealFiles,
}

impl World {
    /// Resolves sensor, pump and meal files from the catalog and config.
    pub fn new(catalog: &Catalog, config: SimConfig) -> Result<Self> {
        config.validate()?;
        let sensor = catalog.sensor(&config.sensor.name)?;
        if sensor.sample_time_min != f64::from(STEP_MINUTES) {
            return Err(SimError::InvalidConfig(format!(
                "sensor '{}' samples every {} min but a control step is {STEP_MINUTES} min; use Dexcom",
                sensor.name, sensor.sample_time_min
            )));
        }
        let mut pump_params = catalog.pump(&config.pump.name)?;
        if !config.pump.quantise {
            pump_params.inc_basal_pmol_per_min = 0.0;
            pump_params.inc_bolus_pmol_per_min = 0.0;
        }
        let pump = Pump::new(pump_params);
        let meals = MealFiles::load(&config.scenario)?;
        Ok(Self { config: Arc::new(config), sensor, pump, meals })
    }
}

/// A patient in closed loop.
#[derive(Debug, Clone)]
pub struct VirtualPatient {
    slot: u32,
    seed: SlotSeed,
    world: Arc<World>,
    model: PatientModel,
    sensor: CgmSensor,
    scenario: MealScenario,
    bolus: BolusCalculator,
    compression: CompressionLows,
    history: FeatureHistory,
    episode: u32,
    step: u32,
    cgm_mg_dl: f64,
    flags: u8,
    action_max_u_per_min: f64,
    dose_fallbacks: u64,
}

impl VirtualPatient {
    /// Slot `slot` of a cohort: `patient`, copy `seed.copy`, at the start of episode 0.
    pub fn new(slot: u32, patient: Arc<PatientParams>, seed: SlotSeed, world: Arc<World>) -> Self {
        let c = &world.config;
        let action_max = c.features.action_max_u_per_min(patient.basal_u_per_min(), world.pump.max_basal_u_per_min());
        let model = PatientModel::new(Arc::clone(&patient), c.model.integrator);
        let placeholder = seed.rng(0, Stream::Scenario);
        let mut vp = Self {
            slot,
            seed,
            sensor: CgmSensor::new(world.sensor.clone(), None),
            scenario: MealScenario::None,
            bolus: BolusCalculator::new(&c.bolus, &patient, placeholder.clone()),
            compression: CompressionLows::new(&c.compression_lows, placeholder),
            history: FeatureHistory::new(0.0, 0.0, 0.0, 0.0),
            model,
            episode: 0,
            step: 0,
            cgm_mg_dl: 0.0,
            flags: 0,
            action_max_u_per_min: action_max,
            dose_fallbacks: 0,
            world,
        };
        vp.start_episode(0);
        vp
    }

    /// Resets to the start of `episode`: initial state, fresh streams, first reading.
    pub fn start_episode(&mut self, episode: u32) {
        let c = &self.world.config;
        let patient = Arc::clone(self.model.params());
        self.model.reset();
        let noise = c.sensor.noise.then(|| self.seed.rng(episode, Stream::Sensor));
        self.sensor = CgmSensor::new(self.world.sensor.clone(), noise);
        self.scenario = MealScenario::new(&c.scenario, &self.world.meals, self.seed.rng(episode, Stream::Scenario));
        self.bolus = BolusCalculator::new(&c.bolus, &patient, self.seed.rng(episode, Stream::Bolus));
        self.compression = CompressionLows::new(&c.compression_lows, self.seed.rng(episode, Stream::Compression));
        let drop = self.compression.drop_mg_dl(0);
        self.cgm_mg_dl = self.sensor.measure(self.model.gsub_mg_dl(), drop);
        let basal = patient.basal_u_per_min();
        let mean_basal = c.features.mean_basal_u_per_min.unwrap_or(basal);
        self.history = FeatureHistory::new(self.cgm_mg_dl, basal, patient.model.body_weight_kg, mean_basal);
        self.episode = episode;
        self.step = 0;
        self.flags = FLAG_EPISODE_START | if drop > 0.0 { FLAG_COMPRESSION } else { 0 };
    }

    /// After a transition that ended the episode (terminated or truncated), starts the
    /// next one, so the next observation is ready.
    pub fn continue_after(&mut self, t: &Transition) {
        if t.terminated || t.truncated {
            self.start_episode(self.episode + 1);
        }
    }

    /// The patient's parameters.
    pub fn params(&self) -> &Arc<PatientParams> {
        self.model.params()
    }

    /// Largest basal action, U/min: min(9 × basal, the pump's maximum) (SPEC §2).
    pub fn action_max_u_per_min(&self) -> f64 {
        self.action_max_u_per_min
    }

    /// Copy number of this patient in the cohort.
    pub fn copy(&self) -> u32 {
        self.seed.copy
    }

    /// The slot's seed identity (run seed, patient, copy).
    pub fn seed(&self) -> SlotSeed {
        self.seed
    }

    /// Doses replaced by the scheduled basal so far.
    pub fn dose_fallbacks(&self) -> u64 {
        self.dose_fallbacks
    }

    /// Current episode.
    pub fn episode(&self) -> u32 {
        self.episode
    }

    /// The observation before the next step.
    pub fn observation(&self) -> Observation {
        Observation {
            slot: self.slot,
            episode: self.episode,
            step: self.step,
            minute: self.model.minute(),
            state: self.history.features(),
            cgm_mg_dl: self.cgm_mg_dl,
            flags: self.flags,
        }
    }

    /// The fail-safe: a dose that is not finite or is outside [0, action max] is replaced
    /// by the scheduled basal (a dose above the maximum is an error, not something to clip
    /// silently).
    fn safe_dose(&mut self, requested_u_per_min: f64) -> (f64, bool) {
        if requested_u_per_min.is_finite() && (0.0..=self.action_max_u_per_min).contains(&requested_u_per_min) {
            (requested_u_per_min, false)
        } else {
            self.dose_fallbacks += 1;
            (self.params().basal_u_per_min(), true)
        }
    }

    /// One control step with basal `dose_u_per_min`. Does not start the next episode by
    /// itself: after a terminated or truncated transition call `start_episode`.
    pub fn step(&mut self, dose_u_per_min: f64) -> Result<Transition> {
        let state = self.history.features();
        let (action, dose_fallback) = self.safe_dose(dose_u_per_min);
        let basal_delivered = self.world.pump.basal_u_per_min(action);
        let (mut carbs_g, mut bolus_u) = (0.0, 0.0);
        // a bolus held back from the step before (timing `next-step`), spread over this step
        let delayed_units = self.bolus.delayed_bolus_u(self.cgm_mg_dl);
        let delayed_rate = self.world.pump.bolus_u_per_min(delayed_units / f64::from(STEP_MINUTES));
        for _ in 0..STEP_MINUTES {
            let minute = self.model.minute();
            let announced_g = self.scenario.announced_carbs_g(minute); // scenario
            let bolus_rate = delayed_rate
                + if announced_g > 0.0 {
                    let units = self.bolus.meal_bolus_u(minute, announced_g, self.cgm_mg_dl); // bolus
                    self.world.pump.bolus_u_per_min(units) // delivered within the meal's minute
                } else {
                    0.0
                };
            self.model.step_minute(announced_g, basal_delivered + bolus_rate)?; // pump + ODE
            carbs_g += announced_g;
            bolus_u += bolus_rate;
        }
        let bg = self.model.gsub_mg_dl();
        let minute_of_day = self.model.minute() % 1440;
        let drop = self.compression.drop_mg_dl(minute_of_day); // sensor artefact
        self.cgm_mg_dl = self.sensor.measure(bg, drop); // sensor
        let insulin_u = basal_delivered * f64::from(STEP_MINUTES) + bolus_u;
        self.history.push(insulin_u, carbs_g, self.cgm_mg_dl); // features
        let reward = magni_reward(self.cgm_mg_dl); // reward
        let e = &self.world.config.episode;
        let terminated = !(e.termination_low_mg_dl..=e.termination_high_mg_dl).contains(&bg);
        let step = self.step;
        self.step += 1;
        let truncated = !terminated && self.step >= e.steps();
        self.flags = if carbs_g > 0.0 { FLAG_MEAL } else { 0 } | if drop > 0.0 { FLAG_COMPRESSION } else { 0 };
        Ok(Transition {
            slot: self.slot,
            episode: self.episode,
            step,
            state,
            action_u_per_min: action,
            reward,
            next_state: self.history.features(),
            terminated,
            truncated,
            bg_mg_dl: bg,
            cgm_mg_dl: self.cgm_mg_dl,
            carbs_g,
            insulin_u,
            bolus_u,
            dose_fallback,
        })
    }
}
