//! The cohort engine: any list of patients × copies, stepped in parallel with rayon in
//! 3-minute control steps. Each slot owns its random streams (seeded by run seed, patient,
//! copy and episode), so results are identical whatever the thread count. Two drivers:
//! lockstep (`observations` → doses → `step`, what the IPC service runs) and free-running
//! in-process (`run`, each slot with its own controller, the fastest path and the
//! baseline the IPC path is measured against). Both give the same transitions.

use std::sync::Arc;

use rayon::prelude::*;

use crate::config::SimConfig;
use crate::controller::{BasalController, Observation};
use crate::demonstrator::PidDemonstrator;
use crate::error::Result;
use crate::params::{Catalog, PatientParams};
use crate::rng::SlotSeed;
use crate::virtual_patient::{Transition, VirtualPatient, World};

/// Cohorts up to this size are stepped on the calling thread in lockstep mode.
const SEQUENTIAL_SLOTS: usize = 4;

/// Receives one slot's transitions in order.
pub trait TransitionSink: Send {
    /// Called once per transition.
    fn record(&mut self, transition: &Transition) -> Result<()>;
}

impl TransitionSink for Vec<Transition> {
    fn record(&mut self, transition: &Transition) -> Result<()> {
        self.push(*transition);
        Ok(())
    }
}

/// Counts transitions and nothing else (benchmarks).
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingSink {
    /// Transitions seen.
    pub transitions: u64,
    /// Of which terminated.
    pub terminated: u64,
}

impl TransitionSink for CountingSink {
    fn record(&mut self, t: &Transition) -> Result<()> {
        self.transitions += 1;
        self.terminated += u64::from(t.terminated);
        Ok(())
    }
}

/// A cohort of virtual patients.
#[derive(Debug, Clone)]
pub struct Cohort {
    world: Arc<World>,
    slots: Vec<VirtualPatient>,
}

impl Cohort {
    /// `copies` copies of each of `patients`, slot order patient-major.
    pub fn new(
        catalog: &Catalog,
        config: SimConfig,
        patients: &[Arc<PatientParams>],
        copies: u32,
        run_seed: u64,
    ) -> Result<Self> {
        let world = Arc::new(World::new(catalog, config)?);
        let mut slots = Vec::with_capacity(patients.len() * copies as usize);
        for p in patients {
            for copy in 0..copies {
                let seed = SlotSeed { run_seed, patient_index: p.index, copy };
                slots.push(VirtualPatient::new(slots.len() as u32, Arc::clone(p), seed, Arc::clone(&world)));
            }
        }
        Ok(Self { world, slots })
    }

    /// The resolved configuration.
    pub fn config(&self) -> &SimConfig {
        &self.world.config
    }

    /// The slots.
    pub fn slots(&self) -> &[VirtualPatient] {
        &self.slots
    }

    /// One PID demonstrator per slot (SPEC §2), seeded like the slot, with the cohort's
    /// demonstrator config: the in-process controllers of `generate` and `bench`.
    pub fn demonstrators(&self) -> Vec<PidDemonstrator> {
        self.slots
            .iter()
            .map(|s| {
                PidDemonstrator::new(&self.world.config.demonstrator, s.params(), s.seed(), s.action_max_u_per_min())
            })
            .collect()
    }

    /// Every slot's observation, in slot order.
    pub fn observations(&self) -> Vec<Observation> {
        self.slots.iter().map(VirtualPatient::observation).collect()
    }

    /// One lockstep tick: `doses[i]` for slot i (U/min). Slots whose episode ended start
    /// their next episode, so the next `observations` are ready.
    pub fn step(&mut self, doses: &[f64]) -> Result<Vec<Transition>> {
        let mut out = vec![None; self.slots.len()];
        self.step_into(doses, &mut out, |t| Some(*t))?;
        Ok(out.into_iter().map(|t| t.expect("every slot stepped")).collect())
    }

    /// One lockstep tick like `step`, writing `record(&transition)` of slot i into
    /// `out[i]` from the thread that stepped it: the IPC service fills a record buffer it
    /// keeps across ticks, with no allocation and no serial conversion pass.
    pub fn step_into<R: Send>(
        &mut self,
        doses: &[f64],
        out: &mut [R],
        record: impl Fn(&Transition) -> R + Sync,
    ) -> Result<()> {
        assert_eq!(doses.len(), self.slots.len(), "one dose per slot");
        assert_eq!(out.len(), self.slots.len(), "one record per slot");
        let step_one = |((slot, &dose), out): ((&mut VirtualPatient, &f64), &mut R)| {
            let t = slot.step(dose)?;
            *out = record(&t);
            slot.continue_after(&t);
            Ok(())
        };
        // Handing a few slots to the pool costs more than stepping them here (a
        // cross-thread wake-up per tick); the results are the same either way.
        if self.slots.len() <= SEQUENTIAL_SLOTS {
            self.slots.iter_mut().zip(doses).zip(out.iter_mut()).try_for_each(step_one)
        } else {
            self.slots.par_iter_mut().zip(doses.par_iter()).zip(out.par_iter_mut()).try_for_each(step_one)
        }
    }

    /// Runs every slot for `ticks` steps with its own controller and sink, in parallel.
    /// The last transition of each slot is marked truncated (the data ends there).
    pub fn run<C: BasalController, S: TransitionSink>(
        &mut self,
        ticks: u64,
        controllers: &mut [C],
        sinks: &mut [S],
        progress: &(dyn Fn(u64) + Sync),
    ) -> Result<()> {
        assert_eq!(controllers.len(), self.slots.len(), "one controller per slot");
        assert_eq!(sinks.len(), self.slots.len(), "one sink per slot");
        self.slots
            .par_iter_mut()
            .zip(controllers.par_iter_mut())
            .zip(sinks.par_iter_mut())
            .with_max_len(1)
            .try_for_each(|((slot, controller), sink)| {
                for tick in 0..ticks {
                    let dose = controller.act(&slot.observation());
                    let mut t = slot.step(dose)?;
                    if tick + 1 == ticks {
                        t.truncated |= !t.terminated;
                    }
                    sink.record(&t)?;
                    slot.continue_after(&t);
                    if (tick + 1) % 1000 == 0 {
                        progress(1000);
                    }
                }
                progress(ticks % 1000);
                Ok(())
            })
    }
}
