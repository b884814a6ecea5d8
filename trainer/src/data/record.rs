//! `trainer record`: subscribes to the transition batches of a run and writes the dataset
//! in the format of `sim-server generate` (same columns, same sidecar). The simulator
//! wakes the recorder once per `RECORDER_BATCH` ticks, and each file gets those ticks'
//! rows in one write. Files are flushed once per `run.flush_every_ticks` ticks (at the
//! first batch that crosses a multiple) together with a sidecar saying how far they go, so
//! a crash keeps everything up to the last flush. Every tick's batch carries its tick, so
//! a missed batch is detected, and the end-of-run batch says how many were published.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ipc_types::channel::{receive, wait_for_sliced, Channels, Role, RECORDER_BATCH};
use ipc_types::{Batch, BatchHeader, TransitionRecord};
use rayon::prelude::*;
use serde::Serialize;
use sim_server::dataset::{slot_file_name, CsvTransitionWriter, Sidecar};
use sim_server::generate::{prepare_out_dir, DEMONSTRATOR};
use sim_server::ipc_convert::row_of_record;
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
    let mut writers = slot_writers(config, catalog, out_dir, &slots)?;
    // Everything that can fail at the start fails before the subscriber exists, so the
    // simulator never starts a run that this recorder cannot write.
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
    let mut held = Vec::with_capacity(RECORDER_BATCH);
    let outcome = loop {
        let poll = || match receive(&ch, &sub) {
            Ok(sample) => sample,
            Err(e) => {
                tracing::warn!("trainer: receiving transitions: {e}");
                None
            }
        };
        let Some(first) = wait_for_sliced(&ready, spin, Instant::now() + idle, RECORDER_WAKE, poll) else {
            break Err(anyhow::anyhow!(
                "no transition batch for {} s after tick {next_tick}: the simulator of run '{}' stopped without ending the run",
                config.run.idle_timeout_s,
                config.run.name
            ));
        };
        // The simulator wakes the recorder once per RECORDER_BATCH ticks: take every batch
        // already queued (up to what a subscriber may hold) and write them together.
        held.push(first);
        while held.len() < RECORDER_BATCH {
            match poll() {
                Some(s) => held.push(s),
                None => break,
            }
        }
        let tick_before = next_tick;
        let batches = held.iter().map(|s| (s.user_header(), s.payload()));
        let (ticks, stop) = accept_batches(batches, n, &mut next_tick, &mut summary);
        write_ticks(&pool, &mut writers, &ticks)?;
        summary.ticks_received += ticks.len() as u64;
        summary.transitions_received += (n * ticks.len()) as u64;
        drop(ticks);
        held.clear();
        if let Some(stop) = stop {
            break stop;
        }
        if next_tick / config.run.flush_every_ticks > tick_before / config.run.flush_every_ticks {
            checkpoint(&pool, &mut writers, config, out_dir, controller, false)?;
        }
    };
    // Leave the service at once: the simulator keeps its shared memory until its
    // recorders have left.
    drop(held);
    drop(sub);
    summary.complete = outcome.is_ok()
        && summary.ticks_missed == 0
        && summary.transitions_published == Some(summary.transitions_received);
    checkpoint(&pool, &mut writers, config, out_dir, controller, summary.complete)?;
    for w in writers {
        w.writer.finish()?;
    }
    outcome.map(|()| summary)
}

/// One streaming CSV writer per slot of the run, in `out_dir`.
fn slot_writers(
    config: &ServeConfig,
    catalog: &Catalog,
    out_dir: &Path,
    slots: &[(Arc<PatientParams>, u32)],
) -> anyhow::Result<Vec<SlotWriter>> {
    slots
        .iter()
        .map(|(p, copy)| {
            let path = out_dir.join(slot_file_name(p, *copy, config.run.copies));
            Ok(SlotWriter {
                patient: Arc::clone(p),
                copy: *copy,
                action_max_u_per_min: config.action_max_u_per_min(catalog, p)?,
                writer: CsvTransitionWriter::create_streaming_with_buffer(&path, &p.name, RECORDER_FILE_BUFFER)?,
            })
        })
        .collect()
}

/// The data ticks among `batches` (in order, duplicates dropped, missed ticks counted
/// from `next_tick`, which moves past them), and why the recording stops, if one says so:
/// the end of the run (its published count kept) or a batch that is not this run's.
fn accept_batches<'a>(
    batches: impl Iterator<Item = (&'a BatchHeader, &'a [TransitionRecord])>,
    n: usize,
    next_tick: &mut u64,
    summary: &mut RecordSummary,
) -> (Vec<&'a [TransitionRecord]>, Option<anyhow::Result<()>>) {
    let mut ticks = Vec::new();
    for (header, payload) in batches {
        match accept(header, payload, n, *next_tick) {
            Accepted::Data(tick, rows) => {
                summary.ticks_missed += tick - *next_tick;
                *next_tick = tick + 1;
                ticks.push(rows);
            }
            Accepted::Duplicate => {}
            Accepted::End(published_ticks, cohort) => {
                summary.transitions_published = Some(published_ticks.saturating_mul(u64::from(cohort)));
                summary.ticks_missed += published_ticks.saturating_sub(*next_tick);
                return (ticks, Some(Ok(())));
            }
            Accepted::Invalid(why) => return (ticks, Some(Err(anyhow::anyhow!(why)))),
        }
    }
    (ticks, None)
}

/// Cohorts of at least this many slots are formatted on the rayon pool: one CSV row costs
/// a few microseconds, so a large cohort's batch would otherwise keep one core busy while
/// the other waits (the recorder is then the pipeline's bottleneck).
const PARALLEL_SLOTS: usize = 32;

/// How long the recorder blocks between looks at its queue when no notification comes
/// (the simulator notifies once per `RECORDER_BATCH` ticks and at the end).
const RECORDER_WAKE: Duration = Duration::from_millis(250);

/// Write buffer per file, bytes. Rows arrive in chunks of up to `RECORDER_BATCH` per file
/// (~0.7 KB each); a chunk this large or larger bypasses the buffer.
const RECORDER_FILE_BUFFER: usize = 8 << 10;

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
                        tracing::warn!("trainer: cannot lower the recorder threads' priority to nice {target} ({e}); they run at the caller's nice {own}");
                    });
                }
            }
        })
        .build()
        .context("starting the recorder's formatting threads")
}

/// What one received batch is to the recorder.
enum Accepted<'a> {
    /// A tick's rows, in slot order.
    Data(u64, &'a [TransitionRecord]),
    /// A batch of a tick already written (ignored).
    Duplicate,
    /// The end-of-run batch: ticks published, cohort size.
    End(u64, u32),
    /// A batch that ends the recording with this error.
    Invalid(String),
}

/// Checks one batch against the recorder's cohort of `n` slots at `next_tick`.
fn accept<'a>(h: &BatchHeader, rows: &'a [TransitionRecord], n: usize, next_tick: u64) -> Accepted<'a> {
    match ipc_types::check_batch(h, rows, n) {
        Err(e) => Accepted::Invalid(format!("transition batch refused: {e}")),
        Ok(Batch::EndOfRun { tick, cohort_size }) => Accepted::End(tick, cohort_size),
        // a batch of an earlier tick cannot arrive twice; ignore defensively
        Ok(Batch::Data { tick }) if tick < next_tick => Accepted::Duplicate,
        Ok(Batch::Data { tick }) => Accepted::Data(tick, rows),
    }
}

/// Appends consecutive ticks' rows, `ticks[k][i]` to slot i's file: each file gets its
/// rows of all the ticks in one write, formatted into a scratch buffer per thread.
fn write_ticks(
    pool: &rayon::ThreadPool,
    writers: &mut [SlotWriter],
    ticks: &[&[TransitionRecord]],
) -> sim_server::Result<()> {
    if ticks.is_empty() {
        return Ok(());
    }
    let write = |scratch: &mut String, (i, w): (usize, &mut SlotWriter)| {
        w.writer.write_rows(ticks.iter().map(|rows| row_of_record(&rows[i])), scratch)
    };
    if writers.len() < PARALLEL_SLOTS {
        let mut scratch = String::new();
        writers.iter_mut().enumerate().try_for_each(|x| write(&mut scratch, x))
    } else {
        pool.install(|| writers.par_iter_mut().enumerate().try_for_each_init(String::new, write))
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
    use ipc_types::{BatchKind, MESSAGE_VERSION};
    use sim_server::ipc_convert::transition_record;
    use sim_server::{Cohort, SimConfig};

    fn data(tick: u64, n: usize) -> BatchHeader {
        BatchHeader { version: MESSAGE_VERSION, kind: BatchKind::Data as u32, tick, cohort_size: n as u32, reserved: 0 }
    }

    fn records(n: usize) -> Vec<TransitionRecord> {
        (0..n).map(|i| TransitionRecord { slot: i as u32, ..Default::default() }).collect()
    }

    #[test]
    fn batches_are_checked_before_they_are_written() {
        let rows = records(3);
        assert!(matches!(accept(&data(4, 3), &rows, 3, 2), Accepted::Data(4, r) if r.len() == 3));
        assert!(matches!(accept(&data(1, 3), &rows, 3, 2), Accepted::Duplicate));
        let end = BatchHeader { kind: BatchKind::EndOfRun as u32, ..data(9, 3) };
        assert!(matches!(accept(&end, &[], 3, 2), Accepted::End(9, 3)));
        let version = BatchHeader { version: MESSAGE_VERSION + 1, ..data(2, 3) };
        assert!(matches!(accept(&version, &rows, 3, 2), Accepted::Invalid(m) if m.contains("message version")));
        assert!(matches!(accept(&data(2, 3), &rows, 4, 2), Accepted::Invalid(m) if m.contains("same --config")));
        let mut swapped = records(3);
        swapped.swap(0, 1);
        assert!(matches!(accept(&data(2, 3), &swapped, 3, 2), Accepted::Invalid(m) if m.contains("out of order")));
    }

    /// Ticks written together give each file the bytes that writing them one by one gives,
    /// on the sequential path (few slots) and on the pool (many).
    #[test]
    fn chunked_ticks_write_the_same_bytes_as_single_ticks() {
        let catalog = Catalog::embedded();
        let patients = catalog.select("adult#003").expect("patient");
        let pool = formatting_pool(0).expect("pool");
        for n in [3, PARALLEL_SLOTS + 5] {
            let mut cohort = Cohort::new(&catalog, SimConfig::default(), &patients, n as u32, 7).expect("cohort");
            let ticks: Vec<Vec<TransitionRecord>> = (0..5)
                .map(|k| {
                    let doses = vec![if k == 2 { f64::NAN } else { 0.02 }; n];
                    cohort.step(&doses).expect("step").iter().map(transition_record).collect()
                })
                .collect();
            let dir = tempfile::tempdir().expect("tmp");
            let open = |tag: &str| -> Vec<SlotWriter> {
                (0..n)
                    .map(|i| SlotWriter {
                        patient: Arc::clone(&patients[0]),
                        copy: i as u32,
                        action_max_u_per_min: 0.1,
                        writer: CsvTransitionWriter::create_streaming_with_buffer(
                            &dir.path().join(format!("{tag}-{i}.csv")),
                            "adult#003",
                            RECORDER_FILE_BUFFER,
                        )
                        .expect("file"),
                    })
                    .collect()
            };
            let (mut one, mut chunked) = (open("one"), open("chunked"));
            for t in &ticks {
                write_ticks(&pool, &mut one, &[t]).expect("one tick");
            }
            let refs: Vec<&[TransitionRecord]> = ticks.iter().map(Vec::as_slice).collect();
            write_ticks(&pool, &mut chunked, &refs[..2]).expect("two ticks");
            write_ticks(&pool, &mut chunked, &[]).expect("no tick");
            write_ticks(&pool, &mut chunked, &refs[2..]).expect("three ticks");
            for w in one.into_iter().chain(chunked) {
                w.writer.finish().expect("finish");
            }
            for i in 0..n {
                let read =
                    |tag: &str| std::fs::read_to_string(dir.path().join(format!("{tag}-{i}.csv"))).expect("read");
                let (a, b) = (read("one"), read("chunked"));
                assert_eq!(a.lines().count(), 6, "header and five rows");
                assert_eq!(a, b, "slot {i} of {n}");
            }
        }
    }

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
