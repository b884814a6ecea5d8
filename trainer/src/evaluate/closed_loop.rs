//! Closed-loop evaluation (SPEC §7): each policy sets the basal every step while the
//! patient's bolus calculator doses meals; `episodes` ten-day episodes per patient on an
//! evaluation seed disjoint from the data's, and the same meal, sensor and bolus draws for
//! every policy compared (common random numbers: same run seed, patient, copy and episode
//! give the same streams). Reports the paper's episode reward (Σ −Magni over the episode's
//! 4,800 steps; an episode that fails early counts its remaining steps at the terminal
//! step's risk, so failing is never rewarded), failures, and the consensus metrics.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::bail;
use controller::checkpoint::Checkpoint;
use controller::PolicySpec;
use rayon::prelude::*;
use sim_server::config::SimConfig;
use sim_server::controller::{BasalController, Observation};
use sim_server::demonstrator::PidDemonstrator;
use sim_server::rng::SlotSeed;
use sim_server::virtual_patient::{VirtualPatient, World};
use sim_server::{Catalog, PatientParams};

use crate::evaluate::case::case_metrics;
use crate::evaluate::summary::{EpisodeMetrics, EpisodeResult};

/// Added to the training seed to get the evaluation run seed (data seeds are small
/// integers; [`evaluation_seed`] refuses a collision with the dataset's seed).
pub const EVAL_SEED_OFFSET: u64 = 0x5EED_0000_0000;

/// The evaluation run seed of `training_seed`, refused when it equals the dataset's own
/// seed (the evaluation would replay the training data's draws).
pub fn evaluation_seed(training_seed: u64, data_seed: u64) -> anyhow::Result<u64> {
    let eval_seed = EVAL_SEED_OFFSET.wrapping_add(training_seed);
    if eval_seed == data_seed {
        bail!("the evaluation seed {eval_seed} equals the dataset's seed; use another --seed");
    }
    Ok(eval_seed)
}

/// A policy under evaluation, resolved from its [`PolicySpec`].
#[derive(Debug, Clone)]
pub enum EvalPolicy {
    /// The noise-free PID benchmark with this target (SPEC §7).
    Pid {
        /// Target, mg/dL.
        target_mg_dl: f64,
    },
    /// The scheduled basal.
    Basal,
    /// The scheduled basal times `multiple`, at every step (a validation's too-much or
    /// too-little insulin).
    ScaledBasal {
        /// Multiple of the scheduled basal.
        multiple: f64,
    },
    /// A trained actor.
    Checkpoint {
        /// Name in the report.
        name: String,
        /// The folder it came from.
        dir: PathBuf,
        /// The policy.
        checkpoint: Arc<Checkpoint>,
    },
}

impl EvalPolicy {
    /// The policy `spec` names; `pid` without a target is the benchmark at the data's PID target.
    pub fn resolve(spec: &PolicySpec, data_pid_target_mg_dl: f64) -> anyhow::Result<Self> {
        Ok(match spec {
            PolicySpec::Pid { target_mg_dl } => {
                Self::Pid { target_mg_dl: target_mg_dl.unwrap_or(data_pid_target_mg_dl) }
            }
            PolicySpec::Basal => Self::Basal,
            PolicySpec::Checkpoint(dir) => Self::checkpoint(dir.display().to_string(), dir)?,
        })
    }

    /// The checkpoint in `dir`, named `name` in the report.
    pub fn checkpoint(name: String, dir: &Path) -> anyhow::Result<Self> {
        Ok(Self::Checkpoint { name, dir: dir.to_path_buf(), checkpoint: Arc::new(Checkpoint::load(dir)?) })
    }

    /// Name in the report.
    pub fn name(&self) -> String {
        match self {
            Self::Pid { target_mg_dl } => format!("pid-{target_mg_dl}"),
            Self::Basal => "basal".into(),
            Self::ScaledBasal { multiple } => format!("basal×{multiple}"),
            Self::Checkpoint { name, .. } => name.clone(),
        }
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
            &world.config.demonstrator.benchmark(*target_mg_dl),
            patient,
            seed,
            vp.action_max_u_per_min(),
        )),
        EvalPolicy::Basal => Box::new(Fixed(patient.basal_u_per_min())),
        EvalPolicy::ScaledBasal { multiple } => Box::new(Fixed(multiple * patient.basal_u_per_min())),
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
    Ok(EpisodeResult {
        policy: policy.name(),
        patient: patient.name.clone(),
        eval_seed: seed.run_seed,
        episode: e,
        steps,
        failed,
        reward: episode_reward(&rewards, total, failed),
        metrics: EpisodeMetrics::of(&cgm, &basal).expect("an episode has at least one reading"),
        case: case_metrics(&cgm, &basal, &carbs),
    })
}

/// Evaluates every policy on `episodes` episodes of `patient` (in parallel; the results do
/// not depend on the thread count). `sim` is the data's config; its episode length is set
/// to `days`. A checkpoint for another patient or action range is refused, naming its folder.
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
    let world = Arc::new(World::new(catalog, config.clone())?);
    // a PID whose target the bolus calculator follows gets a world of its own
    let worlds = policies
        .iter()
        .map(|policy| match policy {
            EvalPolicy::Pid { target_mg_dl } if config.bolus.target_follows_pid => {
                let mut own = config.clone();
                own.bolus.target_mg_dl = *target_mg_dl;
                Ok(Arc::new(World::new(catalog, own)?))
            }
            _ => Ok(Arc::clone(&world)),
        })
        .collect::<sim_server::Result<Vec<_>>>()?;
    let action_max = world.config.features.action_max_u_per_min(p.basal_u_per_min(), world.pump.max_basal_u_per_min());
    for policy in policies {
        if let EvalPolicy::Checkpoint { checkpoint, dir, .. } = policy {
            checkpoint.check_matches(dir, "the evaluation", &p.name, action_max)?;
        }
    }
    let seed = SlotSeed { run_seed: eval_seed, patient_index: p.index, copy: 0 };
    let jobs: Vec<(usize, u32)> = (0..policies.len()).flat_map(|k| (0..episodes).map(move |e| (k, e))).collect();
    Ok(jobs
        .par_iter()
        .map(|&(k, e)| episode(&worlds[k], &p, seed, e, &policies[k]))
        .collect::<sim_server::Result<Vec<_>>>()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::report::markdown;
    use crate::evaluate::summary::summarize;

    #[test]
    fn evaluation_seeds_never_replay_the_data() {
        assert_eq!(evaluation_seed(3, 3).expect("seed"), EVAL_SEED_OFFSET + 3);
        let e = evaluation_seed(1, EVAL_SEED_OFFSET + 1).expect_err("collision").to_string();
        assert!(e.contains("equals the dataset's seed"), "{e}");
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
