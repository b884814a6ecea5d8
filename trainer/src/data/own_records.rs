//! A patient's own records as the project's offline dataset (`trainer dataset
//! --nightscout …`): the imported 3-minute grid ([`Import`]) and the therapy settings over
//! time ([`Profiles`]) become transitions in the same format `sim-server generate` writes,
//! the state built by sim-server's own feature code ([`FeatureHistory`], SPEC §3), so a
//! policy learns from a person's history exactly as from the simulator's.
//!
//! - **The action** is the basal the pump delivered over the step: the temp basal running at
//!   the step's start (absolute U/h, or a percent of the schedule, 0 while suspended), else
//!   the scheduled basal of the profile in force (its time zone, switches, percentage and
//!   time shift). Boluses of every kind, SMBs included, are insulin delivered (the insulin
//!   features and IOB), never the action.
//! - **Episodes** are the stretches of consecutive grid times with a CGM value; a gap the
//!   importer could not bridge (readings more than 15 minutes apart) ends one, and each is
//!   listed in the sidecar. A new episode's 4-hour history replays the insulin and carbs
//!   the records hold before it (the pump ran through the CGM gap), the CGM there padded
//!   with the episode's first reading; before the records begin it is padded as the
//!   simulator pads an episode (first reading, scheduled basal).
//! - **Reward** is the Magni reward of the CGM after the step; there is no true BG in real
//!   records, so `bg_mg_dl` is `NaN` ("unknown") and no episode is `terminated`, each ends
//!   `truncated` (the data ends there; bootstrap).
//! - **The action range** is [0, max basal]: `--max-basal`, else Loop's
//!   `loopSettings.maximumBasalRatePerHour` from the profile; a delivered basal above it is
//!   an error naming the time.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use serde_json::json;
use sim_server::dataset::{
    columns, write_private_atomically, CsvTransitionWriter, PatientFile, Row, Sidecar, FORMAT_VERSION,
};
use sim_server::features::{feature_names, FeatureHistory};
use sim_server::risk::magni_reward;

use crate::data::nightscout::{format_iso_utc, import_in, Import, Units, STEP_MS};
use crate::data::profile::{Profiles, Therapy};

/// Steps of history the state looks back over (8 windows of 30 minutes).
const HISTORY_STEPS: usize = 80;

/// The provenance key of the daily-mean carb ratio (g/U) of the profile in force at the
/// first reading (`null` when the profile has none): what `trainer twin` gives the twin's
/// bolus calculator.
pub const PROFILE_CARB_RATIO_KEY: &str = "profile_carb_ratio_g_per_u";
/// Likewise the correction factor (ISF), mg/dL per U.
pub const PROFILE_ISF_KEY: &str = "profile_isf_mg_dl_per_u";
/// The provenance key of the profile's time zone (an IANA name), the clock of the
/// records' local days.
pub const PROFILE_TIMEZONE_KEY: &str = "profile_timezone";

/// The shortest stretch between gaps kept as an episode, transitions (2 hours).
pub const DEFAULT_MIN_EPISODE_STEPS: usize = 40;

/// What the builder needs besides the records.
#[derive(Debug, Clone)]
pub struct BuildOptions {
    /// The name rows carry (a person, not a catalog patient).
    pub patient: String,
    /// Body weight, kg (a state feature; Nightscout holds none).
    pub weight_kg: f64,
    /// Maximum basal, U/h (default: the profile's Loop setting).
    pub max_basal_u_per_h: Option<f64>,
    /// Shortest episode kept, in transitions (shorter stretches between gaps are left out
    /// and listed).
    pub min_episode_steps: usize,
    /// The source files, for the sidecar.
    pub sources: Vec<PathBuf>,
}

/// A gap in the records: no CGM from `from_ms` (inclusive) to `to_ms` (exclusive).
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    /// First grid time without a reading, UTC ms.
    pub from_ms: i64,
    /// First grid time with a reading again, UTC ms.
    pub to_ms: i64,
}

/// What the builder wrote.
#[derive(Debug, Clone)]
pub struct BuildSummary {
    /// The dataset's CSV.
    pub file: PathBuf,
    /// Transitions.
    pub rows: u64,
    /// Episodes.
    pub episodes: u32,
    /// Gaps that split episodes.
    pub gaps: Vec<Gap>,
    /// Stretches shorter than `min_episode_steps`, left out: (start UTC ms, transitions).
    pub short_stretches: Vec<(i64, usize)>,
    /// Action range upper bound, U/min.
    pub action_max_u_per_min: f64,
}

/// The Nightscout exports a dataset is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordFiles {
    /// `/api/v1/entries.json`.
    pub entries: PathBuf,
    /// `/api/v1/treatments.json`.
    pub treatments: PathBuf,
    /// `/api/v1/profile.json`.
    pub profile: PathBuf,
    /// Units of the entries' `sgv`.
    pub units: Units,
}

/// Imports `files` — times without an offset in the profile's time zone, the profile
/// switches from the treatments — and builds the dataset into `out` ([`build_dataset`];
/// `opts.sources` is replaced by the three files), saying on stderr what was imported,
/// which gaps end an episode and which stretches were left out.
pub fn import_and_build(files: &RecordFiles, opts: &BuildOptions, out: &Path) -> anyhow::Result<BuildSummary> {
    if out.join(sim_server::dataset::SIDECAR).exists() {
        bail!("{} already holds a dataset; choose another folder or remove it", out.display());
    }
    let profile_text =
        std::fs::read_to_string(&files.profile).with_context(|| format!("reading {}", files.profile.display()))?;
    let source = files.profile.display().to_string();
    // the time zone for times without an offset comes from the profile; the switches from
    // the treatments
    let tz = Profiles::parse(&profile_text, &source, &[])?.default_tz().clone();
    let import = import_in(&files.entries, Some(&files.treatments), files.units, &tz)?;
    let profiles = Profiles::parse(&profile_text, &source, &import.switches)?;
    let r = &import.report;
    tracing::info!(
        "dataset: imported {} readings ({}; {} duplicates, {} out of order, {} non-CGM entries skipped), {} treatments ({} duplicates, {} skipped), {} profile records, {} profile switches",
        r.readings, r.units, r.duplicate_readings, r.out_of_order, r.skipped_entries, r.treatments,
        r.duplicate_treatments, r.skipped_treatments, profiles.records.len(), profiles.switches.len()
    );
    let opts = BuildOptions {
        sources: vec![files.entries.clone(), files.treatments.clone(), files.profile.clone()],
        ..opts.clone()
    };
    let s = build_dataset(&import, &profiles, &opts, out)?;
    for g in &s.gaps {
        tracing::info!(
            "dataset: gap {} → {} ({} min) ends an episode",
            format_iso_utc(g.from_ms),
            format_iso_utc(g.to_ms),
            (g.to_ms - g.from_ms) / 60_000
        );
    }
    for (t, n) in &s.short_stretches {
        tracing::info!(
            "dataset: left out {n} transitions from {} (shorter than --min-episode-steps)",
            format_iso_utc(*t)
        );
    }
    Ok(s)
}

/// The basal delivered over grid step `k`, U/h.
fn delivered_u_per_h(import: &Import, profiles: &Profiles, k: usize) -> anyhow::Result<f64> {
    let t = import.start_ms + k as i64 * STEP_MS;
    Ok(match (import.basal_u_per_h[k], import.basal_percent[k]) {
        (Some(rate), _) => rate,
        (None, Some(fraction)) => fraction * profiles.scheduled_basal_u_per_h(t)?,
        (None, None) => profiles.scheduled_basal_u_per_h(t)?,
    })
}

/// The pump's maximum basal, U/h: `--max-basal`, else the profile's (Loop's).
fn max_basal_u_per_h(profiles: &Profiles, opts: &BuildOptions) -> anyhow::Result<f64> {
    Ok(match opts.max_basal_u_per_h.or_else(|| profiles.max_basal_u_per_h()) {
        Some(m) if m.is_finite() && m > 0.0 => m,
        Some(m) => bail!("the maximum basal is {m} U/h; it must be a positive number"),
        None => bail!(
            "no maximum basal: the profile has no loopSettings.maximumBasalRatePerHour (Loop's); pass --max-basal U_PER_H (your pump's maximum basal rate)"
        ),
    })
}

/// The stretches of grid steps with a reading, `[a, b]` inclusive, in order.
fn reading_stretches(import: &Import) -> Vec<(usize, usize)> {
    let n = import.len();
    let mut stretches = Vec::new();
    let mut k = 0;
    while k < n {
        if import.cgm_mg_dl[k].is_none() {
            k += 1;
            continue;
        }
        let a = k;
        while k + 1 < n && import.cgm_mg_dl[k + 1].is_some() {
            k += 1;
        }
        stretches.push((a, k));
        k += 1;
    }
    stretches
}

/// The scheduled basal (U/min) at every grid time, as change points `(UTC ms, rate)`: what
/// the offline judge's basal policy gives, and the unit of a policy's departure. A rate
/// above the maximum basal `max_u_per_h` is an error.
fn basal_schedule(import: &Import, profiles: &Profiles, max_u_per_h: f64) -> anyhow::Result<Vec<(i64, f64)>> {
    let action_max = max_u_per_h / 60.0;
    let mut schedule: Vec<(i64, f64)> = Vec::new();
    for k in 0..=import.len() {
        let t = import.start_ms + k as i64 * STEP_MS;
        let rate = profiles.scheduled_basal_u_per_h(t)? / 60.0;
        if rate > action_max * (1.0 + 1e-9) {
            bail!(
                "at {} the profile schedules {:.3} U/h, above the maximum basal {max_u_per_h} U/h; pass the pump's true maximum with --max-basal",
                format_iso_utc(t),
                rate * 60.0
            );
        }
        if schedule.last().is_none_or(|&(_, r)| r != rate) {
            schedule.push((t, rate));
        }
    }
    Ok(schedule)
}

/// What writing the episodes' transitions reads: the grid, the profiles, the options, the
/// maximum basal (U/h) and the patient's mean basal (U/min, feature 20).
struct Episodes<'a> {
    import: &'a Import,
    profiles: &'a Profiles,
    opts: &'a BuildOptions,
    max_u_per_h: f64,
    mean_basal: f64,
}

impl Episodes<'_> {
    /// The basal delivered over step `k` (U/min) and all the insulin of the step (U).
    fn delivered(&self, k: usize) -> anyhow::Result<(f64, f64)> {
        let rate = delivered_u_per_h(self.import, self.profiles, k)? / 60.0;
        Ok((rate, rate * f64::from(sim_server::config::STEP_MINUTES) + self.import.bolus_u[k]))
    }

    /// Writes every stretch in `kept` as one episode of transitions; returns the sum of the
    /// delivered basal over them (U/min), for the mean action.
    fn write(&self, kept: &[&(usize, usize)], writer: &mut CsvTransitionWriter) -> anyhow::Result<f64> {
        let (import, profiles, opts) = (self.import, self.profiles, self.opts);
        let (max_u_per_h, action_max) = (self.max_u_per_h, self.max_u_per_h / 60.0);
        let time = |k: usize| import.start_ms + k as i64 * STEP_MS;
        let mut delivered_sum = 0.0;
        for (episode, &&(a, b)) in kept.iter().enumerate() {
            let cgm = |k: usize| import.cgm_mg_dl[k].expect("a stretch has readings");
            // the 4 hours before the episode: the insulin and carbs the grid holds there (the
            // pump ran through the CGM gap), the episode's first reading where no CGM is known;
            // before the records begin, the simulator's padding (first reading, scheduled basal)
            let history_from = a.saturating_sub(HISTORY_STEPS);
            let pad_basal = profiles.scheduled_basal_u_per_h(time(history_from))? / 60.0;
            let mut h = FeatureHistory::new(cgm(a), pad_basal, opts.weight_kg, self.mean_basal);
            for k in history_from..a {
                let (_, insulin_u) = self.delivered(k)?;
                h.push(insulin_u, import.carbs_g[k], import.cgm_mg_dl[k + 1].unwrap_or(cgm(a)));
            }
            for k in a..b {
                let (rate, insulin_u) = self.delivered(k)?;
                if rate > action_max * (1.0 + 1e-9) {
                    bail!(
                        "at {} the pump delivered {:.3} U/h, above the maximum basal {max_u_per_h} U/h; pass the pump's true maximum with --max-basal",
                        format_iso_utc(time(k)),
                        rate * 60.0
                    );
                }
                let state = h.features();
                h.push(insulin_u, import.carbs_g[k], cgm(k + 1));
                delivered_sum += rate;
                writer.write_row(Row {
                    episode: episode as u32,
                    step: (k - a) as u32,
                    state: &state,
                    action_u_per_min: rate,
                    reward: magni_reward(cgm(k + 1)),
                    next_state: &h.features(),
                    terminated: false,
                    truncated: k + 1 == b,
                    raw: [f64::NAN, cgm(k + 1), import.carbs_g[k], insulin_u, import.bolus_u[k]],
                })?;
            }
        }
        Ok(delivered_sum)
    }
}

/// Builds the dataset into `out` (created owner-only: it holds a person's records).
pub fn build_dataset(
    import: &Import,
    profiles: &Profiles,
    opts: &BuildOptions,
    out: &Path,
) -> anyhow::Result<BuildSummary> {
    if !(opts.weight_kg.is_finite() && (10.0..=300.0).contains(&opts.weight_kg)) {
        bail!("--weight-kg {}: a body weight is 10–300 kg", opts.weight_kg);
    }
    let max_u_per_h = max_basal_u_per_h(profiles, opts)?;
    let action_max = max_u_per_h / 60.0;
    let stretches = Stretches::of(import, opts.min_episode_steps.max(1))?;
    let schedule = basal_schedule(import, profiles, max_u_per_h)?;
    create_private_dir(out)?;
    let file_name = format!("{}.csv", opts.patient.replace(['#', '/', '\\', ' '], "_"));
    let path = out.join(&file_name);
    let mut writer = CsvTransitionWriter::create(&path, &opts.patient)?;
    let first_t = stretches.time(stretches.kept[0].0);
    let before_profiles = (import.start_ms < profiles.records[0].start_ms).then(|| {
        tracing::warn!(
            "dataset: the records begin at {}, before the first profile record ({}); its settings are used for the time before it",
            format_iso_utc(import.start_ms),
            format_iso_utc(profiles.records[0].start_ms)
        );
        format_iso_utc(profiles.records[0].start_ms)
    });
    let (therapy, _, _) = profiles.therapy_at(first_t);
    let mean_basal = therapy.basal.daily_mean() / 60.0;
    let episodes = Episodes { import, profiles, opts, max_u_per_h, mean_basal };
    let kept: Vec<&(usize, usize)> = stretches.kept.iter().collect();
    let delivered_sum = episodes.write(&kept, &mut writer)?;
    let rows = writer.rows;
    let episodes = writer.episodes;
    let digest = writer.finish()?;
    let staged = sim_server::commit::staged_path(&path);
    set_private(&staged)?;
    let file = PatientFile {
        patient: opts.patient.clone(),
        copy: 0,
        file: file_name,
        rows,
        episodes,
        terminated_episodes: 0,
        body_weight_kg: opts.weight_kg,
        basal_u_per_min: mean_basal,
        action_max_u_per_min: action_max,
        mean_action_u_per_min: delivered_sum / rows as f64,
        digest,
    };
    let mut provenance = provenance(import, opts, &stretches, therapy, max_u_per_h, before_profiles);
    provenance[crate::data::dataset::BASAL_SCHEDULE_KEY] =
        schedule.iter().map(|&(ms, rate)| json!([ms, rate])).collect::<serde_json::Value>();
    let sidecar = records_sidecar(file, rows, provenance);
    let text = serde_json::to_string_pretty(&sidecar)? + "\n";
    write_private_atomically(&out.join(sim_server::dataset::SIDECAR), text.as_bytes())?;
    sim_server::commit::finish(std::slice::from_ref(&path))?;
    let short_stretches = stretches.short.iter().map(|&(a, b)| (stretches.time(a), b - a)).collect();
    Ok(BuildSummary {
        file: path,
        rows,
        episodes,
        gaps: stretches.gaps,
        short_stretches,
        action_max_u_per_min: action_max,
    })
}

/// The sidecar of a dataset built from records: one patient file, the pump's delivered
/// basal as the controller.
fn records_sidecar(file: PatientFile, rows: u64, provenance: serde_json::Value) -> Sidecar {
    Sidecar {
        format: "paint-rs transitions".into(),
        format_version: FORMAT_VERSION,
        generator: format!("trainer {} dataset --nightscout", env!("CARGO_PKG_VERSION")),
        controller: "the patient's own pump (delivered basal)".into(),
        seed: 0,
        seed_derivation: "none: real records".into(),
        samples_per_patient: rows,
        step_minutes: sim_server::config::STEP_MINUTES,
        patients: vec![file],
        state_features: feature_names().to_vec(),
        columns: columns(),
        complete: true,
        config: sim_server::SimConfig::default(),
        provenance: Some(provenance),
    }
}

/// The records' stretches of readings without a gap (grid steps `(first, last)`): those
/// long enough to be episodes, the others, and the gaps between them.
struct Stretches {
    start_ms: i64,
    kept: Vec<(usize, usize)>,
    short: Vec<(usize, usize)>,
    gaps: Vec<Gap>,
}

impl Stretches {
    /// Refuses records without one stretch of at least `min_steps` transitions.
    fn of(import: &Import, min_steps: usize) -> anyhow::Result<Self> {
        let all = reading_stretches(import);
        let start_ms = import.start_ms;
        let time = |k: usize| start_ms + k as i64 * STEP_MS;
        let gaps = all.windows(2).map(|w| Gap { from_ms: time(w[0].1 + 1), to_ms: time(w[1].0) }).collect();
        let (kept, short): (Vec<_>, Vec<_>) = all.iter().copied().partition(|&(a, b)| b - a >= min_steps);
        if kept.is_empty() {
            bail!(
                "no stretch of at least {min_steps} transitions ({} min) without a gap in the records",
                min_steps * 3
            );
        }
        Ok(Self { start_ms, kept, short, gaps })
    }

    /// The UTC time of grid step `k`, ms.
    fn time(&self, k: usize) -> i64 {
        self.start_ms + k as i64 * STEP_MS
    }
}

/// The sidecar's account of how the records became the dataset.
fn provenance(
    import: &Import,
    opts: &BuildOptions,
    s: &Stretches,
    therapy: &Therapy,
    max_u_per_h: f64,
    before_profiles: Option<String>,
) -> serde_json::Value {
    let iso = |ms: i64| format_iso_utc(ms);
    let mean_basal = therapy.basal.daily_mean() / 60.0;
    json!({
        "records": opts.sources.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "first_time_utc": iso(s.time(s.kept[0].0)),
        "last_time_utc": iso(s.time(s.kept[s.kept.len() - 1].1)),
        "grid": "3-minute steps from the first reading (UTC); CGM interpolated linearly between readings at most 15 min apart, else a gap",
        "action": "the basal delivered over the step: the temp basal running at its start (absolute U/h, or a percent of the scheduled basal; 0 while suspended), else the scheduled basal of the profile in force (time zone, profile switches, percentage, time shift)",
        "insulin_u": "delivered basal over the step plus every bolus in it (meal, correction, SMB)",
        "bolus_u": "every bolus of the step (meal, correction, SMB)",
        "carbs_g": "carbohydrate entered in treatments during the step",
        "bg_mg_dl": "unknown in real records (NaN)",
        "terminated": "never: no true BG; each episode ends truncated where the records have a gap or end",
        "reward": "Magni reward of the CGM after the step",
        "body_weight_kg": format!("{} (--weight-kg)", opts.weight_kg),
        "mean_basal_u_per_min": format!("{mean_basal} (the daily mean of profile '{}' in force at the first reading)", therapy.name),
        "insulin_curve": "SPEC §3 (Loop's exponential model, peak 55 min, duration 240 min) for IOB, not the profile's DIA",
        "profile_dia_h": therapy.dia_h,
        PROFILE_CARB_RATIO_KEY: therapy.carb_ratio.as_ref().map(|s| s.daily_mean()),
        PROFILE_ISF_KEY: therapy.sensitivity.as_ref().map(|s| s.daily_mean()),
        PROFILE_TIMEZONE_KEY: therapy.timezone,
        "action_max": format!("{max_u_per_h} U/h ({})", if opts.max_basal_u_per_h.is_some() { "--max-basal" } else { "the profile's loopSettings.maximumBasalRatePerHour" }),
        "profile_before_first_record": before_profiles.map(|t| format!("the records begin before the first profile record ({t}); its settings stand for the time before it")),
        "history": "each episode's 4-hour history replays the insulin and carbs of the grid before it (the pump runs through CGM gaps; CGM there is the episode's first reading); before the records begin, the simulator's padding (first reading, scheduled basal)",
        "scheduled_basal": "the scheduled basal (U/min) of the profile in force from each listed grid time (UTC ms) until the next",
        "episode_starts_utc_ms": s.kept.iter().map(|&(a, _)| s.time(a)).collect::<Vec<_>>(),
        "gaps": s.gaps.iter().map(|g| json!({ "from_utc": iso(g.from_ms), "to_utc": iso(g.to_ms), "minutes": (g.to_ms - g.from_ms) / 60_000 })).collect::<Vec<_>>(),
        "short_stretches_left_out": s.short.iter().map(|&(a, b)| json!({ "from_utc": iso(s.time(a)), "transitions": b - a })).collect::<Vec<_>>(),
        "import": import.report,
    })
}

fn create_private_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    set_private_mode(dir, 0o700)
}

fn set_private(path: &Path) -> anyhow::Result<()> {
    set_private_mode(path, 0o600)
}

#[cfg(unix)]
fn set_private_mode(path: &Path, mode: u32) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode))
        .with_context(|| format!("making {} owner-only", path.display()))
}

#[cfg(not(unix))]
fn set_private_mode(_path: &Path, _mode: u32) -> anyhow::Result<()> {
    Ok(())
}
