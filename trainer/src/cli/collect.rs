//! `trainer record` and `trainer collect`: recording a running simulator, and a whole
//! three-process collection run, with a summary of what arrived.

use std::path::Path;

use anyhow::Result;
use sim_server::run_config::ServeConfig;
use trainer::data::record::{check_complete, controller_label, record as record_run};

pub fn record(out: &Path, config: Option<&Path>, force: bool, controller: &str) -> Result<()> {
    let (config, catalog) = ServeConfig::load_with_catalog(config)?;
    let label = controller_label(controller);
    let summary = record_run(&config, &catalog, out, force, &label, || {
        tracing::info!("trainer: recording run '{}' into {}", config.run.name, out.display());
        Ok(())
    })?;
    tracing::info!(
        "trainer: received {} transitions of {} published ({} ticks missed)",
        summary.transitions_received,
        summary.transitions_published.map_or("?".into(), |p| p.to_string()),
        summary.ticks_missed
    );
    println!("{}", serde_json::to_string(&summary)?);
    check_complete(&summary)
}

pub fn collect(config: Option<&Path>, out: &Path, force: bool, policy: &str) -> Result<()> {
    let (config, catalog) = ServeConfig::load_with_catalog(config)?;
    let s = trainer::data::collect::collect(&config, &catalog, out, force, policy)?;
    let sim = &s.simulator;
    println!(
        "collected {} ticks x {} patients = {} transitions into {} in {:.2} s ({:.0} transitions/s)",
        s.ticks,
        s.patients,
        s.record.transitions_received,
        out.display(),
        s.wall_s,
        s.transitions_per_s
    );
    println!(
        "recorded {} of {} published; deadline fallbacks {}, rejected dose batches {}, invalid doses {}, lost transition batches {}",
        s.record.transitions_received,
        s.record.transitions_published.map_or("?".into(), |p| p.to_string()),
        sim.deadline_fallback_ticks,
        sim.rejected_dose_batches,
        sim.invalid_doses,
        sim.transition_batches_lost
    );
    println!("{}", serde_json::to_string(&s)?);
    check_complete(&s.record)
}
