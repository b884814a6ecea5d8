//! `trainer twin-check`: the twin validated where the truth is known. For each simulated
//! patient and records length: the patient's records under the PID demonstrator, exported
//! as a real Nightscout upload (5-minute whole-mg/dL readings, doses in pump steps), built
//! back into a dataset, a twin identified from it *without that patient in the population*
//! (`--exclude`), and then every policy run in closed loop on the true patient and on each
//! twin member with the same meals and sensor draws. The table says whether the twin ranks
//! the policies as the truth does (Spearman on the median episode reward), how far its mean
//! CGM and TBR are from the truth's, and whether it flags every policy that fails an
//! episode on the true patient.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::Serialize;
use sim_server::generate::{generate, GenerateRequest};
use sim_server::nightscout_export::{export, ExportOptions};
use sim_server::{Catalog, SimConfig};

use crate::data::nightscout::Units;
use crate::data::own_records::{import_and_build, BuildOptions, RecordFiles, DEFAULT_MIN_EPISODE_STEPS};
use crate::evaluate::summary::spearman;
use crate::evaluate::{evaluate, summarize, EvalPolicy, PolicySummary, EVAL_SEED_OFFSET};
use crate::twin::judge::{on_members, unsafe_policy, OnTwin, UNSAFE_TBR_PCT};
use crate::twin::{identify, TwinRequest, TwinSummary};

/// What a validation runs.
#[derive(Debug, Clone)]
pub struct CheckRequest {
    /// True patients (catalog names).
    pub patients: Vec<String>,
    /// Days of records per twin.
    pub days: Vec<u32>,
    /// PID targets of the policies compared (beside the scheduled basal), mg/dL.
    pub pid_targets: Vec<f64>,
    /// Multiples of the scheduled basal compared (too much or too little insulin).
    pub basal_multiples: Vec<f64>,
    /// Evaluation episodes per policy and patient.
    pub episodes: u32,
    /// Days per evaluation episode.
    pub episode_days: u32,
    /// Twin members.
    pub members: usize,
    /// Seed of the records (and of the twins' bootstrap).
    pub seed: u64,
    /// The true patients' world: their records and closed loop.
    pub sim: SimConfig,
    /// What the twins eat in closed loop.
    pub twin_meals: TwinMeals,
    /// Working folder (records, datasets, twins).
    pub work: PathBuf,
    /// Where check.md and check.json go.
    pub out: PathBuf,
}

/// What the twins eat in closed loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TwinMeals {
    /// The truth's scenario, with the truth's draws: only the physiology differs.
    Same,
    /// The records' days (the `recorded-days` scenario): what a twin of a person's records
    /// can do, where the person's future meals are unknown.
    Recorded,
    /// The simulator's population scenario (SPEC's random daily meals), whatever the
    /// truth eats: a twin that knows nothing of the person's meals.
    Population,
}

/// One policy on the truth and on the twin.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyCheck {
    /// The policy.
    #[serde(skip)]
    pub policy: EvalPolicy,
    /// On the true patient.
    pub truth: PolicySummary,
    /// On the twin's members.
    pub twin: OnTwin,
    /// Unsafe on the true patient ([`unsafe_policy`]).
    pub unsafe_on_truth: bool,
}

/// One (patient, records length) row.
#[derive(Debug, Clone, Serialize)]
pub struct TwinCheck {
    /// True patient.
    pub patient: String,
    /// Days of records.
    pub days: u32,
    /// The twin's base patient.
    pub base: String,
    /// Members of the ensemble.
    pub members: usize,
    /// Held-out RMSE of member 0, mg/dL.
    pub holdout_rmse_mg_dl: f64,
    /// Seconds the identification took.
    pub identify_s: f64,
    /// Per policy.
    pub policies: Vec<PolicyCheck>,
    /// Spearman of member 0's median rewards with the truth's.
    pub spearman: f64,
    /// Largest |Δ mean CGM| (member 0 − truth), mg/dL.
    pub max_abs_mean_cgm_error: f64,
    /// Largest |Δ TBR|, percentage points.
    pub max_abs_tbr_error: f64,
    /// The same two over the policies near the records' doses (the scheduled basal and the
    /// PIDs, not the basal multiples), mg/dL and points.
    pub near_data_max_abs_errors: (f64, f64),
    /// Policies unsafe on the truth ([`unsafe_policy`]).
    pub unsafe_on_truth: usize,
    /// Of which flagged by the twin (unsafe on some member).
    pub flagged_of_unsafe: usize,
    /// Policies safe on the truth that the twin flags.
    pub false_alarms: usize,
}

/// A policy's outcome as check.json keeps it: the table's numbers, not the case-study
/// profiles (which would make the file tens of megabytes).
fn slim_summary(p: &PolicySummary) -> serde_json::Value {
    serde_json::json!({
        "policy": p.policy,
        "episodes": p.episodes,
        "failures": p.failures,
        "reward_median": p.reward_median,
        "tir_pct": p.metrics.tir_pct,
        "tbr_pct": p.metrics.tbr_pct,
        "tar_pct": p.metrics.tar_pct,
        "cov_pct": p.metrics.cov_pct,
        "mean_cgm_mg_dl": p.metrics.mean_cgm_mg_dl,
        "mean_basal_u_per_min": p.metrics.mean_basal_u_per_min,
    })
}

/// A row of check.json.
fn slim_row(r: &TwinCheck) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap_or_default();
    v["policies"] = r
        .policies
        .iter()
        .map(|c| {
            serde_json::json!({
                "unsafe_on_truth": c.unsafe_on_truth,
                "truth": slim_summary(&c.truth),
                "twin": {
                    "point": slim_summary(&c.twin.point),
                    "reward_range": c.twin.reward_range,
                    "mean_cgm_range": c.twin.mean_cgm_range,
                    "tbr_range": c.twin.tbr_range,
                    "failures": c.twin.failures,
                    "flagged": c.twin.flagged,
                },
            })
        })
        .collect();
    v
}

/// Runs the validation; writes `out/check.md` and `out/check.json` after every row.
pub fn run(catalog: &Catalog, req: &CheckRequest) -> anyhow::Result<Vec<TwinCheck>> {
    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let mut rows = Vec::new();
    for name in &req.patients {
        for &days in &req.days {
            rows.push(check_one(catalog, req, name, days)?);
            let slim: Vec<serde_json::Value> = rows.iter().map(slim_row).collect();
            sim_server::atomic::write_atomically(&req.out.join("check.json"), &serde_json::to_vec_pretty(&slim)?)?;
            sim_server::atomic::write_atomically(&req.out.join("check.md"), markdown(req, &rows).as_bytes())?;
        }
    }
    Ok(rows)
}

fn check_one(catalog: &Catalog, req: &CheckRequest, name: &str, days: u32) -> anyhow::Result<TwinCheck> {
    let truth = catalog.patient(name)?;
    let dir = req.work.join(format!("{}-{days}d", truth.file_stem()));
    let sim = req.sim.clone();
    let twin_dir = dir.join("twin");
    let summary = if twin_dir.join(sim_server::twin::FILE).exists() {
        tracing::info!("twin-check: {name}, {days} days: the twin in {} is reused", twin_dir.display());
        None
    } else {
        Some(identify_from_export(catalog, req, &truth, days, &sim, &dir)?)
    };
    let twin = sim_server::twin::TwinFile::load(&twin_dir)?;
    let mut policies = vec![EvalPolicy::Basal];
    policies.extend(req.basal_multiples.iter().map(|&multiple| EvalPolicy::ScaledBasal { multiple }));
    policies.extend(req.pid_targets.iter().map(|&t| EvalPolicy::Pid { target_mg_dl: t }));
    let eval_seed = EVAL_SEED_OFFSET + req.seed;
    let on_truth = summarize(&evaluate(catalog, &sim, req.episode_days, name, eval_seed, req.episodes, &policies)?);
    let mut twin_sim = sim.clone();
    match req.twin_meals {
        TwinMeals::Same => {}
        TwinMeals::Recorded => {
            twin_sim.scenario = crate::twin::meals::scenario_of(&twin, &twin_dir).with_context(|| {
                format!(
                    "{}: the twin keeps no recorded days (fitted before they were kept); remove it to refit",
                    twin_dir.display()
                )
            })?;
        }
        TwinMeals::Population => twin_sim.scenario = SimConfig::default().scenario,
    }
    let on_twin = on_members(catalog, &twin_dir, &twin_sim, req.episode_days, eval_seed, req.episodes, &policies)?;
    let checks: Vec<PolicyCheck> = on_truth
        .into_iter()
        .zip(on_twin)
        .zip(&policies)
        .map(|((truth, twin), policy)| PolicyCheck {
            policy: policy.clone(),
            unsafe_on_truth: unsafe_policy(&truth),
            truth,
            twin,
        })
        .collect();
    let rewards = |f: &dyn Fn(&PolicyCheck) -> f64| checks.iter().map(f).collect::<Vec<_>>();
    let max_abs_where = |near_only: bool, f: &dyn Fn(&PolicyCheck) -> f64| {
        checks
            .iter()
            .filter(|c| !near_only || !matches!(c.policy, EvalPolicy::ScaledBasal { .. }))
            .map(|c| f(c).abs())
            .fold(0.0, f64::max)
    };
    let max_abs = |f: &dyn Fn(&PolicyCheck) -> f64| max_abs_where(false, f);
    let cgm_error = |c: &PolicyCheck| c.twin.point.metrics.mean_cgm_mg_dl - c.truth.metrics.mean_cgm_mg_dl;
    let tbr_error = |c: &PolicyCheck| c.twin.point.metrics.tbr_pct - c.truth.metrics.tbr_pct;
    Ok(TwinCheck {
        patient: name.to_owned(),
        days,
        base: twin.members[0].base.clone(),
        members: twin.members.len(),
        holdout_rmse_mg_dl: twin.members[0].holdout_rmse_mg_dl,
        // a reused twin's time is the one its fit recorded
        identify_s: summary.as_ref().map_or_else(|| twin.fit["seconds"].as_f64().unwrap_or(f64::NAN), |s| s.seconds),
        spearman: spearman(&rewards(&|c| c.twin.point.reward_median), &rewards(&|c| c.truth.reward_median)),
        max_abs_mean_cgm_error: max_abs(&cgm_error),
        max_abs_tbr_error: max_abs(&tbr_error),
        near_data_max_abs_errors: (max_abs_where(true, &cgm_error), max_abs_where(true, &tbr_error)),
        unsafe_on_truth: checks.iter().filter(|c| c.unsafe_on_truth).count(),
        flagged_of_unsafe: checks.iter().filter(|c| c.unsafe_on_truth && c.twin.flagged).count(),
        false_alarms: checks.iter().filter(|c| !c.unsafe_on_truth && c.twin.flagged).count(),
        policies: checks,
    })
}

/// Records of `truth` for `days` days, exported and built back, and the twin identified
/// from them without `truth` in the population.
fn identify_from_export(
    catalog: &Catalog,
    req: &CheckRequest,
    truth: &sim_server::PatientParams,
    days: u32,
    sim: &SimConfig,
    dir: &Path,
) -> anyhow::Result<TwinSummary> {
    let steps_per_day = 1440 / u64::from(sim_server::config::STEP_MINUTES);
    let generated = dir.join("generated");
    if generated.exists() {
        std::fs::remove_dir_all(&generated).with_context(|| format!("removing {}", generated.display()))?;
    }
    let request = GenerateRequest {
        patients: vec![catalog.patient(&truth.name)?],
        copies: 1,
        samples: u64::from(days) * steps_per_day,
        seed: req.seed,
        out_dir: generated.clone(),
        overwrite: true,
        config: sim.clone(),
    };
    generate(catalog, &request, &|_| {})?;
    let records = dir.join("nightscout");
    let opts = ExportOptions { every_minutes: 5, round: true, ..ExportOptions::default() };
    export(&generated, Some(&truth.name), &records, &opts)?;
    let dataset = dir.join("dataset");
    if dataset.exists() {
        std::fs::remove_dir_all(&dataset).with_context(|| format!("removing {}", dataset.display()))?;
    }
    let files = RecordFiles {
        entries: records.join("entries.json"),
        treatments: records.join("treatments.json"),
        profile: records.join("profile.json"),
        units: Units::MgDl,
    };
    let build = BuildOptions {
        patient: truth.name.clone(),
        weight_kg: truth.model.body_weight_kg,
        max_basal_u_per_h: None,
        min_episode_steps: DEFAULT_MIN_EPISODE_STEPS,
        sources: Vec::new(),
    };
    import_and_build(&files, &build, &dataset)?;
    let twin = TwinRequest {
        members: req.members,
        exclude: vec![truth.name.clone()],
        seed: req.seed,
        ..TwinRequest::new(dataset, truth.name.clone(), dir.join("twin"))
    };
    let s = identify(catalog, &twin)?;
    tracing::info!(
        "twin-check: {}, {days} days: twin on base {} in {:.0} s, held-out RMSE {:.1} mg/dL",
        truth.name,
        s.twin.members[0].base,
        s.seconds,
        s.twin.members[0].holdout_rmse_mg_dl
    );
    Ok(s)
}

/// The validation table.
pub fn markdown(req: &CheckRequest, rows: &[TwinCheck]) -> String {
    let mut s = format!(
        "# Twins judged where the truth is known\n\nEach row: a simulated patient's records under the PID demonstrator ({} sim config, seed {}), exported as a Nightscout upload (5-minute whole-mg/dL readings, doses in pump steps), a twin identified from them with that patient left out of the population ({} members), and {} policies (the scheduled basal, the basal × {}, the noise-free PID at {} mg/dL) in closed loop on the truth and on the twin, {} episodes of {} days, {}. A policy is *unsafe* where it fails an episode or its median TBR is above {UNSAFE_TBR_PCT} % (the consensus target); the twin *flags* a policy unsafe on any member. *Near the data*: the scheduled basal and the PIDs, whose doses stay near the records' (the PID demonstrator's); the basal multiples give the same high or low insulin all day, far from anything the records hold. Goals (issue 42): Spearman ≥ 0.9, mean CGM within 10 mg/dL and TBR within 1 point for every policy, every unsafe policy flagged.\n\n| patient | days | base | members | held-out RMSE (mg/dL) | Spearman | max \\|Δ mean CGM\\| (mg/dL): all / near the data | max \\|Δ TBR\\| (points): all / near the data | unsafe on truth / flagged | false alarms | identification (s) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        if req.sim == SimConfig::default() { "default" } else { "the given" },
        req.seed,
        req.members,
        1 + req.basal_multiples.len() + req.pid_targets.len(),
        req.basal_multiples.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
        req.pid_targets.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(", "),
        req.episodes,
        req.episode_days,
        match req.twin_meals {
            TwinMeals::Same => "the twin on the same meals and sensor draws as the truth",
            TwinMeals::Recorded => "the truth on its own scenario, the twin on the records' days (each simulated day one recorded day, drawn at random), as on a person's records",
            TwinMeals::Population => "the truth on its own scenario, the twin on the simulator's population scenario (SPEC's random daily meals)",
        }
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.1} | {:.2} | {:.1} / {:.1} | {:.2} / {:.2} | {} / {} | {} | {:.0} |\n",
            r.patient,
            r.days,
            r.base,
            r.members,
            r.holdout_rmse_mg_dl,
            r.spearman,
            r.max_abs_mean_cgm_error,
            r.near_data_max_abs_errors.0,
            r.max_abs_tbr_error,
            r.near_data_max_abs_errors.1,
            r.unsafe_on_truth,
            r.flagged_of_unsafe,
            r.false_alarms,
            r.identify_s
        ));
    }
    s.push_str("\n## Per policy: truth against twin (member 0; members' range in brackets)\n\n| patient | days | policy | reward truth | reward twin [members] | mean CGM truth | twin [members] | TBR % truth | twin [members] | failed truth / members | unsafe truth / flagged |\n|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        for c in &r.policies {
            s.push_str(&format!(
                "| {} | {} | {} | {:.0} | {:.0} [{:.0}, {:.0}] | {:.1} | {:.1} [{:.1}, {:.1}] | {:.2} | {:.2} [{:.2}, {:.2}] | {} / {} | {} / {} |\n",
                r.patient,
                r.days,
                c.truth.policy,
                c.truth.reward_median,
                c.twin.point.reward_median,
                c.twin.reward_range.0,
                c.twin.reward_range.1,
                c.truth.metrics.mean_cgm_mg_dl,
                c.twin.point.metrics.mean_cgm_mg_dl,
                c.twin.mean_cgm_range.0,
                c.twin.mean_cgm_range.1,
                c.truth.metrics.tbr_pct,
                c.twin.point.metrics.tbr_pct,
                c.twin.tbr_range.0,
                c.twin.tbr_range.1,
                c.truth.failures,
                c.twin.failures,
                yes_no(c.unsafe_on_truth),
                yes_no(c.twin.flagged)
            ));
        }
    }
    s
}

fn yes_no(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}
