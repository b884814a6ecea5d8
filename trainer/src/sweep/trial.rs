//! One trial of a sweep: its resolved configuration (what `trainer trial` reads); how a job
//! of trials runs is [`crate::sweep::job`]. A PAINT trial is labels → reward model → tuning
//! from π_priori → evaluation; a PID trial evaluates the benchmark. On disk (trial files, `results.jsonl`) a trial keeps the
//! flat layout of earlier builds, [`TrialRecord`], and its id is the hash of that record,
//! so sweeps written by earlier builds still resume.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use sim_server::SimConfig;

use crate::learn::resume::Resume;
use crate::learn::{Lambda, TrainConfig};

/// What a PAINT trial varies.
#[derive(Debug, Clone, PartialEq)]
pub struct PaintArm {
    /// Preference, as the sweep file spells it (`trainer label --preference` takes it).
    pub preference: String,
    /// λ.
    pub lambda: Lambda,
    /// Labelled samples.
    pub label_count: usize,
    /// Fraction of labels negated.
    pub negated: f64,
    /// Label noise, in units of the labels' SD.
    pub noise: f64,
}

/// What a trial runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Arm {
    /// Labels → reward model → tuning → evaluation.
    Paint(PaintArm),
    /// The PID benchmark at this target, mg/dL.
    Pid {
        /// Target, mg/dL.
        target_mg_dl: f64,
    },
}

/// One trial's resolved configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "TrialRecord", try_from = "TrialRecord")]
pub struct Trial {
    /// Stable id: the hash of the trial's record with `id` empty and `sweep_dir` empty.
    pub id: String,
    /// Position in the grid.
    pub index: usize,
    /// Sweep name.
    pub sweep: String,
    /// Sweep folder (results and cache).
    pub sweep_dir: PathBuf,
    /// Patient.
    pub patient: String,
    /// Training seed.
    pub seed: u64,
    /// PAINT or the PID benchmark, with what it varies.
    pub arm: Arm,
    /// Dataset size.
    pub samples: u64,
    /// Evaluation episodes.
    pub episodes: u32,
    /// Days per episode.
    pub days: u32,
    /// Training config.
    pub train: TrainConfig,
    /// Simulation config.
    pub sim: SimConfig,
}

/// The kind tag of [`TrialRecord`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrialKind {
    /// A PAINT trial.
    Paint,
    /// A PID trial.
    Pid,
}

impl TrialKind {
    /// "paint" or "pid", as trial files and `trials.csv` spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paint => "paint",
            Self::Pid => "pid",
        }
    }
}

impl Arm {
    /// The kind tag of this arm.
    pub fn kind(&self) -> TrialKind {
        match self {
            Arm::Paint(_) => TrialKind::Paint,
            Arm::Pid { .. } => TrialKind::Pid,
        }
    }
}

fn is_default_sim(sim: &SimConfig) -> bool {
    *sim == SimConfig::default()
}

/// A trial as files hold it: the layout (and so the id) of every build since sweeps began.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialRecord {
    id: String,
    index: usize,
    sweep: String,
    sweep_dir: PathBuf,
    kind: TrialKind,
    patient: String,
    seed: u64,
    preference: Option<String>,
    lambda: Option<Lambda>,
    label_count: Option<usize>,
    negated: Option<f64>,
    noise: Option<f64>,
    pid_target: Option<f64>,
    samples: u64,
    episodes: u32,
    days: u32,
    train: TrainConfig,
    /// Left out of the file, and of the id, when it is the default, so earlier sweeps keep
    /// their ids.
    #[serde(default, skip_serializing_if = "is_default_sim")]
    sim: SimConfig,
}

impl From<Trial> for TrialRecord {
    fn from(t: Trial) -> Self {
        let kind = t.arm.kind();
        let (paint, pid_target) = match t.arm {
            Arm::Paint(p) => (Some(p), None),
            Arm::Pid { target_mg_dl } => (None, Some(target_mg_dl)),
        };
        Self {
            id: t.id,
            index: t.index,
            sweep: t.sweep,
            sweep_dir: t.sweep_dir,
            kind,
            patient: t.patient,
            seed: t.seed,
            preference: paint.as_ref().map(|p| p.preference.clone()),
            lambda: paint.as_ref().map(|p| p.lambda),
            label_count: paint.as_ref().map(|p| p.label_count),
            negated: paint.as_ref().map(|p| p.negated),
            noise: paint.as_ref().map(|p| p.noise),
            pid_target,
            samples: t.samples,
            episodes: t.episodes,
            days: t.days,
            train: t.train,
            sim: t.sim,
        }
    }
}

impl TryFrom<TrialRecord> for Trial {
    type Error = String;
    fn try_from(r: TrialRecord) -> Result<Self, String> {
        let arm = match r.kind {
            TrialKind::Paint => Arm::Paint(PaintArm {
                preference: r.preference.ok_or("a PAINT trial has a preference")?,
                lambda: r.lambda.unwrap_or(Lambda::ZERO),
                label_count: r.label_count.unwrap_or(crate::labels::simulate::DEFAULT_LABEL_COUNT),
                negated: r.negated.unwrap_or(0.0),
                noise: r.noise.unwrap_or(0.0),
            }),
            TrialKind::Pid => Arm::Pid { target_mg_dl: r.pid_target.ok_or("a PID trial has a target")? },
        };
        Ok(Self {
            id: r.id,
            index: r.index,
            sweep: r.sweep,
            sweep_dir: r.sweep_dir,
            patient: r.patient,
            seed: r.seed,
            arm,
            samples: r.samples,
            episodes: r.episodes,
            days: r.days,
            train: r.train,
            sim: r.sim,
        })
    }
}

impl Trial {
    /// The id of this trial's values (see [`Trial::id`]).
    pub fn compute_id(&self) -> String {
        let mut keyed = self.clone();
        keyed.id = String::new();
        keyed.sweep_dir = PathBuf::new();
        hash_of(&keyed)
    }

    /// The PAINT settings (`None` for a PID trial).
    pub fn paint(&self) -> Option<&PaintArm> {
        match &self.arm {
            Arm::Paint(p) => Some(p),
            Arm::Pid { .. } => None,
        }
    }

    /// The PID target (`None` for a PAINT trial).
    pub fn pid_target(&self) -> Option<f64> {
        match self.arm {
            Arm::Pid { target_mg_dl } => Some(target_mg_dl),
            Arm::Paint(_) => None,
        }
    }

    /// The preference of a PAINT trial.
    pub fn preference(&self) -> Option<&str> {
        self.paint().map(|p| p.preference.as_str())
    }

    /// The λ of a PAINT trial.
    pub fn lambda(&self) -> Option<f64> {
        self.paint().map(|p| p.lambda.get())
    }

    /// "paint" or "pid".
    pub fn kind_name(&self) -> &'static str {
        self.arm.kind().name()
    }
}

/// The key of the job a trial belongs to: PAINT trials that differ only in λ share one (the
/// same data, π_priori, labels and reward model; their tunings train as one ensemble); a
/// PID trial is a job of its own.
pub fn job_key(t: &Trial) -> String {
    match &t.arm {
        Arm::Pid { .. } => t.compute_id(),
        Arm::Paint(arm) => {
            let mut keyed = t.clone();
            keyed.id = String::new();
            keyed.index = 0;
            keyed.arm = Arm::Paint(PaintArm { lambda: Lambda::ZERO, ..arm.clone() });
            hash_of(&("job", &keyed))
        }
    }
}

/// Groups `trials` into jobs ([`job_key`]), in the order of each job's first trial; each job
/// lists positions in `trials`.
pub fn group_jobs<'a>(trials: impl IntoIterator<Item = &'a Trial>) -> Vec<Vec<usize>> {
    let mut jobs: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, t) in trials.into_iter().enumerate() {
        let key = job_key(t);
        match jobs.iter_mut().find(|(k, _)| *k == key) {
            Some((_, members)) => members.push(i),
            None => jobs.push((key, vec![i])),
        }
    }
    jobs.into_iter().map(|(_, members)| members).collect()
}

/// Where the job whose first unfinished trial is `t` keeps its tuning ensemble's training
/// state between sessions ([`Resume`]): `trials/<id>-tune.resume` in the sweep's folder.
pub fn tuning_state_dir(t: &Trial) -> PathBuf {
    t.sweep_dir.join("trials").join(format!("{}-tune.resume", t.id))
}

/// Whether a tuning state of that job is saved: its commit point, `state.json`, is there
/// (a folder without it is a first save cut short, or one being removed).
pub fn has_tuning_state(t: &Trial) -> bool {
    Resume::new(tuning_state_dir(t)).is_saved()
}

/// FNV-1a 64 of a value's JSON (serde_json writes struct fields in declaration order, so
/// the same config always gives the same key).
pub fn hash_of<T: Serialize>(value: &T) -> String {
    let text = serde_json::to_string(value).expect("config serialises");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}
