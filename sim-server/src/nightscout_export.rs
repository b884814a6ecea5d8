//! A simulated dataset written as a Nightscout site would export it
//! (`sim-server export-nightscout`): `entries.json` (CGM readings every 3 or 5 minutes),
//! `treatments.json` (temp basals, boluses, carbs) and `profile.json` (the patient's basal,
//! carb ratio, correction factor, the pump's maximum basal). It is the proof that the
//! importer and the dataset builder of the trainer (`trainer dataset --nightscout …`) give
//! the simulator's own state: exported unrounded at 3 minutes and built again, the state
//! features equal the dataset's; exported at 5 minutes with Nightscout's rounding (whole
//! mg/dL, doses in pump steps) it is what a real upload looks like.
//!
//! Times: episode e starts at `start_ms + e·(episode length + one day)`, so each episode is
//! a stretch of records with a day-long gap after it (where the builder splits episodes).
//! The insulin a step delivered is exported as what the pump recorded: the basal it
//! delivered (`insulin_u − bolus_u` over the step, as a temp basal in U/h; consecutive steps
//! at one rate are one temp basal) and the bolus, both at the step's start, carbs likewise.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use crate::config::STEP_MINUTES;
use crate::csv_format::required_column;
use crate::dataset::{write_private_atomically, PatientFile, Sidecar};
use crate::error::{Result, SimError};
use crate::params::Catalog;

/// ms per step.
const STEP_MS: i64 = STEP_MINUTES as i64 * 60_000;
/// The gap after each episode, ms (longer than any gap the features bridge).
pub const EPISODE_GAP_MS: i64 = 86_400_000;
/// Default first time: 2026-01-05T00:00:00Z.
pub const DEFAULT_START_MS: i64 = 1_767_571_200_000;
/// Written as `enteredBy` / `device` of every record.
const SOURCE: &str = "paint-rs sim-server export-nightscout";

/// How the export is written.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Minutes between CGM entries: 3 (the simulator's readings) or 5 (a real CGM's; the
    /// 3-minute trace interpolated linearly).
    pub every_minutes: u32,
    /// Round as Nightscout stores a real upload: readings to whole mg/dL, boluses to
    /// 0.05 U, temp basal rates to 0.05 U/h, carbs to whole grams (the maximum basal, a
    /// pump setting, stays as the simulator's action range has it).
    pub round: bool,
    /// UTC epoch ms of the first episode's start (a multiple of 3 minutes).
    pub start_ms: i64,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self { every_minutes: 3, round: false, start_ms: DEFAULT_START_MS }
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// Patient.
    pub patient: String,
    /// Files written (entries, treatments, profile).
    pub files: [PathBuf; 3],
    /// CGM entries.
    pub entries: usize,
    /// Treatments.
    pub treatments: usize,
    /// Episodes.
    pub episodes: usize,
    /// Body weight, kg (the builder needs it: Nightscout holds none).
    pub body_weight_kg: f64,
}

/// One step of the dataset, as the export needs it.
#[derive(Debug, Clone, Copy)]
struct Step {
    episode: u32,
    step: u32,
    /// CGM before the step (the state's first feature), mg/dL.
    cgm_before: f64,
    cgm_after: f64,
    carbs_g: f64,
    insulin_u: f64,
    bolus_u: f64,
}

fn read_steps(path: &Path, patient: &str) -> Result<Vec<Step>> {
    let csv_err = |e: csv::Error| SimError::Csv { path: path.to_path_buf(), line: 0, message: e.to_string() };
    let mut rdr = csv::Reader::from_path(path).map_err(csv_err)?;
    let headers = rdr.headers().map_err(csv_err)?.clone();
    let kind = "a dataset file (written by `sim-server generate` or `trainer record`)";
    let at = |name: &str| required_column(path, &headers, name, kind);
    let cols = [
        at("patient")?,
        at("episode")?,
        at("step")?,
        at("s_cgm_mg_dl")?,
        at("cgm_mg_dl")?,
        at("carbs_g")?,
        at("insulin_u")?,
        at("bolus_u")?,
    ];
    let mut out = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(csv_err)?;
        let line = i as u64 + 2;
        let bad = |message: String| SimError::Csv { path: path.to_path_buf(), line, message };
        if &rec[cols[0]] != patient {
            return Err(bad(format!("the row is patient '{}', the file is {patient}'s", &rec[cols[0]])));
        }
        let num = |c: usize| -> Result<f64> {
            let v: f64 = rec[c].parse().map_err(|_| bad(format!("'{}' is not a number", &rec[c])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(format!("'{}' is not a finite number", &rec[c])))
            }
        };
        let whole = |c: usize| -> Result<u32> {
            rec[c].parse().map_err(|_| bad(format!("'{}' is not a whole number", &rec[c])))
        };
        out.push(Step {
            episode: whole(cols[1])?,
            step: whole(cols[2])?,
            cgm_before: num(cols[3])?,
            cgm_after: num(cols[4])?,
            carbs_g: num(cols[5])?,
            insulin_u: num(cols[6])?,
            bolus_u: num(cols[7])?,
        });
    }
    Ok(out)
}

/// ISO 8601 UTC with milliseconds, as Nightscout writes `created_at`.
pub fn iso_ms(ms: i64) -> String {
    match jiff::Timestamp::from_millisecond(ms) {
        Ok(t) => format!("{}.{:03}Z", t.strftime("%Y-%m-%dT%H:%M:%S"), ms.rem_euclid(1000)),
        Err(_) => ms.to_string(),
    }
}

/// `v` to a multiple of `step` (1 / step a whole number) when rounding, written as the
/// nearest double to that multiple (1.95, not 1.9500000000000002).
fn rounded(v: f64, step: f64, round: bool) -> f64 {
    if round {
        let per_unit = (1.0 / step).round();
        (v * per_unit).round() / per_unit
    } else {
        v
    }
}

/// Writes `patient`'s records of dataset `data` (default: its only patient) into `out` as
/// `entries.json`, `treatments.json` and `profile.json` (owner-only files: they are what a
/// person's records look like).
pub fn export(data: &Path, patient: Option<&str>, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    if !matches!(opts.every_minutes, 3 | 5) {
        return Err(SimError::InvalidInput(format!(
            "--every {}: CGM entries come every 3 minutes (the simulator's readings) or 5 (a real CGM's)",
            opts.every_minutes
        )));
    }
    if opts.start_ms.rem_euclid(STEP_MS) != 0 {
        return Err(SimError::InvalidInput("--start must be a whole multiple of 3 minutes".into()));
    }
    let sidecar = Sidecar::load(data)?;
    let entry = patient_entry(&sidecar, data, patient)?;
    let steps = read_steps(&data.join(&entry.file), &entry.patient)?;
    let episode_steps = u64::from(sidecar.config.episode.steps());
    let episode_ms = episode_steps as i64 * STEP_MS + EPISODE_GAP_MS;
    let time = |s: &Step| opts.start_ms + i64::from(s.episode) * episode_ms + i64::from(s.step) * STEP_MS;
    let traces = cgm_traces(&steps, &time, &entry.file)?;
    let entries = cgm_entries(&traces, opts);
    let treatments = treatments(&steps, &time, opts);
    let profile = profile(&sidecar, entry, opts)?;
    std::fs::create_dir_all(out).map_err(|source| SimError::Io { path: out.to_path_buf(), source })?;
    let files = [out.join("entries.json"), out.join("treatments.json"), out.join("profile.json")];
    for (path, value) in files.iter().zip([json!(entries), json!(treatments), profile]) {
        // compact, as Nightscout's API returns it
        let text = serde_json::to_string(&value).expect("JSON serialises") + "\n";
        write_private_atomically(path, text.as_bytes())?;
    }
    Ok(ExportSummary {
        patient: entry.patient.clone(),
        files,
        entries: entries.len(),
        treatments: treatments.len(),
        episodes: traces.len(),
        body_weight_kg: entry.body_weight_kg,
    })
}

/// The sidecar's file of `patient` (default: the dataset `data`'s only patient).
fn patient_entry<'s>(sidecar: &'s Sidecar, data: &Path, patient: Option<&str>) -> Result<&'s PatientFile> {
    match patient {
        Some(p) => {
            let wanted = p.replace('_', "#");
            sidecar.patients.iter().find(|f| f.patient == wanted).ok_or_else(|| {
                SimError::InvalidInput(format!(
                    "{} holds no data for '{p}'; it has: {}",
                    data.display(),
                    sidecar.patients.iter().map(|f| f.patient.as_str()).collect::<Vec<_>>().join(", ")
                ))
            })
        }
        None => match sidecar.patients.as_slice() {
            [only] => Ok(only),
            _ => Err(SimError::InvalidInput(format!(
                "{} holds several patients; name one with --patient",
                data.display()
            ))),
        },
    }
}

/// The 3-minute CGM trace of each episode: (time, value), the reading before step 0 first.
fn cgm_traces(steps: &[Step], time: &dyn Fn(&Step) -> i64, file: &str) -> Result<Vec<Vec<(i64, f64)>>> {
    let mut traces: Vec<Vec<(i64, f64)>> = Vec::new();
    for s in steps {
        if s.step == 0 {
            traces.push(vec![(time(s), s.cgm_before)]);
        }
        let trace = traces
            .last_mut()
            .ok_or_else(|| SimError::InvalidInput(format!("{file}: the first row is not step 0 of an episode")))?;
        trace.push((time(s) + STEP_MS, s.cgm_after));
    }
    Ok(traces)
}

/// The CGM entries every `opts.every_minutes` along each trace (linear between readings).
fn cgm_entries(traces: &[Vec<(i64, f64)>], opts: &ExportOptions) -> Vec<Value> {
    let every_ms = i64::from(opts.every_minutes) * 60_000;
    let mut entries = Vec::new();
    for trace in traces {
        let (first, last) = (trace[0].0, trace[trace.len() - 1].0);
        let mut t = first;
        while t <= last {
            let k = ((t - first) / STEP_MS) as usize;
            let (ta, va) = trace[k];
            let v = match trace.get(k + 1) {
                Some(&(tb, vb)) if t > ta => va + (vb - va) * (t - ta) as f64 / (tb - ta) as f64,
                _ => va,
            };
            entries.push(json!({
                "type": "sgv",
                "sgv": if opts.round { json!(v.round() as i64) } else { json!(v) },
                "date": t,
                "dateString": iso_ms(t),
                "direction": "NONE",
                "device": SOURCE,
            }));
            t += every_ms;
        }
    }
    entries
}

/// The treatments: the delivered basal as temp basals (a run of equal rates is one), each
/// step's bolus and carbs as a meal bolus, correction bolus or carb correction.
fn treatments(steps: &[Step], time: &dyn Fn(&Step) -> i64, opts: &ExportOptions) -> Vec<Value> {
    let mut treatments = Vec::new();
    let mut open: Option<(i64, f64, i64)> = None; // temp basal: start, U/h, end
    let close = |open: &mut Option<(i64, f64, i64)>, treatments: &mut Vec<Value>| {
        if let Some((start, rate, end)) = open.take() {
            treatments.push(json!({
                "eventType": "Temp Basal",
                "created_at": iso_ms(start),
                "absolute": rate,
                "rate": rate,
                "duration": (end - start) as f64 / 60_000.0,
                "enteredBy": SOURCE,
            }));
        }
    };
    for s in steps {
        let t = time(s);
        let basal_u_per_h = (s.insulin_u - s.bolus_u) / f64::from(STEP_MINUTES) * 60.0;
        let rate = rounded(basal_u_per_h.max(0.0), 0.05, opts.round);
        match open {
            Some((_, r, end)) if r == rate && end == t => open = open.map(|(a, r, _)| (a, r, t + STEP_MS)),
            _ => {
                close(&mut open, &mut treatments);
                open = Some((t, rate, t + STEP_MS));
            }
        }
        let bolus = rounded(s.bolus_u, 0.05, opts.round);
        let carbs = rounded(s.carbs_g, 1.0, opts.round);
        if bolus > 0.0 || carbs > 0.0 {
            let mut r = json!({ "created_at": iso_ms(t), "enteredBy": SOURCE });
            r["eventType"] = json!(match (bolus > 0.0, carbs > 0.0) {
                (true, true) => "Meal Bolus",
                (true, false) => "Correction Bolus",
                _ => "Carb Correction",
            });
            if bolus > 0.0 {
                r["insulin"] = json!(bolus);
            }
            if carbs > 0.0 {
                r["carbs"] = json!(carbs);
            }
            treatments.push(r);
        }
    }
    close(&mut open, &mut treatments);
    treatments
}

/// The profile: the patient's basal, carb ratio, sensitivity and the bolus target, all day,
/// and the pump's maximum basal.
fn profile(sidecar: &Sidecar, entry: &PatientFile, opts: &ExportOptions) -> Result<Value> {
    let params = Catalog::embedded().patient(&entry.patient)?;
    let u_per_h = |u_per_min: f64| rounded(u_per_min * 60.0, 0.05, opts.round);
    // the maximum basal is the pump's setting, which the action range of the simulated
    // patient's checkpoints is: never rounded, so a policy learnt from the export runs in
    // that patient's simulator
    let at_midnight = |v: f64| json!([{ "time": "00:00", "timeAsSeconds": 0, "value": v }]);
    let store = json!({
        "dia": 4,
        "timezone": "UTC",
        "units": "mg/dl",
        "basal": at_midnight(u_per_h(entry.basal_u_per_min)),
        "carbratio": at_midnight(params.carb_ratio_g_per_u),
        "sens": at_midnight(params.correction_factor_mg_dl_per_u),
        "target_low": at_midnight(sidecar.config.bolus.target_mg_dl),
        "target_high": at_midnight(sidecar.config.bolus.target_mg_dl),
    });
    Ok(json!([{
        "defaultProfile": "Default",
        "startDate": iso_ms(opts.start_ms),
        "mills": opts.start_ms,
        "created_at": iso_ms(opts.start_ms),
        "units": "mg/dl",
        "enteredBy": SOURCE,
        "store": { "Default": store },
        "loopSettings": { "maximumBasalRatePerHour": entry.action_max_u_per_min * 60.0 },
    }]))
}
