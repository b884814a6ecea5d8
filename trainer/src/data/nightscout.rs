//! Import of a patient's own records from the JSON a Nightscout site exports: entries
//! (`sgv` in mg/dL or mmol/L, `date` in epoch ms) and treatments (`insulin`, `carbs`, temp
//! basals as `absolute`/`rate` U/h or `percent` of the scheduled basal with `duration`,
//! pump suspends and resumes, profile switches; `created_at` in ISO 8601, a time without an
//! offset read in the profile's time zone), resampled onto the project's 3-minute step
//! grid. Boluses of every kind (meal, correction, automatic SMBs) are insulin delivered, in
//! the bolus column, never the basal action. Gaps stay gaps: a grid time is interpolated only between two
//! readings at most [`MAX_INTERPOLATION_GAP_MS`] apart. Duplicates and out-of-order records
//! are handled (sorted, first copy kept, counted); a malformed record is an error naming the
//! file, the record and the fix.

use std::collections::HashSet;
use std::path::Path;

use anyhow::{bail, Context};
use serde_json::Value;

/// The project's step, ms (SPEC: one CGM reading and one control step every 3 minutes).
pub const STEP_MS: i64 = 180_000;
/// Readings further apart than this leave the grid times between them empty (a gap).
pub const MAX_INTERPOLATION_GAP_MS: i64 = 15 * 60_000;
/// mg/dL per mmol/L of glucose (molar mass 180.16 g/mol).
pub const MG_DL_PER_MMOL_L: f64 = 18.0182;
/// Under `Units::Auto`, a file whose highest reading is at most this is read as mmol/L
/// (CGMs read 40–400 mg/dL, i.e. 2.2–22.2 mmol/L; no mg/dL export stays this low).
pub const AUTO_MMOL_MAX: f64 = 35.0;

/// Glucose units of the entries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Units {
    /// mmol/L when the highest reading is at most 35, else mg/dL.
    Auto,
    /// mg/dL (Nightscout's own storage unit).
    #[value(name = "mg/dl", alias = "mgdl")]
    MgDl,
    /// mmol/L.
    #[value(name = "mmol/l", alias = "mmol")]
    MmolL,
}

/// Records imported onto the step grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Import {
    /// Grid start (UTC epoch ms, a multiple of [`STEP_MS`]); grid time k is `start_ms + k·STEP_MS`.
    pub start_ms: i64,
    /// CGM at each grid time, mg/dL; `None` in a gap.
    pub cgm_mg_dl: Vec<Option<f64>>,
    /// Temp basal rate running at each grid time, U/h (0 while the pump is suspended);
    /// `None` where no absolute temp basal runs (the scheduled basal, or `basal_percent`).
    pub basal_u_per_h: Vec<Option<f64>>,
    /// Where a percent temp basal runs, its multiple of the scheduled basal (AAPS's
    /// `percent` −50 is 0.5).
    pub basal_percent: Vec<Option<f64>>,
    /// Bolus insulin given during each step (meal, correction, SMB), U.
    pub bolus_u: Vec<f64>,
    /// Carbohydrate eaten during each step, g.
    pub carbs_g: Vec<f64>,
    /// Profile switches (AAPS "Profile Switch" treatments), in time order.
    pub switches: Vec<ProfileSwitch>,
    /// What the import did.
    pub report: ImportReport,
}

/// Counts of what the import kept, merged and skipped.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ImportReport {
    /// Glucose readings kept.
    pub readings: usize,
    /// Readings with the same `date` as an earlier one (the first is kept).
    pub duplicate_readings: usize,
    /// Entries that are not CGM readings (`type` mbg, cal, …), skipped.
    pub skipped_entries: usize,
    /// Entries that were out of time order in the file (sorted).
    pub out_of_order: usize,
    /// Units the readings were read in.
    pub units: &'static str,
    /// Grid times without CGM (gaps).
    pub gap_steps: usize,
    /// Treatments kept.
    pub treatments: usize,
    /// Identical treatments uploaded twice (one kept).
    pub duplicate_treatments: usize,
    /// Treatments outside the CGM record's span, or without insulin, carbs or a usable rate.
    pub skipped_treatments: usize,
}

impl Import {
    /// Number of grid times.
    pub fn len(&self) -> usize {
        self.cgm_mg_dl.len()
    }

    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.cgm_mg_dl.is_empty()
    }
}

/// A profile switch: from `time_ms` the named profile (scaled and shifted) is the active
/// one, for `duration_min` minutes (`None`: until the next switch).
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileSwitch {
    /// UTC epoch ms.
    pub time_ms: i64,
    /// Name of a profile in the store (or in `profile_json`).
    pub profile: String,
    /// Percent of the profile's basal (100: unchanged).
    pub percentage: f64,
    /// Hours the schedule is shifted by.
    pub timeshift_h: f64,
    /// Minutes it lasts; `None` for a permanent switch.
    pub duration_min: Option<f64>,
    /// The switched-to profile itself, when the treatment carries it (AAPS `profileJson`).
    pub profile_json: Option<Value>,
}

/// A treatment record, as read.
#[derive(Debug, Clone, PartialEq)]
pub struct Treatment {
    /// UTC epoch ms.
    pub time_ms: i64,
    /// Nightscout `eventType` (may be empty).
    pub event: String,
    /// Bolus insulin, U.
    pub insulin_u: Option<f64>,
    /// Carbohydrate, g.
    pub carbs_g: Option<f64>,
    /// Temp basal rate, U/h.
    pub rate_u_per_h: Option<f64>,
    /// Temp basal duration, minutes.
    pub duration_min: Option<f64>,
    /// Percent temp basal: the change from the scheduled basal, % (−50: half of it).
    pub percent: Option<f64>,
    /// A pump suspend ("Suspend Pump"): no basal until the next temp basal or resume.
    pub suspend: bool,
    /// A profile switch.
    pub switch: Option<ProfileSwitch>,
    /// The extended part of a combo bolus: (U/h, minutes).
    pub extended: Option<(f64, f64)>,
}

/// Reads an entries export and, optionally, a treatments export, onto the grid (times
/// without an offset in UTC).
pub fn import(entries: &Path, treatments: Option<&Path>, units: Units) -> anyhow::Result<Import> {
    import_in(entries, treatments, units, &jiff::tz::TimeZone::UTC)
}

/// [`import`] with times without an offset read in `tz` (the profile's time zone).
pub fn import_in(
    entries: &Path,
    treatments: Option<&Path>,
    units: Units,
    tz: &jiff::tz::TimeZone,
) -> anyhow::Result<Import> {
    let read = |p: &Path| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()));
    let text = read(entries)?;
    let (tr, duplicates) = match treatments {
        Some(p) => parse_treatments_in(&read(p)?, &p.display().to_string(), tz)?,
        None => (Vec::new(), 0),
    };
    let (readings, mut report) = parse_entries_in(&text, &entries.display().to_string(), units, tz)?;
    report.duplicate_treatments = duplicates;
    resample(&readings, &tr, report).with_context(|| format!("importing {}", entries.display()))
}

fn records<'a>(root: &'a Value, source: &str) -> anyhow::Result<&'a Vec<Value>> {
    root.as_array().with_context(|| {
        format!("{source}: expected a JSON array of records (Nightscout's export: /api/v1/entries.json or /api/v1/treatments.json)")
    })
}

/// A short description of record `i` for error messages.
fn describe(i: usize, r: &Value) -> String {
    let mut s = r.to_string();
    if s.len() > 120 {
        let cut = (0..=117).rev().find(|&k| s.is_char_boundary(k)).unwrap_or(0);
        s.truncate(cut);
        s.push_str("...");
    }
    format!("record {i} ({s})")
}

/// A number, or a string holding one; `None` when absent or null.
fn number(r: &Value, key: &str) -> Result<Option<f64>, String> {
    match r.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Number(n)) => n.as_f64().map(Some).ok_or_else(|| format!("'{key}' is not a finite number")),
        Some(Value::String(s)) if s.trim().is_empty() => Ok(None),
        Some(Value::String(s)) => match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(format!("'{key}' is \"{s}\", not a number")),
        },
        Some(other) => Err(format!("'{key}' is {other}, not a number")),
    }
}

/// The largest reading any CGM reports, mg/dL (sensors stop at 400–500; SPEC's episodes end
/// at a BG of 1000): checked on each record's raw value and again after a mmol/L conversion.
const MAX_SGV_MG_DL: f64 = 1000.0;

/// The largest physically meaningful value of a treatment's field (a record beyond it is a
/// typo or a unit mix-up, refused rather than dosed from): a bolus or a pump's rate past
/// every pump's limit (boluses ≤ 25–35 U, basal ≤ 30–35 U/h), a meal past any meal.
const PHYSICAL_MAX: [(&str, f64, &str); 5] = [
    ("insulin", 100.0, "U"),
    ("carbs", 1000.0, "g"),
    ("absolute", 50.0, "U/h"),
    ("rate", 50.0, "U/h"),
    ("relative", 50.0, "U/h"),
];

/// Parses the entries export: the readings (UTC ms, mg/dL), sorted and de-duplicated.
pub fn parse_entries(text: &str, source: &str, units: Units) -> anyhow::Result<(Vec<(i64, f64)>, ImportReport)> {
    parse_entries_in(text, source, units, &jiff::tz::TimeZone::UTC)
}

/// [`parse_entries`] with a `dateString` without an offset read in `tz`.
pub fn parse_entries_in(
    text: &str,
    source: &str,
    units: Units,
    tz: &jiff::tz::TimeZone,
) -> anyhow::Result<(Vec<(i64, f64)>, ImportReport)> {
    let root: Value = serde_json::from_str(text).with_context(|| format!("{source}: not valid JSON"))?;
    let mut report = ImportReport::default();
    let mut raw = Vec::new();
    for (i, r) in records(&root, source)?.iter().enumerate() {
        let bad = |why: String| anyhow::anyhow!("{source}: {}: {why}; fix or delete this record", describe(i, r));
        if !r.is_object() {
            return Err(bad("not a JSON object".into()));
        }
        let kind = r.get("type").and_then(Value::as_str).unwrap_or("sgv");
        let sgv = number(r, "sgv").map_err(bad)?;
        if kind != "sgv" && sgv.is_none() {
            report.skipped_entries += 1;
            continue;
        }
        let Some(sgv) = sgv else {
            return Err(bad("a CGM entry without 'sgv'".into()));
        };
        if sgv <= 0.0 {
            return Err(bad(format!("'sgv' is {sgv}; a glucose reading must be positive")));
        }
        if sgv > MAX_SGV_MG_DL {
            return Err(bad(format!("'sgv' is {sgv}, above any meter's range ({MAX_SGV_MG_DL} mg/dL)")));
        }
        let time = match number(r, "date").map_err(bad)? {
            Some(ms) => ms.round() as i64,
            None => match r.get("dateString").and_then(Value::as_str) {
                Some(s) => {
                    parse_time_ms(s, tz).ok_or_else(|| bad(format!("'dateString' \"{s}\" is not an ISO 8601 time")))?
                }
                None => return Err(bad("no 'date' (epoch ms) or 'dateString'".into())),
            },
        };
        raw.push((time, sgv));
    }
    report.out_of_order = raw.windows(2).filter(|w| w[1].0 < w[0].0).count();
    raw.sort_by_key(|&(t, _)| t); // stable: the first copy of a duplicate stays first
    let before = raw.len();
    raw.dedup_by_key(|&mut (t, _)| t);
    report.duplicate_readings = before - raw.len();
    if raw.is_empty() {
        bail!("{source}: no CGM readings ('sgv' entries); export the entries of a Nightscout site");
    }
    let max = raw.iter().map(|&(_, v)| v).fold(f64::MIN, f64::max);
    let mmol = match units {
        Units::MmolL => true,
        Units::MgDl => false,
        Units::Auto => max <= AUTO_MMOL_MAX,
    };
    report.units = if mmol { "mmol/L" } else { "mg/dL" };
    if mmol {
        for r in &mut raw {
            let mmol_l = r.1;
            r.1 *= MG_DL_PER_MMOL_L;
            if r.1 > MAX_SGV_MG_DL {
                bail!("{source}: a reading of {mmol_l} mmol/L at {} is above any meter's range", format_iso_utc(r.0));
            }
        }
    } else if max <= AUTO_MMOL_MAX {
        bail!("{source}: every reading is at most {max}, which looks like mmol/L; pass --units mmol/l (or auto)");
    }
    report.readings = raw.len();
    Ok((raw, report))
}

/// Parses the treatments export, sorted by time, exact duplicates dropped (and counted).
pub fn parse_treatments(text: &str, source: &str) -> anyhow::Result<(Vec<Treatment>, usize)> {
    parse_treatments_in(text, source, &jiff::tz::TimeZone::UTC)
}

/// [`parse_treatments`] with times without an offset read in `tz`.
pub fn parse_treatments_in(
    text: &str,
    source: &str,
    tz: &jiff::tz::TimeZone,
) -> anyhow::Result<(Vec<Treatment>, usize)> {
    let root: Value = serde_json::from_str(text).with_context(|| format!("{source}: not valid JSON"))?;
    let mut out = records(&root, source)?
        .iter()
        .enumerate()
        .map(|(i, r)| TreatmentRecord { r, i, source }.parse(tz))
        .collect::<anyhow::Result<Vec<_>>>()?;
    out.sort_by_key(|t| t.time_ms);
    let duplicates = drop_exact_duplicates(&mut out);
    Ok((out, duplicates))
}

/// One record of a treatments export, read field by field; every refusal names it.
struct TreatmentRecord<'a> {
    r: &'a Value,
    /// Its index in the export.
    i: usize,
    source: &'a str,
}

impl TreatmentRecord<'_> {
    fn bad(&self, why: String) -> anyhow::Error {
        anyhow::anyhow!("{}: {}: {why}; fix or delete this record", self.source, describe(self.i, self.r))
    }

    /// `key`'s number, refused when negative or beyond any pump or meal.
    fn nonnegative(&self, key: &str) -> anyhow::Result<Option<f64>> {
        match number(self.r, key).map_err(|e| self.bad(e))? {
            Some(v) if v < 0.0 => Err(self.bad(format!("'{key}' is {v}; it cannot be negative"))),
            Some(v) => match PHYSICAL_MAX.iter().find(|&&(k, max, _)| k == key && v > max) {
                Some((_, max, unit)) => {
                    Err(self.bad(format!("'{key}' is {v} {unit}, more than any pump or meal ({max} {unit})")))
                }
                None => Ok(Some(v)),
            },
            None => Ok(None),
        }
    }

    /// Its time, ms: `created_at` (ISO 8601, or a number), `timestamp`, else `mills`.
    fn time_ms(&self, tz: &jiff::tz::TimeZone) -> anyhow::Result<i64> {
        match self.r.get("created_at").or_else(|| self.r.get("timestamp")) {
            Some(Value::String(s)) => {
                parse_time_ms(s, tz).ok_or_else(|| self.bad(format!("'created_at' \"{s}\" is not an ISO 8601 time")))
            }
            Some(Value::Number(n)) => n.as_f64().map(|v| v.round() as i64).ok_or_else(|| self.bad("bad time".into())),
            _ => match number(self.r, "mills").map_err(|e| self.bad(e))? {
                Some(ms) => Ok(ms.round() as i64),
                None => Err(self.bad("no 'created_at' time".into())),
            },
        }
    }

    /// A "Profile Switch": the profile named or given inline, its percentage and shift.
    fn profile_switch(&self, time_ms: i64, duration_min: Option<f64>) -> anyhow::Result<ProfileSwitch> {
        let r = self.r;
        let profile = r.get("profile").and_then(Value::as_str).unwrap_or("").to_owned();
        let profile_json = match r.get("profileJson") {
            Some(Value::String(j)) => Some(
                serde_json::from_str::<Value>(j).map_err(|e| self.bad(format!("'profileJson' is not JSON: {e}")))?,
            ),
            Some(v @ Value::Object(_)) => Some(v.clone()),
            _ => None,
        };
        if profile.is_empty() && profile_json.is_none() {
            return Err(self.bad("a profile switch names no 'profile'".into()));
        }
        let percentage = self.nonnegative("percentage")?.unwrap_or(100.0);
        let timeshift_h = number(r, "timeshift").map_err(|e| self.bad(e))?.unwrap_or(0.0);
        if !(-24.0..=24.0).contains(&timeshift_h) {
            return Err(self.bad(format!("'timeshift' is {timeshift_h} hours; it is within ±24")));
        }
        Ok(ProfileSwitch {
            time_ms,
            profile,
            percentage,
            timeshift_h,
            duration_min: duration_min.filter(|&d| d > 0.0),
            profile_json,
        })
    }

    fn parse(&self, tz: &jiff::tz::TimeZone) -> anyhow::Result<Treatment> {
        if !self.r.is_object() {
            return Err(self.bad("not a JSON object".into()));
        }
        let time_ms = self.time_ms(tz)?;
        let rate = match self.nonnegative("absolute")? {
            Some(v) => Some(v),
            None => self.nonnegative("rate")?,
        };
        let event = self.r.get("eventType").and_then(Value::as_str).unwrap_or("").to_owned();
        let is = |name: &str| event.eq_ignore_ascii_case(name);
        let duration_min = match self.nonnegative("duration")? {
            // a week is far past any pump's temp basal (Nightscout's are ≤ 24 h)
            Some(v) if v > 7.0 * 1440.0 && !is("Profile Switch") => {
                return Err(self.bad(format!("'duration' is {v} minutes, longer than a week")))
            }
            v => v,
        };
        let percent = match number(self.r, "percent").map_err(|e| self.bad(e))? {
            Some(p) if p < -100.0 => return Err(self.bad(format!("'percent' is {p}; a temp basal is at least -100 %"))),
            p => p,
        };
        let switch = if is("Profile Switch") { Some(self.profile_switch(time_ms, duration_min)?) } else { None };
        let suspend = is("Suspend Pump");
        // a resume, or a "Temp Basal" with neither rate nor percent (how AAPS's NSClient
        // uploads a cancel), ends what runs
        let resume = is("Resume Pump") || (is("Temp Basal") && rate.is_none() && percent.is_none());
        // a combo (extended) bolus: `insulin` now, `relative` U/h over `duration` minutes
        let extended = if is("Combo Bolus") {
            match (self.nonnegative("relative")?, duration_min) {
                (Some(u_per_h), Some(min)) if u_per_h > 0.0 && min > 0.0 => Some((u_per_h, min)),
                _ => None,
            }
        } else {
            None
        };
        Ok(Treatment {
            time_ms,
            extended,
            insulin_u: self.nonnegative("insulin")?,
            carbs_g: self.nonnegative("carbs")?,
            // a suspend runs at 0 until what comes next; a resume cancels what runs
            rate_u_per_h: if suspend || resume { Some(0.0) } else { rate },
            duration_min: if resume { Some(0.0) } else { duration_min },
            percent: if rate.is_some() { None } else { percent },
            suspend,
            switch,
            event,
        })
    }
}

/// Drops treatments equal in every field to an earlier one (sorted by time); returns how
/// many.
fn drop_exact_duplicates(out: &mut Vec<Treatment>) -> usize {
    let mut seen = HashSet::new();
    let bits = |v: Option<f64>| v.map(f64::to_bits);
    let before = out.len();
    out.retain(|t| {
        seen.insert((
            t.time_ms,
            t.event.clone(),
            bits(t.insulin_u),
            bits(t.carbs_g),
            bits(t.rate_u_per_h),
            bits(t.duration_min),
            bits(t.percent),
            t.switch.as_ref().map(|w| format!("{w:?}")),
            t.extended.map(|(a, b)| (a.to_bits(), b.to_bits())),
        ))
    });
    before - out.len()
}

fn is_temp_basal(t: &Treatment) -> bool {
    t.suspend
        || t.event.eq_ignore_ascii_case("Temp Basal")
        || t.event.eq_ignore_ascii_case("Resume Pump")
        || ((t.rate_u_per_h.is_some() || t.percent.is_some()) && t.duration_min.is_some())
}

/// Puts sorted, de-duplicated readings and treatments on the grid; returns the import,
/// `report` filled in (its gaps and what the treatments' grid found).
fn resample(readings: &[(i64, f64)], treatments: &[Treatment], mut report: ImportReport) -> anyhow::Result<Import> {
    let first = readings.first().context("no readings")?.0;
    let last = readings.last().context("no readings")?.0;
    let start_ms = first.div_euclid(STEP_MS) * STEP_MS;
    let n = ((last - start_ms) / STEP_MS + 1) as usize;
    if n > 20_000_000 {
        bail!("the readings span {} days; import at most a few years at a time", (last - first) / 86_400_000);
    }
    let cgm = cgm_grid(readings, start_ms, n);
    report.gap_steps = cgm.iter().filter(|c| c.is_none()).count();
    let grid = treatments_grid(treatments, start_ms, n, &mut report);
    let absolute = |b: &Option<Temp>| match b {
        Some(Temp::Absolute(r)) => Some(*r),
        _ => None,
    };
    let percent = |b: &Option<Temp>| match b {
        Some(Temp::Percent(f)) => Some(*f),
        _ => None,
    };
    Ok(Import {
        start_ms,
        cgm_mg_dl: cgm,
        basal_u_per_h: grid.basal.iter().map(absolute).collect(),
        basal_percent: grid.basal.iter().map(percent).collect(),
        bolus_u: grid.bolus,
        carbs_g: grid.carbs,
        switches: grid.switches,
        report,
    })
}

/// The readings at each of the `n` grid times from `start_ms`: a reading at the time, or
/// the line between its neighbours when they are at most [`MAX_INTERPOLATION_GAP_MS`]
/// apart, else a gap.
fn cgm_grid(readings: &[(i64, f64)], start_ms: i64, n: usize) -> Vec<Option<f64>> {
    let mut cgm = vec![None; n];
    let mut j = 0; // readings[j] is the last reading at or before grid time k
    for (k, slot) in cgm.iter_mut().enumerate() {
        let t = start_ms + k as i64 * STEP_MS;
        while j + 1 < readings.len() && readings[j + 1].0 <= t {
            j += 1;
        }
        let (ta, va) = readings[j];
        if ta == t {
            *slot = Some(va);
        } else if ta < t && j + 1 < readings.len() {
            let (tb, vb) = readings[j + 1];
            if tb - ta <= MAX_INTERPOLATION_GAP_MS {
                *slot = Some(va + (vb - va) * (t - ta) as f64 / (tb - ta) as f64);
            }
        }
    }
    cgm
}

/// What the treatments put on the grid.
struct TreatmentGrid {
    /// What runs at each grid time: an absolute rate (U/h) or a multiple of the schedule.
    basal: Vec<Option<Temp>>,
    bolus: Vec<f64>,
    carbs: Vec<f64>,
    switches: Vec<ProfileSwitch>,
}

/// The treatments (in time order) on the `n` grid times from `start_ms`: boluses and
/// carbohydrate in their step, extended boluses spread, temp basals run; the report counts
/// what was used and what skipped.
fn treatments_grid(treatments: &[Treatment], start_ms: i64, n: usize, report: &mut ImportReport) -> TreatmentGrid {
    let mut grid =
        TreatmentGrid { basal: vec![None; n], bolus: vec![0.0; n], carbs: vec![0.0; n], switches: Vec::new() };
    let end_ms = start_ms + n as i64 * STEP_MS;
    let cell = |t: i64| ((t - start_ms).div_euclid(STEP_MS)) as usize;
    for t in treatments {
        if let Some(w) = &t.switch {
            report.treatments += 1;
            grid.switches.push(w.clone());
            continue;
        }
        let temp = is_temp_basal(t);
        let has_dose = t.insulin_u.is_some_and(|v| v > 0.0) || t.carbs_g.is_some_and(|v| v > 0.0);
        let running = match (t.rate_u_per_h, t.percent) {
            (Some(rate), _) => Some(Temp::Absolute(rate)),
            (None, Some(p)) => Some(Temp::Percent(1.0 + p / 100.0)),
            (None, None) => None,
        };
        let usable = has_dose || t.extended.is_some() || (temp && running.is_some());
        let inside = (start_ms..end_ms).contains(&t.time_ms);
        if !usable || (!inside && !temp) {
            report.skipped_treatments += 1;
            continue;
        }
        report.treatments += 1;
        if inside {
            grid.bolus[cell(t.time_ms)] += t.insulin_u.unwrap_or(0.0);
            grid.carbs[cell(t.time_ms)] += t.carbs_g.unwrap_or(0.0);
        }
        if let Some((u_per_h, minutes)) = t.extended {
            spread_extended(&mut grid.bolus, t.time_ms, u_per_h, minutes, start_ms);
        }
        if let (true, Some(rate)) = (temp, running) {
            run_temp(&mut grid.basal, t, rate, start_ms);
        }
    }
    grid
}

/// An extended bolus of `u_per_h` for `minutes` from `time_ms`, spread over the steps it
/// overlaps by the minutes of each step it covers.
fn spread_extended(bolus: &mut [f64], time_ms: i64, u_per_h: f64, minutes: f64, start_ms: i64) {
    let end = time_ms + (minutes * 60_000.0).round() as i64;
    let first = (time_ms - start_ms).div_euclid(STEP_MS).max(0);
    let last = ((end - 1 - start_ms).div_euclid(STEP_MS)).min(bolus.len() as i64 - 1);
    for k in first..=last {
        let (a, b) = (start_ms + k * STEP_MS, start_ms + (k + 1) * STEP_MS);
        let overlap_ms = (b.min(end) - a.max(time_ms)).max(0);
        bolus[k as usize] += u_per_h * overlap_ms as f64 / 3_600_000.0;
    }
}

/// The temp basal `t` at `rate` from its first grid time on: it replaces the one running
/// (treatments come in time order, so what is set from its start on is the previous one's
/// rest); duration 0 only cancels; a suspend lasts until the next temp basal or resume.
fn run_temp(basal: &mut [Option<Temp>], t: &Treatment, rate: Temp, start_ms: i64) {
    let end = if t.suspend && t.duration_min.is_none_or(|d| d == 0.0) {
        i64::MAX
    } else {
        t.time_ms.saturating_add((t.duration_min.unwrap_or(0.0) * 60_000.0).round() as i64)
    };
    let k0 = (t.time_ms - start_ms).div_euclid(STEP_MS) + i64::from((t.time_ms - start_ms).rem_euclid(STEP_MS) != 0);
    let k0 = k0.clamp(0, basal.len() as i64) as usize;
    for b in &mut basal[k0..] {
        if b.take().is_none() {
            break;
        }
    }
    for (k, b) in basal.iter_mut().enumerate().skip(k0) {
        if start_ms + k as i64 * STEP_MS >= end {
            break;
        }
        *b = Some(rate);
    }
}

/// A temp basal running at a grid time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Temp {
    /// U/h.
    Absolute(f64),
    /// A multiple of the scheduled basal.
    Percent(f64),
}

/// Parses an ISO 8601 time (`2024-03-01T10:15:00.000Z`, `…+01:00`, `…+0100`, a space for
/// `T`, seconds optional) into UTC epoch ms. A time with an offset is exact; one without is
/// a local time in `tz` (OpenAPS uploads `timestamp` in local time, Loop in UTC), taken
/// across a DST change as jiff's `compatible` rule does (the earlier of a repeated hour, a
/// skipped hour moved forward). A date without a time is not a time.
pub fn parse_time_ms(s: &str, tz: &jiff::tz::TimeZone) -> Option<i64> {
    let s = s.trim();
    if let Ok(t) = s.parse::<jiff::Timestamp>() {
        return Some(t.as_millisecond());
    }
    if !s.contains(':') {
        return None;
    }
    let dt: jiff::civil::DateTime = s.parse().ok()?;
    dt.to_zoned(tz.clone()).ok().map(|z| z.timestamp().as_millisecond())
}

/// [`parse_time_ms`] with a time without an offset taken as UTC.
pub fn parse_iso_utc_ms(s: &str) -> Option<i64> {
    parse_time_ms(s, &jiff::tz::TimeZone::UTC)
}

/// Formats UTC epoch ms as `YYYY-MM-DDTHH:MM:SSZ` (whole seconds).
pub fn format_iso_utc(ms: i64) -> String {
    match jiff::Timestamp::from_millisecond(ms.div_euclid(1000) * 1000) {
        Ok(t) => t.strftime("%Y-%m-%dT%H:%M:%SZ").to_string(),
        Err(_) => format!("{ms} ms since 1970 (outside the years -9999..9999)"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: i64 = 1_709_287_200_000; // 2024-03-01T10:00:00Z, a multiple of 3 min

    fn entries(rows: &[(i64, &str)]) -> String {
        let v: Vec<String> =
            rows.iter().map(|(t, sgv)| format!(r#"{{"type":"sgv","sgv":{sgv},"date":{t}}}"#)).collect();
        format!("[{}]", v.join(","))
    }

    fn run(entries_json: &str, treatments_json: &str, units: Units) -> anyhow::Result<Import> {
        let (r, mut report) = parse_entries(entries_json, "entries.json", units)?;
        let (t, duplicates) = parse_treatments(treatments_json, "treatments.json")?;
        report.duplicate_treatments = duplicates;
        resample(&r, &t, report)
    }

    #[test]
    fn iso_times_parse_and_format() {
        assert_eq!(parse_iso_utc_ms("2024-03-01T10:00:00.000Z"), Some(T0));
        assert_eq!(parse_iso_utc_ms("2024-03-01T10:00:00Z"), Some(T0));
        assert_eq!(parse_iso_utc_ms("2024-03-01T11:00:00+01:00"), Some(T0));
        assert_eq!(parse_iso_utc_ms("2024-03-01T05:30-0430"), Some(T0));
        assert_eq!(parse_iso_utc_ms("2024-03-01 10:00:00.5"), Some(T0 + 500));
        assert_eq!(parse_iso_utc_ms("1970-01-01T00:00:00Z"), Some(0));
        for bad in ["2024-03-01", "2024-13-01T00:00Z", "yesterday", "2024-03-01T10:00:00Zjunk", ""] {
            assert_eq!(parse_iso_utc_ms(bad), None, "{bad}");
        }
        assert_eq!(format_iso_utc(T0), "2024-03-01T10:00:00Z");
        assert_eq!(format_iso_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(format_iso_utc(951_782_400_000), "2000-02-29T00:00:00Z");
    }

    #[test]
    fn readings_land_on_the_grid_with_gaps_kept() {
        // 5-minute readings from 10:00, then a 30-minute gap, then one more reading
        let m = 60_000;
        let e = entries(&[(T0, "100"), (T0 + 5 * m, "110"), (T0 + 10 * m, "120"), (T0 + 40 * m, "200")]);
        let g = run(&e, "[]", Units::Auto).expect("import");
        assert_eq!(g.start_ms, T0);
        assert_eq!(g.len(), 14); // 10:00 … 10:39 every 3 min
        assert_eq!(g.cgm_mg_dl[0], Some(100.0));
        assert_eq!(g.cgm_mg_dl[1], Some(106.0)); // 10:03: 100 + 10·3/5
        assert_eq!(g.cgm_mg_dl[3], Some(118.0)); // 10:09
        assert!(g.cgm_mg_dl[4..].iter().all(Option::is_none), "the gap stays a gap: {:?}", g.cgm_mg_dl);
        assert_eq!(g.report.gap_steps, 10);
        assert_eq!(g.report.units, "mg/dL");
    }

    #[test]
    fn mmol_duplicates_and_order() {
        let m = 60_000;
        let e = entries(&[(T0 + 3 * m, "6.0"), (T0, "5.0"), (T0, "9.9"), (T0 + 6 * m, "7.0")]);
        let g = run(&e, "[]", Units::Auto).expect("import");
        assert_eq!(g.report.units, "mmol/L");
        assert_eq!(g.report.duplicate_readings, 1);
        assert_eq!(g.report.out_of_order, 1);
        let mg = |v: f64| Some(v * MG_DL_PER_MMOL_L);
        assert_eq!(g.cgm_mg_dl, vec![mg(5.0), mg(6.0), mg(7.0)]);
        assert_eq!(run(&e, "[]", Units::MmolL).expect("import").cgm_mg_dl, g.cgm_mg_dl);
        let err = format!("{:#}", run(&e, "[]", Units::MgDl).expect_err("mg/dL forced"));
        assert!(err.contains("looks like mmol/L") && err.contains("--units"), "{err}");
        // non-CGM entries are skipped, not errors
        let mixed = format!(r#"[{{"type":"mbg","mbg":120,"date":{T0}}},{{"sgv":"140","date":{T0}}}]"#);
        let g = run(&mixed, "[]", Units::Auto).expect("import");
        assert_eq!((g.report.skipped_entries, g.cgm_mg_dl[0]), (1, Some(140.0)));
    }

    #[test]
    fn treatments_give_boluses_carbs_and_temp_basals() {
        let m = 60_000;
        let e = entries(&(0..20).map(|k| (T0 + k * 3 * m, "120")).collect::<Vec<_>>());
        let tr = r#"[
          {"eventType":"Meal Bolus","insulin":4.5,"carbs":45,"created_at":"2024-03-01T10:07:00.000Z"},
          {"eventType":"Meal Bolus","insulin":4.5,"carbs":45,"created_at":"2024-03-01T10:07:00.000Z"},
          {"eventType":"Temp Basal","absolute":1.2,"duration":15,"created_at":"2024-03-01T10:30:00Z"},
          {"eventType":"Temp Basal","rate":0.0,"duration":30,"created_at":"2024-03-01T10:36:00Z"},
          {"eventType":"Note","notes":"site change","created_at":"2024-03-01T10:00:00Z"},
          {"eventType":"Correction Bolus","insulin":1,"created_at":"2024-03-01T09:59:00+00:00"},
          {"eventType":"Carb Correction","carbs":15,"created_at":"2024-03-01T10:01:00Z"}
        ]"#;
        let g = run(&e, tr, Units::Auto).expect("import");
        assert_eq!(g.bolus_u[2], 4.5, "one copy of the duplicate, in the 10:06–10:09 step");
        assert_eq!(g.carbs_g[2], 45.0);
        assert_eq!(g.carbs_g[0], 15.0);
        assert_eq!(g.report.duplicate_treatments, 1);
        assert_eq!(g.report.skipped_treatments, 2, "the note and the bolus before the record");
        assert_eq!(g.basal_u_per_h[9], None);
        assert_eq!(g.basal_u_per_h[10..12], [Some(1.2), Some(1.2)]); // 10:30, 10:33
        assert_eq!(g.basal_u_per_h[12..19], [Some(0.0); 7]); // 10:36 … 10:54
        assert_eq!(g.basal_u_per_h[19], Some(0.0));
    }

    #[test]
    fn malformed_records_are_named() {
        let cases = [
            (format!(r#"[{{"sgv":120,"date":{T0}}},{{"sgv":"high","date":{T0}}}]"#), "record 1", "not a number"),
            (r#"[{"sgv":120}]"#.to_owned(), "record 0", "no 'date'"),
            (r#"{"sgv":120}"#.to_owned(), "entries.json", "JSON array"),
            (format!(r#"[{{"sgv":-5,"date":{T0}}}]"#), "record 0", "positive"),
            (format!(r#"[{{"sgv":120,"date":{T0}}},{{"sgv":1200,"date":{T0}}}]"#), "record 1", "above any meter"),
            ("[1,".to_owned(), "entries.json", "not valid JSON"),
        ];
        for (text, place, why) in cases {
            let e = format!("{:#}", parse_entries(&text, "entries.json", Units::Auto).expect_err(&text));
            assert!(e.contains(place) && e.contains(why), "{e}");
        }
        let e = format!(
            "{:#}",
            parse_treatments(r#"[{"insulin":1,"created_at":"tuesday"}]"#, "treatments.json").expect_err("time")
        );
        assert!(e.contains("treatments.json: record 0") && e.contains("tuesday") && e.contains("fix or delete"), "{e}");
        let e = format!(
            "{:#}",
            parse_treatments(r#"[{"insulin":-1,"created_at":"2024-03-01T10:00:00Z"}]"#, "t.json").expect_err("neg")
        );
        assert!(e.contains("negative"), "{e}");
        for (key, v) in [("insulin", 150), ("carbs", 5000), ("absolute", 80)] {
            let t = format!(r#"[{{"{key}":{v},"created_at":"2024-03-01T10:00:00Z"}}]"#);
            let e = format!("{:#}", parse_treatments(&t, "t.json").expect_err(&t));
            assert!(e.contains("record 0") && e.contains(key) && e.contains("more than any"), "{e}");
        }
        // a mmol/L export over the meter's range is refused after the conversion
        let e = format!(
            "{:#}",
            parse_entries(&format!(r#"[{{"sgv":60,"date":{T0}}}]"#), "e.json", Units::MmolL).expect_err("mmol")
        );
        assert!(e.contains("60 mmol/L") && e.contains("above any meter"), "{e}");
    }

    #[test]
    fn a_temp_basal_lasting_forever_is_refused_not_an_overflow() {
        // found by benches/src/fuzz.rs: "duration": 9e99 overflowed the end time
        let t = r#"[{"eventType":"Temp Basal","absolute":0.6,"duration":9e99,"created_at":"2024-03-01T11:00:00Z"}]"#;
        let e = format!("{:#}", parse_treatments(t, "treatments.json").expect_err("refused"));
        assert!(e.contains("treatments.json") && e.contains("record 0") && e.contains("longer than a week"), "{e}");
    }
}
