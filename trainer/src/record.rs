//! `trainer record`: subscribes to the transition batches of a run and writes the dataset
//! in the format of `sim-server generate` (same columns, same sidecar). Files are flushed
//! every `run.flush_every_ticks` ticks together with a sidecar saying how far they go, so
//! a crash keeps everything up to the last flush. Every tick's batch carries its tick, so
//! a missed batch is detected, and the end-of-run batch says how many were published.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ipc_types::channel::{receive, wait_for, Channels, Role};
use ipc_types::{BatchHeader, BatchKind, TransitionRecord, MESSAGE_VERSION};
use rayon::prelude::*;
use serde::Serialize;
use sim_server::cohort::TransitionSink;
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

    let pool = formatting_pool(config.run.recorder_nice)?;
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
        let rows = sample.payload();
        if let Some((i, r)) = rows.iter().enumerate().find(|(i, r)| r.slot as usize != *i) {
            break Err(anyhow::anyhow!(
                "transition batch of tick {} holds slot {} at position {i}: the simulator's records are out of order",
                h.tick,
                r.slot
            ));
        }
        summary.ticks_missed += h.tick - next_tick;
        write_rows(&pool, &mut writers, rows)?;
        summary.ticks_received += 1;
        summary.transitions_received += n as u64;
        next_tick = h.tick + 1;
        if next_tick.is_multiple_of(config.run.flush_every_ticks) {
            checkpoint(&pool, &mut writers, config, out_dir, controller, false)?;
        }
    };
    summary.complete = outcome.is_ok()
        && summary.ticks_missed == 0
        && summary.transitions_published == Some(summary.transitions_received);
    checkpoint(&pool, &mut writers, config, out_dir, controller, summary.complete)?;
    for w in writers {
        w.writer.finish()?;
    }
    outcome.map(|()| summary)
}

/// Cohorts of at least this many slots are formatted on the rayon pool: one CSV row costs
/// a few microseconds, so a large cohort's batch would otherwise keep one core busy while
/// the other waits (the recorder is then the pipeline's bottleneck).
const PARALLEL_SLOTS: usize = 32;

/// The recorder's formatting threads, at nice `nice` (see `run.recorder_nice`) or the
/// caller's own nice if that is already lower in priority (they are never raised). Linux
/// keeps a nice value per thread and a new thread inherits its creator's, so only these
/// threads are lowered, never the process that called the recorder.
fn formatting_pool(nice: i32) -> anyhow::Result<rayon::ThreadPool> {
    static WARNED: std::sync::Once = std::sync::Once::new();
    let own = rustix::process::getpriority_process(None).unwrap_or(0);
    let target = nice.max(own);
    rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("recorder-{i}"))
        .start_handler(move |_| {
            if target > own {
                if let Err(e) = rustix::process::setpriority_process(None, target) {
                    WARNED.call_once(|| {
                        eprintln!("trainer: cannot lower the recorder threads' priority to nice {target} ({e}); they run at the caller's nice {own}");
                    });
                }
            }
        })
        .build()
        .context("starting the recorder's formatting threads")
}

/// Appends one tick's rows, `rows[i]` to slot i's file.
fn write_rows(
    pool: &rayon::ThreadPool,
    writers: &mut [SlotWriter],
    rows: &[TransitionRecord],
) -> sim_server::Result<()> {
    let write = |(w, r): (&mut SlotWriter, &TransitionRecord)| w.writer.record(&transition_from_record(r));
    if writers.len() < PARALLEL_SLOTS {
        writers.iter_mut().zip(rows).try_for_each(write)
    } else {
        pool.install(|| writers.par_iter_mut().zip(rows.par_iter()).try_for_each(write))
    }
}

/// Flushes every file and rewrites the sidecar to match them.
fn checkpoint(
    pool: &rayon::ThreadPool,
    writers: &mut [SlotWriter],
    config: &ServeConfig,
    out_dir: &Path,
    controller: &str,
    complete: bool,
) -> anyhow::Result<()> {
    pool.install(|| writers.par_iter_mut().try_for_each(|w| w.writer.flush()))?;
    let files = writers.iter().map(|w| w.writer.patient_file(&w.patient, w.copy, w.action_max_u_per_min)).collect();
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_formatting_threads_are_lowered() {
        let before = rustix::process::getpriority_process(None).expect("own nice");
        let lowered = (before + 5).min(19);
        let pool = formatting_pool(lowered).expect("pool");
        let inside = pool.install(|| rustix::process::getpriority_process(None).expect("worker nice"));
        assert_eq!(inside, lowered);
        assert_eq!(
            rustix::process::getpriority_process(None).expect("own nice"),
            before,
            "the caller keeps its priority"
        );
        // never raised above the caller's own nice
        let normal = formatting_pool(0).expect("pool");
        assert_eq!(normal.install(|| rustix::process::getpriority_process(None).expect("nice")), before);
    }
}
