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
    let (mut cgm, mut rewards, mut basal, mut failed) = (Vec::with_capacity(total as usize), Vec::new(), 0.0, false);
    let mut steps = 0;
    loop {
        let dose = controller.act(&vp.observation());
        let t = vp.step(dose)?;
        steps += 1;
        cgm.push(t.cgm_mg_dl);
        rewards.push(t.reward);
        basal += t.action_u_per_min;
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
        mean_basal_u_per_min: basal / f64::from(steps),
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
            }
        })
        .collect()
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
    for r in results {
        w.serialize(r)?;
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
