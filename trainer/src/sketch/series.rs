//! The glucose history the sketch page shows: one patient of a dataset folder, or records
//! imported from Nightscout, one entry per 3-minute sample in time order.

use std::path::Path;

use anyhow::{bail, Context};
use serde_json::json;

use crate::data::nightscout::{format_iso_utc, Import};
use crate::data::{load_patient, load_sidecar};

/// A glucose history as the page shows it: one entry per sample, in time order.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Patient name (written into every label row).
    pub patient: String,
    /// Where it came from, for the page's title and messages.
    pub source: String,
    /// UTC epoch ms of minute 0 for imported records; `None` for simulated datasets (their
    /// clock is day and time of day).
    pub start_utc_ms: Option<i64>,
    /// Minutes since the first sample (episodes of a dataset follow one another).
    pub minute: Vec<f64>,
    /// CGM at the sample, mg/dL (the state's g_t); `None` in a gap (cannot be labelled).
    pub cgm_mg_dl: Vec<Option<f32>>,
    /// Basal rate, U/h; `None` where unknown.
    pub basal_u_per_h: Vec<Option<f32>>,
    /// Bolus during the step, U.
    pub bolus_u: Vec<f32>,
    /// Carbohydrate during the step, g.
    pub carbs_g: Vec<f32>,
    /// Episode of each sample (0 for imported records).
    pub episode: Vec<u32>,
    /// Step of each sample within its episode (the grid index for imported records).
    pub step: Vec<u32>,
    /// A command that trains the reward model on these labels, shown to the user.
    pub train_hint: Option<String>,
    /// A checkpoint's suggested basal at each sample, U/h, shown beside the delivered one:
    /// (the checkpoint's folder, the rates).
    pub suggested: Option<(String, Vec<Option<f32>>)>,
}

impl Series {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.minute.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.minute.is_empty()
    }

    /// One patient of a dataset folder (`patient` may be omitted when it holds one).
    pub fn from_dataset(dir: &Path, patient: Option<&str>) -> anyhow::Result<Self> {
        let sidecar = load_sidecar(dir)?;
        let names: Vec<&str> = sidecar.patients.iter().map(|p| p.patient.as_str()).collect();
        let patient = match (patient, names.as_slice()) {
            (Some(p), _) => p.to_owned(),
            (None, [only]) => (*only).to_owned(),
            (None, _) => bail!(
                "{} holds {} patients ({}); choose one with --patient",
                dir.display(),
                names.len(),
                names.join(", ")
            ),
        };
        let t = load_patient(dir, &patient)?;
        if t.is_empty() {
            bail!("{}: no samples for {}", t.file.display(), t.patient);
        }
        let mut minute = Vec::with_capacity(t.len());
        let mut offset = 0.0;
        for r in 0..t.len() {
            if r > 0 && t.episode[r] != t.episode[r - 1] {
                offset = minute[r - 1] + 3.0 - 3.0 * f64::from(t.step[r]);
            }
            minute.push(offset + 3.0 * f64::from(t.step[r]));
        }
        Ok(Self {
            source: format!("{} ({} samples of dataset {})", t.patient, t.len(), dir.display()),
            start_utc_ms: None,
            minute,
            cgm_mg_dl: t.state.iter().map(|s| Some(s[0])).collect(),
            basal_u_per_h: t.action.iter().map(|&a| Some(a * 60.0)).collect(),
            bolus_u: t.bolus_u.clone(),
            carbs_g: t.carbs_g.clone(),
            episode: t.episode.clone(),
            step: t.step.clone(),
            train_hint: Some(format!(
                "trainer train-reward --data {} --patient {} --labels LABELS --out reward-model",
                dir.display(),
                t.patient
            )),
            patient: t.patient,
            suggested: None,
        })
    }

    /// Records imported from Nightscout, one sample per grid time (gaps included, unlabellable).
    pub fn from_import(import: &Import, patient: &str, source: String) -> Self {
        let n = import.len();
        Self {
            patient: patient.to_owned(),
            source,
            start_utc_ms: Some(import.start_ms),
            minute: (0..n).map(|k| 3.0 * k as f64).collect(),
            cgm_mg_dl: import.cgm_mg_dl.iter().map(|v| v.map(|x| x as f32)).collect(),
            basal_u_per_h: import.basal_u_per_h.iter().map(|v| v.map(|x| x as f32)).collect(),
            bolus_u: import.bolus_u.iter().map(|&x| x as f32).collect(),
            carbs_g: import.carbs_g.iter().map(|&x| x as f32).collect(),
            episode: vec![0; n],
            step: (0..n as u32).collect(),
            train_hint: None,
            suggested: None,
        }
    }

    /// Adds the basal `checkpoint` (a π_priori or tuned policy of this patient) would give at
    /// each sample of dataset `dir` — the one the series came from: the state features are
    /// the dataset's — as the page's suggestion lane.
    pub fn suggest(&mut self, dir: &Path, checkpoint: &Path) -> anyhow::Result<()> {
        let data = crate::data::load_data(dir, &self.patient)?;
        let t = &data.transitions;
        if t.len() != self.len() {
            bail!(
                "{}: {} rows, but the page shows {} samples; open the dataset itself with --data",
                dir.display(),
                t.len(),
                self.len()
            );
        }
        let c = controller::checkpoint::Checkpoint::load(checkpoint)
            .with_context(|| format!("loading the checkpoint {}", checkpoint.display()))?;
        c.check_matches(checkpoint, "the sketched dataset", &t.patient, data.action.max_u_per_min)?;
        let rates = t
            .state
            .iter()
            .map(|s| {
                let a = c.act_u_per_min(&s.map(f64::from));
                a.is_finite().then_some((a * 60.0) as f32)
            })
            .collect();
        self.suggested = Some((checkpoint.display().to_string(), rates));
        Ok(())
    }

    /// UTC time of sample `i` (imported records only).
    pub fn utc(&self, i: usize) -> Option<String> {
        self.start_utc_ms.map(|t0| format_iso_utc(t0 + (self.minute[i] * 60_000.0).round() as i64))
    }

    /// The page's view of the series.
    pub fn to_json(&self) -> String {
        json!({
            "patient": self.patient,
            "source": self.source,
            "start_utc_ms": self.start_utc_ms,
            "step_min": 3,
            "minute": self.minute,
            "cgm": self.cgm_mg_dl,
            "basal_u_per_h": self.basal_u_per_h,
            "bolus_u": self.bolus_u,
            "carbs_g": self.carbs_g,
            "episode": self.episode,
            "step": self.step,
            "train_hint": self.train_hint,
            "suggested_from": self.suggested.as_ref().map(|(from, _)| from),
            "suggested_basal_u_per_h": self.suggested.as_ref().map(|(_, v)| v),
        })
        .to_string()
    }
}
