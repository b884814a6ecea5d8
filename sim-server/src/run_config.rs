//! The configuration of a three-process run (`sim-server serve`, `controller serve`,
//! `trainer record`, `trainer collect`): who is in the cohort, how long it runs, the
//! deadlines, and the simulation itself. All three processes read the same file, so they
//! agree on the cohort; each checks the others' batches against it.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::config::SimConfig;
use crate::error::{Result, SimError};
use crate::params::{Catalog, PatientParams};

/// What the simulator does when the recorder cannot keep up or has died.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RecorderLoss {
    /// Keep simulating, count and report every batch the recorder did not get.
    #[default]
    Continue,
    /// Stop the run cleanly at the first lost batch.
    Stop,
}

/// The `[run]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Service-name prefix; runs with different names never see each other.
    pub name: String,
    /// Comma-separated patients (or all / adolescents / adults / children).
    pub patients: String,
    /// Copies of each patient.
    pub copies: u32,
    /// Control steps (3 min) to simulate; every slot gives one transition per tick.
    pub ticks: u64,
    /// Run seed.
    pub seed: u64,
    /// How long the simulator waits for a tick's doses before dosing the scheduled basal, ms.
    pub dose_deadline_ms: f64,
    /// How long a waiting process spins before it blocks on an event, µs.
    pub spin_us: u64,
    /// How long the simulator waits at start for the controller (and recorder), s.
    pub startup_timeout_s: f64,
    /// Whether the run needs a recorder subscribed before the first tick.
    pub require_recorder: bool,
    /// How long a full recorder queue may hold up the simulator before the batch is
    /// counted as lost, ms.
    pub recorder_timeout_ms: f64,
    /// What to do when a batch is lost.
    pub on_recorder_loss: RecorderLoss,
    /// A controller or recorder with no batch for this long assumes the simulator died, s;
    /// at the end the simulator waits up to this long for its recorders to read to the end.
    pub idle_timeout_s: f64,
    /// The recorder flushes its files once per this many ticks (after the first batch of
    /// ticks that crosses a multiple).
    pub flush_every_ticks: u64,
    /// Nice value (0-19) of the recorder's formatting threads. The recorder is buffered by
    /// its queue and off the control loop's critical path, so where the machine has fewer
    /// cores than busy threads the simulator and controller get the CPU first and the
    /// recorder catches up in the gaps; 0 runs it at normal priority.
    pub recorder_nice: i32,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            name: "default".into(),
            patients: "adolescent#006,adult#003,child#004".into(),
            copies: 1,
            ticks: 4800,
            seed: 0,
            dose_deadline_ms: 50.0,
            spin_us: 200,
            startup_timeout_s: 20.0,
            require_recorder: true,
            recorder_timeout_ms: 2000.0,
            on_recorder_loss: RecorderLoss::Continue,
            idle_timeout_s: 30.0,
            flush_every_ticks: 480,
            recorder_nice: 19,
        }
    }
}

/// A whole run: `[run]` plus the simulation under `[sim.*]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct ServeConfig {
    /// The run.
    pub run: RunConfig,
    /// The simulation (same sections as `sim-server generate --config`).
    pub sim: SimConfig,
}

impl ServeConfig {
    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io { path: path.to_path_buf(), source })?;
        let config: Self =
            toml::from_str(&text).map_err(|e| SimError::InvalidConfig(format!("{}: {e}", path.display())))?;
        config.validate().map_err(|e| SimError::InvalidConfig(format!("{}: {e}", path.display())))?;
        Ok(config)
    }

    /// The config at `path` (or the built-in default) and the parameter tables it names.
    pub fn load_with_catalog(path: Option<&Path>) -> Result<(Self, Catalog)> {
        let config = match path {
            Some(p) => Self::load(p)?,
            None => Self::default(),
        };
        let catalog = match &config.sim.model.params_dir {
            Some(dir) => Catalog::from_dir(dir)?,
            None => Catalog::embedded(),
        };
        Ok((config, catalog))
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("the config serialises")
    }

    /// Checks every range.
    pub fn validate(&self) -> Result<()> {
        self.sim.validate()?;
        let r = &self.run;
        let bad = |m: &str| Err(SimError::InvalidConfig(m.into()));
        if r.name.is_empty() || !r.name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
            return bad("run.name must be non-empty letters, digits, '-' or '_'");
        }
        if r.copies == 0 || r.ticks == 0 || r.flush_every_ticks == 0 {
            return bad("run.copies, run.ticks and run.flush_every_ticks must be >= 1");
        }
        if !(r.dose_deadline_ms > 0.0
            && r.startup_timeout_s > 0.0
            && r.recorder_timeout_ms > 0.0
            && r.idle_timeout_s > 0.0)
        {
            return bad("run.dose_deadline_ms, startup_timeout_s, recorder_timeout_ms and idle_timeout_s must be > 0");
        }
        if !(0..=19).contains(&r.recorder_nice) {
            return bad("run.recorder_nice must be 0 (normal priority) to 19 (lowest)");
        }
        Ok(())
    }

    /// Largest basal action of `patient`, U/min: min(multiple × basal, the pump's maximum)
    /// (SPEC §2), exactly as the simulator's fail-safe computes it.
    pub fn action_max_u_per_min(&self, catalog: &Catalog, patient: &PatientParams) -> Result<f64> {
        let pump = catalog.pump(&self.sim.pump.name)?;
        Ok(self.sim.features.action_max_u_per_min(patient.basal_u_per_min(), pump.max_basal_u_per_min))
    }

    /// The cohort's patients, one per slot, in slot order (patient-major, copies inner),
    /// with each slot's copy number.
    pub fn slots(&self, catalog: &Catalog) -> Result<Vec<(Arc<PatientParams>, u32)>> {
        let patients = catalog.select(&self.run.patients)?;
        Ok(patients.iter().flat_map(|p| (0..self.run.copies).map(move |c| (Arc::clone(p), c))).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let c = ServeConfig::default();
        let back: ServeConfig = toml::from_str(&c.to_toml()).expect("parse");
        assert_eq!(c, back);
        let dir = tempfile::tempdir().expect("tmp");
        let path = dir.path().join("run.toml");
        std::fs::write(&path, "[run]\nname = \"a b\"\n").expect("write");
        let e = ServeConfig::load(&path).expect_err("bad name").to_string();
        assert!(e.contains("run.name") && e.contains("run.toml"), "{e}");
        std::fs::write(&path, "[run]\nticks = \"many\"\n").expect("write");
        assert!(ServeConfig::load(&path).expect_err("bad type").to_string().contains("ticks"));
        for nice in [-1, 20] {
            std::fs::write(&path, format!("[run]\nrecorder_nice = {nice}\n")).expect("write");
            let e = ServeConfig::load(&path).expect_err("nice out of range").to_string();
            assert!(e.contains("run.recorder_nice must be 0"), "{e}");
        }
        std::fs::write(&path, "[run]\nrecorder_nice = 0\n").expect("write");
        assert_eq!(ServeConfig::load(&path).expect("nice 0").run.recorder_nice, 0);
        std::fs::write(&path, "[run]\ncopies = 2\npatients = \"adult#001,child#002\"\n").expect("write");
        let slots = ServeConfig::load(&path).expect("ok").slots(&Catalog::embedded()).expect("slots");
        assert_eq!(
            slots.iter().map(|(p, c)| (p.name.as_str(), *c)).collect::<Vec<_>>(),
            [("adult#001", 0), ("adult#001", 1), ("child#002", 0), ("child#002", 1)]
        );
    }
}
