//! Policies: a batch of observations (one per cohort slot) comes in, one basal dose per
//! slot (U/min) goes out. The PID demonstrator and the fixed basal are here; the trained
//! TD3+BC actor (`checkpoint:DIR`) runs from its checkpoint folder.

use std::sync::Arc;

use sim_server::controller::{BasalController, Observation};
use sim_server::demonstrator::PidDemonstrator;
use sim_server::rng::SlotSeed;
use sim_server::run_config::ServeConfig;
use sim_server::{Catalog, PatientParams};

use crate::checkpoint::Checkpoint;

/// A batched basal policy.
pub trait Policy: Send {
    /// Doses for each observation, in the same order, U/min.
    fn act(&mut self, observations: &[Observation], doses: &mut [f64]);
    /// A short name for logs.
    fn name(&self) -> String;
    /// Serves λ from the next batch on (a slider policy within its safe range); anything
    /// else is refused with the reason, and the policy stays as it was.
    fn set_lambda(&mut self, lambda: f64) -> Result<(), String> {
        Err(format!("λ = {lambda}: the '{}' policy has no slider", self.name()))
    }
    /// The λ served, for a slider policy.
    fn lambda(&self) -> Option<f64> {
        None
    }
}

/// Which policy to run, as written on the command line (`controller serve --policy`,
/// `trainer evaluate --policy`): one parser for both.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicySpec {
    /// The PID of SPEC §2: `pid` at the run's (or the data's) target, `pid:TARGET` at
    /// another target in mg/dL. The controller serves the demonstrator (with its noise, as
    /// in the data) at the run config's target only, so that a recording's sidecar always
    /// says what was served; the evaluator runs the noise-free benchmark (SPEC §7).
    Pid {
        /// Target, mg/dL; `None` for the configured one.
        target_mg_dl: Option<f64>,
    },
    /// The scheduled basal.
    Basal,
    /// A trained actor from a checkpoint folder.
    Checkpoint(std::path::PathBuf),
}

impl std::str::FromStr for PolicySpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let unknown =
            || format!("unknown policy '{s}': use pid, basal or checkpoint:DIR (or pid:TARGET, a target in mg/dL)");
        match s {
            "pid" => Ok(Self::Pid { target_mg_dl: None }),
            "basal" => Ok(Self::Basal),
            _ => {
                if let Some(t) = s.strip_prefix("pid:") {
                    let target = t.parse::<f64>().map_err(|_| format!("policy {s}: '{t}' is not a number"))?;
                    let target = check_glucose_target(target).map_err(|e| format!("policy {s}: {e}"))?;
                    Ok(Self::Pid { target_mg_dl: Some(target) })
                } else {
                    match s.strip_prefix("checkpoint:") {
                        Some(dir) if !dir.is_empty() => Ok(Self::Checkpoint(dir.into())),
                        _ => Err(unknown()),
                    }
                }
            }
        }
    }
}

/// A PID target must be a glucose value: finite and > 0 mg/dL (the one check, for policy
/// specs and sweep files alike).
pub fn check_glucose_target(target_mg_dl: f64) -> Result<f64, String> {
    if target_mg_dl.is_finite() && target_mg_dl > 0.0 {
        Ok(target_mg_dl)
    } else {
        Err(format!("{target_mg_dl} mg/dL is not a glucose target"))
    }
}

/// Each slot's patient and copy, in cohort order.
pub type Slots = Vec<(Arc<PatientParams>, u32)>;

/// Builds the policy for a run's cohort.
pub fn build(spec: &PolicySpec, config: &ServeConfig, catalog: &Catalog) -> anyhow::Result<(Box<dyn Policy>, Slots)> {
    let slots = config.slots(catalog)?;
    let policy: Box<dyn Policy> = match spec {
        PolicySpec::Pid { target_mg_dl: Some(t) } => anyhow::bail!(
            "--policy pid:{t}: the controller serves the demonstrator at the run config's target; set [sim.demonstrator] target_mg_dl = {t} in the run config instead, so the recording's sidecar says what was served"
        ),
        PolicySpec::Pid { target_mg_dl: None } => {
            let demonstrator = &config.sim.demonstrator;
            Box::new(PidBatch(
                slots
                    .iter()
                    .map(|(p, copy)| {
                        let seed = SlotSeed { run_seed: config.run.seed, patient_index: p.index, copy: *copy };
                        Ok(PidDemonstrator::new(demonstrator, p, seed, config.action_max_u_per_min(catalog, p)?))
                    })
                    .collect::<anyhow::Result<_>>()?,
            ))
        }
        PolicySpec::Basal => Box::new(ScheduledBasal(slots.iter().map(|(p, _)| p.basal_u_per_min()).collect())),
        PolicySpec::Checkpoint(dir) => {
            let checkpoint = Checkpoint::load(dir)?;
            for (k, (p, _)) in slots.iter().enumerate() {
                checkpoint.check_matches(
                    dir,
                    &format!("slot {k}"),
                    &p.name,
                    config.action_max_u_per_min(catalog, p)?,
                )?;
            }
            Box::new(CheckpointPolicy(checkpoint))
        }
    };
    Ok((policy, slots))
}

/// A trained actor: the same dose for every slot's own state.
struct CheckpointPolicy(Checkpoint);

impl Policy for CheckpointPolicy {
    fn act(&mut self, observations: &[Observation], doses: &mut [f64]) {
        for (o, d) in observations.iter().zip(doses.iter_mut()) {
            *d = self.0.act_u_per_min(&o.state);
        }
    }
    fn name(&self) -> String {
        format!("checkpoint {} λ={}", self.0.meta.kind, self.0.meta.lambda)
    }
    fn set_lambda(&mut self, lambda: f64) -> Result<(), String> {
        self.0.set_lambda(lambda).map_err(|e| e.to_string())
    }
    fn lambda(&self) -> Option<f64> {
        self.0.meta.slider.is_some().then_some(self.0.meta.lambda)
    }
}

/// One PID demonstrator per slot.
struct PidBatch(Vec<PidDemonstrator>);

impl Policy for PidBatch {
    fn act(&mut self, observations: &[Observation], doses: &mut [f64]) {
        for ((pid, o), d) in self.0.iter_mut().zip(observations).zip(doses.iter_mut()) {
            *d = pid.act(o);
        }
    }
    fn name(&self) -> String {
        "pid".into()
    }
}

/// The scheduled basal of each slot.
struct ScheduledBasal(Vec<f64>);

impl Policy for ScheduledBasal {
    fn act(&mut self, _observations: &[Observation], doses: &mut [f64]) {
        doses.copy_from_slice(&self.0);
    }
    fn name(&self) -> String {
        "basal".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_policy_specs() {
        assert_eq!("pid".parse::<PolicySpec>(), Ok(PolicySpec::Pid { target_mg_dl: None }));
        assert_eq!("pid:120".parse::<PolicySpec>(), Ok(PolicySpec::Pid { target_mg_dl: Some(120.0) }));
        assert!("pid:x".parse::<PolicySpec>().unwrap_err().contains("'x' is not a number"));
        let e = build(&PolicySpec::Pid { target_mg_dl: Some(120.0) }, &ServeConfig::default(), &Catalog::embedded())
            .err()
            .expect("pid:TARGET is for the evaluator");
        assert!(e.to_string().contains("target_mg_dl = 120"), "{e}");
        assert!("pid:-5".parse::<PolicySpec>().is_err());
        assert_eq!("checkpoint:/x".parse::<PolicySpec>(), Ok(PolicySpec::Checkpoint("/x".into())));
        assert!("checkpoint:".parse::<PolicySpec>().is_err());
        assert!("td3".parse::<PolicySpec>().unwrap_err().contains("pid, basal"));
        let e = build(&PolicySpec::Checkpoint("/x".into()), &ServeConfig::default(), &Catalog::embedded())
            .err()
            .map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.contains("not a checkpoint folder")));
    }

    #[test]
    fn checkpoint_serves_only_its_patient_and_action_range() {
        let catalog = Catalog::embedded();
        let config = ServeConfig::default();
        let slots = config.slots(&catalog).expect("slots");
        let (p, _) = &slots[0];
        let max = config.action_max_u_per_min(&catalog, p).expect("max");
        let dir = tempfile::tempdir().expect("tmp");
        let mut c = crate::checkpoint::tests::tiny(&p.name);
        c.meta.action.max_u_per_min = max;
        assert!(c.check_matches(dir.path(), "slot 0", &p.name, max).is_ok());
        let e = c.check_matches(dir.path(), "slot 0", &p.name, max * 2.0).unwrap_err().to_string();
        assert!(e.contains("maps actions onto"), "{e}");
        c.meta.patient = "child#001".into();
        let e = c.check_matches(dir.path(), "slot 0", &p.name, max).unwrap_err().to_string();
        assert!(e.contains("trained for patient child#001"), "{e}");
    }
}
