//! `trainer record`: subscribes to the transition batches of a run and writes the dataset
//! in the format of `sim-server generate` (same columns, same sidecar). Files are flushed
//! every `run.flush_every_ticks` ticks together with a sidecar saying how far they go, so
//! a crash keeps everything up to the last flush. Every tick's batch carries its tick, so
//! a missed batch is detected, and the end-of-run batch says how many were published.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ipc_types::channel::{receive, wait_for, Channels, Role};
use ipc_types::{BatchHeader, BatchKind, MESSAGE_VERSION};
use serde::Serialize;
use sim_server::dataset::{slot_file_name, CsvTransitionWriter, Sidecar};
use sim_server::generate::{prepare_out_dir, DEMONSTRATOR};
use sim_server::ipc_convert::transition_from_record;
use sim_server::run_config::ServeConfig;
use sim_server::{Catalog, PatientParams};
use std::sync::Arc;

/// What a recording got.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordSummary {
    /// Output folder.
    pub out_dir: PathBuf,
    /// Tick batches received.
    pub ticks_received: u64,
    /// Transitions received and written.
    pub transitions_received: u64,
    /// Transitions the simulator says it published (from its end-of-run batch; `None` if
    /// the simulator disappeared without one).
    pub transitions_published: Option<u64>,
    /// Ticks whose batch never arrived (gaps in the tick sequence, or missing at the end).
    pub ticks_missed: u64,
    /// Whether the run ended with every published transition recorded.
    pub complete: bool,
}

/// One slot's writer and identity.
struct SlotWriter {
    patient: Arc<PatientParams>,
    copy: u32,
    action_max_u_per_min: f64,
    writer: CsvTransitionWriter,
}

/// The sidecar's name for the policy a controller serves (`pid` is the demonstrator, as
/// `sim-server generate` names it).
pub fn controller_label(policy: &str) -> String {
    match policy {
        "pid" => DEMONSTRATOR.to_owned(),
        "basal" => "scheduled basal".to_owned(),
        other => other.to_owned(),
    }
}

/// Records the run of `config` into `out_dir`; `controller` names the policy in the
/// sidecar (see `controller_label`). `on_subscribed` is called once the
/// subscriber exists (the simulator waits for it before its first tick); an error from it
/// ends the recording at once.
pub fn record(
    config: &ServeConfig,
    catalog: &Catalog,
    out_dir: &Path,
    overwrite: bool,
    controller: &str,
    on_subscribed: impl FnOnce() -> anyhow::Result<()>,
) -> anyhow::Result<RecordSummary> {
    prepare_out_dir(out_dir, overwrite)?;
    let slots = config.slots(catalog)?;
    let n = slots.len();
    let mut writers = slots
        .iter()
        .map(|(p, copy)| {
            let path = out_dir.join(slot_file_name(p, *copy, config.run.copies));
            Ok(SlotWriter {
                patient: Arc::clone(p),
                copy: *copy,
                action_max_u_per_min: config.action_max_u_per_min(catalog, p)?,
                writer: CsvTransitionWriter::create_streaming(&path, &p.name)?,
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let ch = Channels::open(&config.run.name, "trainer-record", Role::Recorder)?;
    let sub = ch.transition_subscriber()?;
    let ready = ch.transitions_listener()?;
    on_subscribed()?;
    // The recorder never spins: its queue absorbs latency, and on two cores a third
    // spinning process would take CPU from the simulator and the controller.
    let spin = Duration::ZERO;
    let idle = Duration::from_secs_f64(config.run.idle_timeout_s);
    let mut summary = RecordSummary { out_dir: out_dir.to_path_buf(), ..Default::default() };
    let mut next_tick = 0u64;
    let outcome = loop {
        let poll = || match receive(&ch, &sub) {
            Ok(sample) => sample,
            Err(e) => {
                eprintln!("trainer: receiving transitions: {e}");
                None
            }
        };
        let Some(sample) = wait_for(&ready, spin, Instant::now() + idle, poll) else {
            break Err(anyhow::anyhow!(
                "no transition batch for {} s after tick {next_tick}: the simulator of run '{}' stopped without ending the run",
                config.run.idle_timeout_s,
                config.run.name
            ));
        };
        let h: BatchHeader = *sample.user_header();
        if h.version != MESSAGE_VERSION {
            break Err(anyhow::anyhow!(
                "transition batch has message version {}, this recorder speaks {MESSAGE_VERSION}",
                h.version
            ));
        }
        if h.kind == BatchKind::EndOfRun as u32 {
            summary.transitions_published = Some(h.tick * u64::from(h.cohort_size));
            summary.ticks_missed += h.tick.saturating_sub(next_tick);
            break Ok(());
        }
        if h.cohort_size as usize != n || sample.payload().len() != n {
            break Err(anyhow::anyhow!(
                "the simulator's cohort has {} patients but this recorder's config has {n}: start both with the same --config",
                sample.payload().len()
            ));
        }
        if h.tick < next_tick {
            continue; // a batch of an earlier tick cannot arrive twice; ignore defensively
        }
        summary.ticks_missed += h.tick - next_tick;
        for r in sample.payload() {
            let t = transition_from_record(r);
            sim_server::cohort::TransitionSink::record(&mut writers[r.slot as usize].writer, &t)?;
        }
        summary.ticks_received += 1;
        summary.transitions_received += n as u64;
        next_tick = h.tick + 1;
        if next_tick.is_multiple_of(config.run.flush_every_ticks) {
            checkpoint(&mut writers, config, out_dir, controller, false)?;
        }
    };
    summary.complete = outcome.is_ok()
        && summary.ticks_missed == 0
        && summary.transitions_published == Some(summary.transitions_received);
    checkpoint(&mut writers, config, out_dir, controller, summary.complete)?;
    for w in writers {
        w.writer.finish()?;
    }
    outcome.map(|()| summary)
}

/// Flushes every file and rewrites the sidecar to match them.
fn checkpoint(
    writers: &mut [SlotWriter],
    config: &ServeConfig,
    out_dir: &Path,
    controller: &str,
    complete: bool,
) -> anyhow::Result<()> {
    let mut files = Vec::with_capacity(writers.len());
    for w in writers.iter_mut() {
        w.writer.flush()?;
        files.push(w.writer.patient_file(&w.patient, w.copy, w.action_max_u_per_min));
    }
    let sidecar = Sidecar::for_run(
        format!("trainer {} record", env!("CARGO_PKG_VERSION")),
        controller,
        config.run.seed,
        config.run.ticks,
        files,
        complete,
        &config.sim,
    );
    sidecar.write(out_dir).context("writing the sidecar")
}

/// Fails with a message when a recording lost data.
pub fn check_complete(summary: &RecordSummary) -> anyhow::Result<()> {
    if !summary.complete {
        bail!(
            "recording incomplete: {} transitions received of {} published, {} ticks missed; the dataset in {} holds what was received",
            summary.transitions_received,
            summary.transitions_published.map_or("an unknown number".into(), |p| p.to_string()),
            summary.ticks_missed,
            summary.out_dir.display()
        );
    }
    Ok(())
}
