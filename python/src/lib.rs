//! PAINT-rs from Python (issue 41): the simulator as one patient ([`Simulator`]) or many
//! stepped in parallel ([`VecSimulator`]), over sim-server's own model (no second copy),
//! a dataset generated in process ([`generate_dataset`]) and a checkpoint's actor
//! ([`policy::Policy`]). The gymnasium classes that
//! wrap them are Python (`python/python/paint_rs/envs.py`); this module is `paint_rs._native`.
//!
//! - **Observation:** `features`, PAINT's 21 state features (SPEC §3, raw units), or `cgm`,
//!   simglucose's CGM reading alone (mg/dL).
//! - **Action:** the basal rate in U/min. A dose that is not a number or is outside
//!   [0, action max] is replaced by the scheduled basal (the simulator's fail-safe) and
//!   `dose_fallback` says so; the gymnasium classes clip float32 rounding at the bound first.
//! - **Reward:** `magni`, −Magni risk of the CGM reading (PAINT's), or `risk_diff`,
//!   simglucose's default: the Kovatchev risk of the previous CGM reading minus the current's.
//! - **Episodes:** `terminated` when the true BG leaves [10, 1000] mg/dL, `truncated` at
//!   the configured episode length, as in the datasets.

mod policy;

use std::sync::Arc;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use sim_server::controller::N_FEATURES;
use sim_server::params::{Catalog, PatientParams};
use sim_server::rng::SlotSeed;
use sim_server::virtual_patient::{Transition, VirtualPatient, World};
use sim_server::SimConfig;

/// What an observation holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Observe {
    Features,
    Cgm,
}

/// `name` among `choices` (name, value, what it means), or an error listing them.
fn choose<T: Copy>(what: &str, name: &str, choices: &[(&str, T, &str)]) -> PyResult<T> {
    choices.iter().find(|(n, ..)| *n == name).map(|(_, v, _)| *v).ok_or_else(|| {
        let listed: Vec<String> = choices.iter().map(|(n, _, about)| format!("'{n}' ({about})")).collect();
        PyValueError::new_err(format!("{what} '{name}' is not one of {}", listed.join(" or ")))
    })
}

impl Observe {
    fn parse(name: &str) -> PyResult<Self> {
        choose(
            "observation",
            name,
            &[("features", Self::Features, "PAINT's 21 state features"), ("cgm", Self::Cgm, "simglucose's")],
        )
    }

    fn size(self) -> usize {
        match self {
            Self::Features => N_FEATURES,
            Self::Cgm => 1,
        }
    }

    fn write(self, vp: &VirtualPatient, out: &mut [f32]) {
        let o = vp.observation();
        match self {
            Self::Features => out.iter_mut().zip(o.state).for_each(|(v, f)| *v = f as f32),
            Self::Cgm => out[0] = o.cgm_mg_dl as f32,
        }
    }
}

/// What the reward is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reward {
    Magni,
    RiskDiff,
}

impl Reward {
    fn parse(name: &str) -> PyResult<Self> {
        choose(
            "reward",
            name,
            &[("magni", Self::Magni, "PAINT's −Magni risk"), ("risk_diff", Self::RiskDiff, "simglucose's default")],
        )
    }

    /// The reward of `t`, the CGM reading before it being `previous_cgm`.
    fn of(self, t: &Transition, previous_cgm: f64) -> f64 {
        match self {
            Self::Magni => t.reward,
            Self::RiskDiff => kovatchev_risk(previous_cgm) - kovatchev_risk(t.cgm_mg_dl),
        }
    }
}

/// simglucose's `risk_index` of one reading: 10·f², f Kovatchev's symmetrised glucose.
fn kovatchev_risk(cgm_mg_dl: f64) -> f64 {
    let f = sim_server::risk::kovatchev_f(cgm_mg_dl);
    10.0 * f * f
}

/// The settings shared by every environment of a simulator.
struct Setup {
    world: Arc<World>,
    observe: Observe,
    reward: Reward,
}

/// Preset `preset` with the `sim` settings (JSON text of a dict laid out as a sim config's
/// TOML: `{"sensor": {"noise": false}}`) merged into it, checked as a config file is.
fn sim_config(preset: &str, sim: Option<&str>) -> PyResult<SimConfig> {
    let bad = |e: String| PyValueError::new_err(e);
    let config = match sim {
        None => SimConfig::preset(preset),
        Some(sim) => {
            let over: toml::Table =
                serde_json::from_str(sim).map_err(|e| bad(format!("sim: not a table of simulation settings ({e})")))?;
            SimConfig::preset_with(preset, over)
        }
    };
    config.map_err(|e| bad(e.to_string()))
}

fn setup(
    preset: &str,
    sim: Option<&str>,
    episode_days: Option<u32>,
    cgm_noise: Option<bool>,
    observe: &str,
    reward: &str,
) -> PyResult<Setup> {
    let mut config = sim_config(preset, sim)?;
    if let Some(days) = episode_days {
        if days == 0 {
            return Err(PyValueError::new_err("episode_days must be at least 1"));
        }
        config.episode.days = days;
    }
    if let Some(noise) = cgm_noise {
        config.sensor.noise = noise;
    }
    let world = World::new(&Catalog::embedded(), config).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(Setup { world: Arc::new(world), observe: Observe::parse(observe)?, reward: Reward::parse(reward)? })
}

fn patient(name: &str) -> PyResult<Arc<PatientParams>> {
    Catalog::embedded().patient(name).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// One patient's environment at the start of its first episode, seeded by `seed`.
fn start(slot: u32, p: &Arc<PatientParams>, seed: u64, world: &Arc<World>) -> VirtualPatient {
    let seed = SlotSeed { run_seed: seed, patient_index: p.index, copy: 0 };
    VirtualPatient::new(slot, Arc::clone(p), seed, Arc::clone(world))
}

/// One environment per patient, environment i seeded by `seed + i`.
fn starts(patients: &[Arc<PatientParams>], seed: u64, world: &Arc<World>) -> Vec<VirtualPatient> {
    patients.iter().enumerate().map(|(i, p)| start(i as u32, p, seed.wrapping_add(i as u64), world)).collect()
}

/// What one step returns beside the observation.
#[derive(Debug, Clone, Copy, Default)]
struct Outcome {
    reward: f64,
    terminated: bool,
    truncated: bool,
    bg_mg_dl: f64,
    cgm_mg_dl: f64,
    carbs_g: f64,
    insulin_u: f64,
    dose_fallback: bool,
}

fn step_one(vp: &mut VirtualPatient, dose_u_per_min: f64, reward: Reward) -> Result<Outcome, String> {
    let previous_cgm = vp.observation().cgm_mg_dl;
    let t = vp.step(dose_u_per_min).map_err(|e| e.to_string())?;
    Ok(Outcome {
        reward: reward.of(&t, previous_cgm),
        terminated: t.terminated,
        truncated: t.truncated,
        bg_mg_dl: t.bg_mg_dl,
        cgm_mg_dl: t.cgm_mg_dl,
        carbs_g: t.carbs_g,
        insulin_u: t.insulin_u,
        dose_fallback: t.dose_fallback,
    })
}

/// One virtual patient (`patient`, e.g. `adult#003`) on a simulation preset (`paper`, the
/// paper's demonstrator, or `spec`).
#[pyclass(module = "paint_rs._native")]
struct Simulator {
    setup: Setup,
    patient: Arc<PatientParams>,
    vp: VirtualPatient,
    /// The episode ended and `reset` was not called since.
    ended: bool,
}

#[pymethods]
impl Simulator {
    #[new]
    #[pyo3(signature = (patient, preset = "paper", sim = None, episode_days = None, cgm_noise = None, observation = "features", reward = "magni"))]
    fn new(
        patient: &str,
        preset: &str,
        sim: Option<&str>,
        episode_days: Option<u32>,
        cgm_noise: Option<bool>,
        observation: &str,
        reward: &str,
    ) -> PyResult<Self> {
        let setup = setup(preset, sim, episode_days, cgm_noise, observation, reward)?;
        let p = self::patient(patient)?;
        let vp = start(0, &p, 0, &setup.world);
        Ok(Self { setup, patient: p, vp, ended: false })
    }

    /// Starts episode `episode` (0, the first) from the patient's steady state with every
    /// random stream (meals, sensor noise, bolus errors, compression lows) drawn from `seed`
    /// and the episode: on the same sim config, `trainer evaluate`'s episode `episode` on
    /// evaluation seed `seed`. Returns the first observation.
    #[pyo3(signature = (seed, episode = 0))]
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64, episode: u32) -> Bound<'py, PyArray1<f32>> {
        self.vp = start(0, &self.patient, seed, &self.setup.world);
        if episode > 0 {
            self.vp.start_episode(episode);
        }
        self.ended = false;
        self.observation(py)
    }

    /// One 3-minute step at basal `dose_u_per_min`: (observation, reward, terminated,
    /// truncated, info).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        dose_u_per_min: f64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, Bound<'py, PyDict>)> {
        if self.ended {
            return Err(PyValueError::new_err("the episode has ended (terminated or truncated); call reset() first"));
        }
        let o = step_one(&mut self.vp, dose_u_per_min, self.setup.reward).map_err(PyValueError::new_err)?;
        self.ended = o.terminated || o.truncated;
        let info = PyDict::new(py);
        info.set_item("bg_mg_dl", o.bg_mg_dl)?;
        info.set_item("cgm_mg_dl", o.cgm_mg_dl)?;
        info.set_item("carbs_g", o.carbs_g)?;
        info.set_item("insulin_u", o.insulin_u)?;
        info.set_item("dose_fallback", o.dose_fallback)?;
        Ok((self.observation(py), o.reward, o.terminated, o.truncated, info))
    }

    /// The observation before the next step.
    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        let mut v = vec![0.0f32; self.setup.observe.size()];
        self.setup.observe.write(&self.vp, &mut v);
        PyArray1::from_vec(py, v)
    }

    /// The largest basal dose, U/min (min(9 × the scheduled basal, the pump's maximum)).
    #[getter]
    fn action_max(&self) -> f64 {
        self.vp.action_max_u_per_min()
    }

    /// The patient's scheduled basal, U/min.
    #[getter]
    fn basal(&self) -> f64 {
        self.patient.basal_u_per_min()
    }

    /// Steps in one episode.
    #[getter]
    fn episode_steps(&self) -> u32 {
        self.setup.world.config.episode.steps()
    }

    /// Entries of an observation.
    #[getter]
    fn observation_size(&self) -> usize {
        self.setup.observe.size()
    }

    /// The patient's name.
    #[getter]
    fn patient(&self) -> String {
        self.patient.name.clone()
    }
}

/// Many virtual patients stepped together, in parallel (rayon), with gymnasium 1.x's
/// next-step autoreset: the step after one that ended an environment's episode starts its
/// next episode instead (its action ignored, reward 0, neither flag set).
#[pyclass(module = "paint_rs._native")]
struct VecSimulator {
    setup: Setup,
    patients: Vec<Arc<PatientParams>>,
    envs: Vec<VirtualPatient>,
    ended: Vec<bool>,
}

#[pymethods]
impl VecSimulator {
    #[new]
    #[pyo3(signature = (patients, preset = "paper", sim = None, episode_days = None, cgm_noise = None, observation = "features", reward = "magni"))]
    fn new(
        patients: Vec<String>,
        preset: &str,
        sim: Option<&str>,
        episode_days: Option<u32>,
        cgm_noise: Option<bool>,
        observation: &str,
        reward: &str,
    ) -> PyResult<Self> {
        if patients.is_empty() {
            return Err(PyValueError::new_err("patients must name at least one patient"));
        }
        let setup = setup(preset, sim, episode_days, cgm_noise, observation, reward)?;
        let patients = patients.iter().map(|p| patient(p)).collect::<PyResult<Vec<_>>>()?;
        let envs = starts(&patients, 0, &setup.world);
        let ended = vec![false; patients.len()];
        Ok(Self { setup, patients, envs, ended })
    }

    /// Starts every environment's episode, environment i seeded by `seed + i`; returns the
    /// observations, shape (n, observation size).
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.envs = starts(&self.patients, seed, &self.setup.world);
        self.ended.iter_mut().for_each(|e| *e = false);
        self.observations(py)
    }

    /// One step of every environment at `doses_u_per_min` (shape (n,)): observations,
    /// rewards, terminated, truncated and a dict of per-environment arrays (`bg_mg_dl`,
    /// `cgm_mg_dl`, `carbs_g`, `insulin_u`, `dose_fallback`, `autoreset`).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        doses_u_per_min: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyDict>,
    )> {
        let doses = doses_u_per_min.as_slice()?;
        if doses.len() != self.envs.len() {
            return Err(PyValueError::new_err(format!(
                "{} doses for {} environments; pass one dose (U/min) per environment",
                doses.len(),
                self.envs.len()
            )));
        }
        let reward = self.setup.reward;
        let results: Vec<Result<(Outcome, bool), String>> = py.allow_threads(|| {
            self.envs
                .par_iter_mut()
                .zip(self.ended.par_iter_mut())
                .zip(doses.par_iter())
                .map(|((vp, ended), &dose)| {
                    if *ended {
                        vp.start_episode(vp.episode() + 1);
                        *ended = false;
                        return Ok((Outcome::default(), true));
                    }
                    let o = step_one(vp, dose, reward)?;
                    *ended = o.terminated || o.truncated;
                    Ok((o, false))
                })
                .collect()
        });
        let results = results.into_iter().collect::<Result<Vec<_>, _>>().map_err(PyValueError::new_err)?;
        let column = |f: fn(&Outcome) -> f64| PyArray1::from_vec(py, results.iter().map(|(o, _)| f(o)).collect());
        let flags = |f: fn(&(Outcome, bool)) -> bool| PyArray1::from_vec(py, results.iter().map(f).collect());
        let info = PyDict::new(py);
        info.set_item("bg_mg_dl", column(|o| o.bg_mg_dl))?;
        info.set_item("cgm_mg_dl", column(|o| o.cgm_mg_dl))?;
        info.set_item("carbs_g", column(|o| o.carbs_g))?;
        info.set_item("insulin_u", column(|o| o.insulin_u))?;
        info.set_item("dose_fallback", flags(|(o, _)| o.dose_fallback))?;
        info.set_item("autoreset", flags(|(_, r)| *r))?;
        Ok((
            self.observations(py)?,
            column(|o| o.reward),
            flags(|(o, _)| o.terminated),
            flags(|(o, _)| o.truncated),
            info,
        ))
    }

    /// Every environment's observation before its next step, shape (n, observation size).
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let k = self.setup.observe.size();
        let mut v = vec![0.0f32; self.envs.len() * k];
        v.chunks_mut(k).zip(&self.envs).for_each(|(row, vp)| self.setup.observe.write(vp, row));
        PyArray1::from_vec(py, v).reshape([self.envs.len(), k])
    }

    /// Each environment's largest basal dose, U/min.
    #[getter]
    fn action_max<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.envs.iter().map(VirtualPatient::action_max_u_per_min).collect())
    }

    /// Entries of an observation.
    #[getter]
    fn observation_size(&self) -> usize {
        self.setup.observe.size()
    }

    /// Steps in one episode.
    #[getter]
    fn episode_steps(&self) -> u32 {
        self.setup.world.config.episode.steps()
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The patients' names, one per environment.
    #[getter]
    fn patients(&self) -> Vec<String> {
        self.patients.iter().map(|p| p.name.clone()).collect()
    }
}

/// `sim-server generate` in process: `samples` transitions of the PID demonstrator per
/// patient into dataset folder `out` (refused if it holds one), seeded by `seed`.
#[pyfunction]
#[pyo3(signature = (out, patients, samples, seed = 0, preset = "paper"))]
fn generate_dataset(
    py: Python<'_>,
    out: std::path::PathBuf,
    patients: Vec<String>,
    samples: u64,
    seed: u64,
    preset: &str,
) -> PyResult<()> {
    let config = SimConfig::preset(preset).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let catalog = Catalog::embedded();
    let patients = patients
        .iter()
        .map(|p| catalog.patient(p))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let request = sim_server::generate::GenerateRequest {
        patients,
        copies: 1,
        samples,
        seed,
        out_dir: out,
        overwrite: false,
        config,
    };
    py.allow_threads(|| sim_server::generate::generate(&catalog, &request, &|_| {}))
        .map(|_| ())
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// The native half of the `paint_rs` package.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Simulator>()?;
    m.add_class::<VecSimulator>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(generate_dataset, m)?)?;
    m.add("N_FEATURES", N_FEATURES)?;
    m.add("FEATURE_NAMES", sim_server::features::feature_names().to_vec())?;
    Ok(())
}
