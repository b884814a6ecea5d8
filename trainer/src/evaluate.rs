//! Closed-loop evaluation (SPEC §7): each policy sets the basal every step while the
//! patient's bolus calculator doses meals; `episodes` ten-day episodes per patient on an
//! evaluation seed disjoint from the data's, and the same meal, sensor and bolus draws for
//! every policy compared (common random numbers: same run seed, patient, copy and episode
//! give the same streams). Reports the paper's episode reward (Σ −Magni over the episode's
//! 4,800 steps; an episode that fails early counts its remaining steps at the terminal
//! step's risk, so failing is never rewarded), failures, and the consensus metrics.

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use controller::checkpoint::Checkpoint;
use rayon::prelude::*;
use serde::Serialize;
use sim_server::config::{DemonstratorConfig, SimConfig};
use sim_server::controller::{BasalController, Observation};
use sim_server::demonstrator::PidDemonstrator;
use sim_server::metrics::glycemic_metrics;
use sim_server::rng::SlotSeed;
use sim_server::virtual_patient::{VirtualPatient, World};
use sim_server::{Catalog, PatientParams};

/// Added to the training seed to get the evaluation run seed (data seeds are small
/// integers; the evaluator refuses a collision with the dataset's seed).
pub const EVAL_SEED_OFFSET: u64 = 0x5EED_0000_0000;

/// A policy under evaluation.
#[derive(Debug, Clone)]
pub enum EvalPolicy {
    /// The noise-free PID benchmark with this target (SPEC §7).
    Pid {
        /// Target, mg/dL.
        target_mg_dl: f64,
    },
    /// The scheduled basal.
    Basal,
    /// A trained actor.
    Checkpoint {
        /// Name in the report.
        name: String,
        /// The policy.
        checkpoint: Arc<Checkpoint>,
    },
}

impl EvalPolicy {
    /// Name in the report.
    pub fn name(&self) -> String {
        match self {
            Self::Pid { target_mg_dl } => format!("pid-{target_mg_dl}"),
            Self::Basal => "basal".into(),
            Self::Checkpoint { name, .. } => name.clone(),
        }
    }
}

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Policy name.
    pub policy: String,
    /// Patient.
    pub patient: String,
    /// Evaluation run seed.
    pub eval_seed: u64,
    /// Episode.
    pub episode: u32,
    /// Steps run.
    pub steps: u32,
    /// Ended early (BG out of bounds).
    pub failed: bool,
    /// The paper's reward.
    pub reward: f64,
    /// TIR 70–180, %.
    pub tir_pct: f64,
    /// TBR < 70, %.
    pub tbr_pct: f64,
    /// TAR > 180, %.
    pub tar_pct: f64,
    /// CoV, %.
    pub cov_pct: f64,
    /// Mean CGM, mg/dL.
    pub mean_bg_mg_dl: f64,
    /// Mean basal action, U/min.
    pub mean_basal_u_per_min: f64,
    /// Case-study metrics around meals and compression lows.
    pub case: CaseMetrics,
}

/// Steps in the windows of the case-study metrics (3-minute steps).
pub mod windows {
    /// Before a meal: the 2 h the meal preference rewards insulin in.
    pub const PRE_MEAL: usize = 40;
    /// After a meal's start: the post-prandial 2 h.
    pub const POST_MEAL: usize = 40;
    /// A compression-low onset needs 1 h without a jump before it.
    pub const COMPRESSION_GAP: usize = 20;
    /// After a compression-low onset: the hour the insulin dose is read over.
    pub const POST_COMPRESSION_DOSE: usize = 20;
    /// After a compression-low onset: the 8 h the CoV is read over (the paper's).
    pub const POST_COMPRESSION_COV: usize = 160;
    /// A jump between consecutive readings that marks a compression low, mg/dL (SPEC §4's comp(t)).
    pub const JUMP_MG_DL: f64 = 15.0;
}

/// The case studies' metrics of one episode (`None` where the episode has no such event).
/// Meals start at the first step with announced carbs; a compression low starts at a jump of
/// more than 15 mg/dL between consecutive CGM readings (the comp(t) the patient labels) with
/// no jump in the hour before.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CaseMetrics {
    /// Meals.
    pub meals: usize,
    /// TIR 70–180 in the 2 h after each meal's start (pooled), %.
    pub post_meal_tir_pct: Option<f64>,
    /// Mean basal in the 2 h before each meal, U/min.
    pub pre_meal_basal_u_per_min: Option<f64>,
    /// Mean basal in the 2 h after each meal's start, U/min.
    pub post_meal_basal_u_per_min: Option<f64>,
    /// Compression-low onsets seen on the CGM.
    pub compressions: usize,
    /// Mean basal in the hour after each onset, U/min.
    pub post_compression_basal_u_per_min: Option<f64>,
    /// Mean over onsets of the CoV of the CGM in the 8 h after each, %.
    pub post_compression_cov_pct: Option<f64>,
    /// CGM and basal from 2 h before to 3 h after each meal's start.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meal_profile: Option<EventProfile>,
    /// CGM and basal from 1 h before to 8 h after each compression-low onset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compression_profile: Option<EventProfile>,
}

impl CaseMetrics {
    /// The CSV columns of the metrics after `meals`, as evaluation.csv and trials.csv
    /// write them.
    pub const CSV_COLUMNS: [&'static str; 6] = [
        "post_meal_tir_pct",
        "pre_meal_basal_u_per_min",
        "post_meal_basal_u_per_min",
        "compressions",
        "post_compression_basal_u_per_min",
        "post_compression_cov_pct",
    ];

    /// The cells of `CSV_COLUMNS` (empty where the episode had no such event).
    pub fn csv_cells(&self) -> [String; 6] {
        let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
        [
            opt(self.post_meal_tir_pct),
            opt(self.pre_meal_basal_u_per_min),
            opt(self.post_meal_basal_u_per_min),
            self.compressions.to_string(),
            opt(self.post_compression_basal_u_per_min),
            opt(self.post_compression_cov_pct),
        ]
    }
}

/// CGM and basal aligned on events: per offset from the event, the count, sum and sum of
/// squares (so profiles of several episodes and trials pool exactly).
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct EventProfile {
    /// Offset of the first entry from the event, steps (negative: before it).
    pub first_offset_steps: i32,
    /// Events seen at each offset.
    pub n: Vec<u32>,
    /// Σ CGM, mg/dL.
    pub cgm_sum: Vec<f64>,
    /// Σ CGM².
    pub cgm_sumsq: Vec<f64>,
    /// Σ basal, U/min.
    pub basal_sum: Vec<f64>,
    /// Σ basal².
    pub basal_sumsq: Vec<f64>,
}

impl EventProfile {
    /// The profile of `events` over offsets `first..first + len`; `None` without events.
    pub fn of(events: &[usize], first: i32, len: usize, cgm: &[f64], basal: &[f64]) -> Option<Self> {
        if events.is_empty() {
            return None;
        }
        let mut p = Self {
            first_offset_steps: first,
            n: vec![0; len],
            cgm_sum: vec![0.0; len],
            cgm_sumsq: vec![0.0; len],
            basal_sum: vec![0.0; len],
            basal_sumsq: vec![0.0; len],
        };
        for &e in events {
            for k in 0..len {
                let t = e as i64 + i64::from(first) + k as i64;
                if t < 0 || t as usize >= cgm.len().min(basal.len()) {
                    continue;
                }
                let (g, b) = (cgm[t as usize], basal[t as usize]);
                p.n[k] += 1;
                p.cgm_sum[k] += g;
                p.cgm_sumsq[k] += g * g;
                p.basal_sum[k] += b;
                p.basal_sumsq[k] += b * b;
            }
        }
        Some(p)
    }

    /// Pools `other` into `self` (same offsets).
    pub fn merge(&mut self, other: &Self) {
        if self.n.is_empty() {
            *self = other.clone();
            return;
        }
        for k in 0..self.n.len().min(other.n.len()) {
            self.n[k] += other.n[k];
            self.cgm_sum[k] += other.cgm_sum[k];
            self.cgm_sumsq[k] += other.cgm_sumsq[k];
            self.basal_sum[k] += other.basal_sum[k];
            self.basal_sumsq[k] += other.basal_sumsq[k];
        }
    }

    /// (minutes from the event, mean, standard error) of the CGM (`basal` false) or basal.
    pub fn mean_se(&self, basal: bool) -> Vec<(f64, f64, f64)> {
        let (sum, sumsq) = if basal { (&self.basal_sum, &self.basal_sumsq) } else { (&self.cgm_sum, &self.cgm_sumsq) };
        (0..self.n.len())
            .filter(|&k| self.n[k] > 0)
            .map(|k| {
                let n = f64::from(self.n[k]);
                let m = sum[k] / n;
                let var = (sumsq[k] / n - m * m).max(0.0) * n / (n - 1.0).max(1.0);
                (3.0 * f64::from(self.first_offset_steps + k as i32), m, (var / n).sqrt())
            })
            .collect()
    }
}

/// Pools the profiles of `items`.
pub fn pool_profiles<'a>(items: impl Iterator<Item = &'a EventProfile>) -> Option<EventProfile> {
    items.fold(None, |acc: Option<EventProfile>, p| {
        let mut a = acc.unwrap_or_default();
        a.merge(p);
        Some(a)
    })
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, sum) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x));
    (n > 0).then(|| sum / n as f64)
}

/// The case-study metrics of one episode's per-step CGM (after the step), basal and carbs.
pub fn case_metrics(cgm: &[f64], basal: &[f64], carbs: &[f64]) -> CaseMetrics {
    use windows::*;
    let n = cgm.len().min(basal.len()).min(carbs.len());
    let meals: Vec<usize> = (0..n).filter(|&t| carbs[t] > 0.0 && (t == 0 || carbs[t - 1] <= 0.0)).collect();
    let after = |t: usize, len: usize| t..(t + len).min(n);
    let before = |t: usize, len: usize| t.saturating_sub(len)..t;
    let post_meal: Vec<usize> = meals.iter().flat_map(|&t| after(t, POST_MEAL)).collect();
    let jump: Vec<bool> = (0..n).map(|t| t > 0 && (cgm[t] - cgm[t - 1]).abs() > JUMP_MG_DL).collect();
    let onsets: Vec<usize> =
        (0..n).filter(|&t| jump[t] && !jump[t.saturating_sub(COMPRESSION_GAP)..t].iter().any(|&j| j)).collect();
    CaseMetrics {
        meals: meals.len(),
        post_meal_tir_pct: mean(post_meal.iter().map(|&t| if (70.0..=180.0).contains(&cgm[t]) { 100.0 } else { 0.0 })),
        pre_meal_basal_u_per_min: mean(meals.iter().flat_map(|&t| before(t, PRE_MEAL)).map(|t| basal[t])),
        post_meal_basal_u_per_min: mean(post_meal.iter().map(|&t| basal[t])),
        compressions: onsets.len(),
        post_compression_basal_u_per_min: mean(
            onsets.iter().flat_map(|&t| after(t, POST_COMPRESSION_DOSE)).map(|t| basal[t]),
        ),
        post_compression_cov_pct: mean(
            onsets.iter().filter_map(|&t| glycemic_metrics(&cgm[after(t, POST_COMPRESSION_COV)])).map(|m| m.cov_pct),
        ),
        meal_profile: EventProfile::of(&meals, -(PRE_MEAL as i32), PRE_MEAL + 60, cgm, basal),
        compression_profile: EventProfile::of(
            &onsets,
            -(COMPRESSION_GAP as i32),
            COMPRESSION_GAP + POST_COMPRESSION_COV,
            cgm,
            basal,
        ),
    }
}

struct CheckpointController(Arc<Checkpoint>);

impl BasalController for CheckpointController {
    fn act(&mut self, o: &Observation) -> f64 {
        self.0.act_u_per_min(&o.state)
    }
    fn name(&self) -> &'static str {
        "checkpoint"
    }
}

struct Fixed(f64);

impl BasalController for Fixed {
    fn act(&mut self, _o: &Observation) -> f64 {
        self.0
    }
    fn name(&self) -> &'static str {
        "basal"
    }
}

/// The paper's episode reward: Σ of the step rewards (−Magni risk), and for an episode
/// that failed early its remaining steps at the last step's reward.
pub fn episode_reward(step_rewards: &[f64], total_steps: u32, failed: bool) -> f64 {
    let sum: f64 = step_rewards.iter().sum();
    match step_rewards.last() {
        Some(&last) if failed => sum + f64::from(total_steps.saturating_sub(step_rewards.len() as u32)) * last,
        _ => sum,
    }
}

/// Runs one episode of `policy`.
fn episode(
    world: &Arc<World>,
    patient: &Arc<PatientParams>,
    seed: SlotSeed,
    e: u32,
    policy: &EvalPolicy,
) -> sim_server::Result<EpisodeResult> {
    let mut vp = VirtualPatient::new(0, Arc::clone(patient), seed, Arc::clone(world));
    vp.start_episode(e);
    let mut controller: Box<dyn BasalController> = match policy {
        EvalPolicy::Pid { target_mg_dl } => Box::new(PidDemonstrator::new(
            &DemonstratorConfig::benchmark(*target_mg_dl),
            patient,
            seed,
            vp.action_max_u_per_min(),
        )),
        EvalPolicy::Basal => Box::new(Fixed(patient.basal_u_per_min())),
        EvalPolicy::Checkpoint { checkpoint, .. } => Box::new(CheckpointController(Arc::clone(checkpoint))),
    };
    let total = world.config.episode.steps();
    let (mut cgm, mut rewards, mut failed) = (Vec::with_capacity(total as usize), Vec::new(), false);
    let (mut basal, mut carbs) = (Vec::with_capacity(total as usize), Vec::with_capacity(total as usize));
    let mut steps = 0;
    loop {
        let dose = controller.act(&vp.observation());
        let t = vp.step(dose)?;
        steps += 1;
        cgm.push(t.cgm_mg_dl);
        rewards.push(t.reward);
        basal.push(t.action_u_per_min);
        carbs.push(t.carbs_g);
        if t.terminated {
            failed = true;
            break;
        }
        if t.truncated {
            break;
        }
    }
    let reward = episode_reward(&rewards, total, failed);
    let m = glycemic_metrics(&cgm).expect("an episode has at least one reading");
    Ok(EpisodeResult {
        policy: policy.name(),
        patient: patient.name.clone(),
        eval_seed: seed.run_seed,
        episode: e,
        steps,
        failed,
        reward,
        tir_pct: m.tir_70_180_pct,
        tbr_pct: m.tbr_below_70_pct,
        tar_pct: m.tar_above_180_pct,
        cov_pct: m.cov_pct,
        mean_bg_mg_dl: m.mean_mg_dl,
        mean_basal_u_per_min: basal.iter().sum::<f64>() / f64::from(steps),
        case: case_metrics(&cgm, &basal, &carbs),
    })
}

/// Evaluates every policy on `episodes` episodes of `patient` (in parallel; the results do
/// not depend on the thread count). `sim` is the data's config; its episode length is set
/// to `days`.
pub fn evaluate(
    catalog: &Catalog,
    sim: &SimConfig,
    days: u32,
    patient: &str,
    eval_seed: u64,
    episodes: u32,
    policies: &[EvalPolicy],
) -> anyhow::Result<Vec<EpisodeResult>> {
    let p = catalog.patient(patient)?;
    let mut config = sim.clone();
    config.episode.days = days;
    let world = Arc::new(World::new(catalog, config)?);
    let action_max = world.config.features.action_max_u_per_min(p.basal_u_per_min(), world.pump.max_basal_u_per_min());
    for policy in policies {
        if let EvalPolicy::Checkpoint { checkpoint, name } = policy {
            checkpoint.check_matches(Path::new(name), "the evaluation", &p.name, action_max)?;
        }
    }
    let seed = SlotSeed { run_seed: eval_seed, patient_index: p.index, copy: 0 };
    let jobs: Vec<(usize, u32)> = (0..policies.len()).flat_map(|k| (0..episodes).map(move |e| (k, e))).collect();
    Ok(jobs
        .par_iter()
        .map(|&(k, e)| episode(&world, &p, seed, e, &policies[k]))
        .collect::<sim_server::Result<Vec<_>>>()?)
}

/// Median of `v` (NaN when empty).
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One policy's summary over its episodes.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct PolicySummary {
    /// Policy.
    pub policy: String,
    /// Episodes.
    pub episodes: usize,
    /// Failed episodes.
    pub failures: usize,
    /// Median reward.
    pub reward_median: f64,
    /// Lowest and highest reward.
    pub reward_min: f64,
    /// Highest reward.
    pub reward_max: f64,
    /// Median TIR, %.
    pub tir_pct: f64,
    /// Median TBR, %.
    pub tbr_pct: f64,
    /// Median TAR, %.
    pub tar_pct: f64,
    /// Median CoV, %.
    pub cov_pct: f64,
    /// Median mean BG, mg/dL.
    pub mean_bg_mg_dl: f64,
    /// Median mean basal, U/min.
    pub mean_basal_u_per_min: f64,
    /// Medians over the episodes that have the events (counts: totals).
    #[serde(flatten)]
    pub case: CaseMetrics,
}

/// Summaries per policy, in first-seen order.
pub fn summarize(results: &[EpisodeResult]) -> Vec<PolicySummary> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.policy.as_str()) {
            names.push(&r.policy);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let rs: Vec<&EpisodeResult> = results.iter().filter(|r| r.policy == name).collect();
            let col = |f: fn(&EpisodeResult) -> f64| median(&mut rs.iter().map(|r| f(r)).collect::<Vec<_>>());
            PolicySummary {
                policy: name.to_string(),
                episodes: rs.len(),
                failures: rs.iter().filter(|r| r.failed).count(),
                reward_median: col(|r| r.reward),
                reward_min: rs.iter().map(|r| r.reward).fold(f64::INFINITY, f64::min),
                reward_max: rs.iter().map(|r| r.reward).fold(f64::NEG_INFINITY, f64::max),
                tir_pct: col(|r| r.tir_pct),
                tbr_pct: col(|r| r.tbr_pct),
                tar_pct: col(|r| r.tar_pct),
                cov_pct: col(|r| r.cov_pct),
                mean_bg_mg_dl: col(|r| r.mean_bg_mg_dl),
                mean_basal_u_per_min: col(|r| r.mean_basal_u_per_min),
                case: summarize_case(&rs),
            }
        })
        .collect()
}

fn summarize_case(rs: &[&EpisodeResult]) -> CaseMetrics {
    let col = |f: fn(&CaseMetrics) -> Option<f64>| {
        let mut v: Vec<f64> = rs.iter().filter_map(|r| f(&r.case)).collect();
        (!v.is_empty()).then(|| median(&mut v))
    };
    CaseMetrics {
        meals: rs.iter().map(|r| r.case.meals).sum(),
        post_meal_tir_pct: col(|c| c.post_meal_tir_pct),
        pre_meal_basal_u_per_min: col(|c| c.pre_meal_basal_u_per_min),
        post_meal_basal_u_per_min: col(|c| c.post_meal_basal_u_per_min),
        compressions: rs.iter().map(|r| r.case.compressions).sum(),
        post_compression_basal_u_per_min: col(|c| c.post_compression_basal_u_per_min),
        post_compression_cov_pct: col(|c| c.post_compression_cov_pct),
        meal_profile: pool_profiles(rs.iter().filter_map(|r| r.case.meal_profile.as_ref())),
        compression_profile: pool_profiles(rs.iter().filter_map(|r| r.case.compression_profile.as_ref())),
    }
}

/// The Markdown table of `summaries`.
pub fn markdown(title: &str, summaries: &[PolicySummary]) -> String {
    let mut s = format!("## {title}\n\nMedians over episodes; reward = Σ −Magni risk over the episode (a failed episode counts its remaining steps at the terminal risk).\n\n");
    s.push_str("| policy | episodes | failures | reward (median) | reward (min … max) | TIR % | TBR % | TAR % | CoV % | mean BG | mean basal U/min |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for p in summaries {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.0} | {:.0} … {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.4} |",
            p.policy,
            p.episodes,
            p.failures,
            p.reward_median,
            p.reward_min,
            p.reward_max,
            p.tir_pct,
            p.tbr_pct,
            p.tar_pct,
            p.cov_pct,
            p.mean_bg_mg_dl,
            p.mean_basal_u_per_min
        );
    }
    s
}

/// Writes `evaluation.csv` (one row per episode) and `evaluation.md` into `dir`.
pub fn write_report(dir: &Path, title: &str, results: &[EpisodeResult]) -> anyhow::Result<Vec<PolicySummary>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    let head = [
        "policy",
        "patient",
        "eval_seed",
        "episode",
        "steps",
        "failed",
        "reward",
        "tir_pct",
        "tbr_pct",
        "tar_pct",
        "cov_pct",
        "mean_bg_mg_dl",
        "mean_basal_u_per_min",
        "meals",
    ];
    w.write_record(head.into_iter().chain(CaseMetrics::CSV_COLUMNS))?;
    for r in results {
        let cells = [
            r.policy.clone(),
            r.patient.clone(),
            r.eval_seed.to_string(),
            r.episode.to_string(),
            r.steps.to_string(),
            r.failed.to_string(),
            r.reward.to_string(),
            r.tir_pct.to_string(),
            r.tbr_pct.to_string(),
            r.tar_pct.to_string(),
            r.cov_pct.to_string(),
            r.mean_bg_mg_dl.to_string(),
            r.mean_basal_u_per_min.to_string(),
            r.case.meals.to_string(),
        ];
        w.write_record(cells.into_iter().chain(r.case.csv_cells()))?;
    }
    let bytes = w.into_inner().context("writing the evaluation CSV")?;
    sim_server::dataset::write_atomically(&dir.join("evaluation.csv"), &bytes)?;
    let summaries = summarize(results);
    sim_server::dataset::write_atomically(&dir.join("evaluation.md"), markdown(title, &summaries).as_bytes())?;
    Ok(summaries)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn case_metrics_follow_their_windows() {
        use windows::*;
        let n = 500;
        let mut cgm = vec![120.0; n];
        let mut basal = vec![0.02; n];
        let mut carbs = vec![0.0; n];
        // a meal announced over steps 100-101; 2 h before it basal 0.03; after it BG rises
        // by 10 a step to 220 and falls back (7 steps above 180, no 15 mg/dL jump)
        carbs[100] = 30.0;
        carbs[101] = 20.0;
        basal[60..100].fill(0.03);
        for k in 0..10 {
            cgm[100 + k] = 130.0 + 10.0 * k as f64;
            cgm[110 + k] = 210.0 - 10.0 * k as f64;
        }
        // a compression low at step 300 (drop 25 for 3 steps), and its rebound (not an onset)
        cgm[300..303].fill(95.0);
        basal[300..320].fill(0.01);
        let c = case_metrics(&cgm, &basal, &carbs);
        assert_eq!((c.meals, c.compressions), (1, 1));
        assert_eq!(c.post_meal_tir_pct, Some(100.0 * 33.0 / POST_MEAL as f64));
        assert!((c.pre_meal_basal_u_per_min.expect("pre") - 0.03).abs() < 1e-12);
        assert!((c.post_compression_basal_u_per_min.expect("post") - 0.01).abs() < 1e-12);
        let g = &cgm[300..300 + POST_COMPRESSION_COV];
        let m = g.iter().sum::<f64>() / g.len() as f64;
        let sd = (g.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / g.len() as f64).sqrt();
        assert!((c.post_compression_cov_pct.expect("cov") - 100.0 * sd / m).abs() < 1e-9);
        let p = c.compression_profile.expect("profile");
        let bg = p.mean_se(false);
        assert_eq!(bg[0].0, -60.0, "from 1 h before the onset");
        assert_eq!(bg[20], (0.0, 95.0, 0.0), "the onset itself: one event, no spread");
        let mut twice = p.clone();
        twice.merge(&p);
        assert_eq!(twice.mean_se(true)[20].1, p.mean_se(true)[20].1);
        assert_eq!(twice.n[20], 2);
        // no events: nothing to report, not zero
        let quiet = case_metrics(&[120.0; 50], &[0.02; 50], &[0.0; 50]);
        assert_eq!((quiet.post_meal_tir_pct, quiet.post_compression_cov_pct), (None, None));
    }

    #[test]
    fn a_failed_episode_is_never_rewarded() {
        assert_eq!(episode_reward(&[-1.0, -2.0], 4800, false), -3.0);
        // failing at step 2 of 5 at risk 40: −1 − 40 + 3 × (−40)
        assert_eq!(episode_reward(&[-1.0, -40.0], 5, true), -161.0);
        assert!(
            episode_reward(&[-1.0, -40.0], 5, true) < episode_reward(&[-1.0, -40.0, -39.0, -38.0, -37.0], 5, false)
        );
    }

    #[test]
    fn policies_compared_see_the_same_draws_and_results_are_reproducible() {
        let catalog = Catalog::embedded();
        let sim = SimConfig::default();
        let pid = EvalPolicy::Pid { target_mg_dl: 144.0 };
        let a = evaluate(&catalog, &sim, 1, "adult#003", 7, 2, &[pid.clone(), EvalPolicy::Basal, pid]).expect("eval");
        assert_eq!(a.len(), 6);
        assert_eq!(a[0], a[4], "same policy, same episode, same seed: the same result");
        assert_ne!(a[0].reward, a[1].reward, "episodes differ");
        let s = summarize(&a);
        assert_eq!(s.len(), 2, "one summary per policy name");
        assert_eq!(s[0].episodes, 4);
        assert!(markdown("t", &s).contains("| basal | 2 |"));
        assert!(evaluate(&catalog, &sim, 1, "adult#099", 7, 1, &[EvalPolicy::Basal]).is_err());
    }
}
