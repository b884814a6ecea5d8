//! `sim-server serve`: the simulator service. Each tick it publishes the cohort's
//! observation batch, waits (spin, then block on an event) for the dose batch of that
//! tick, steps every patient in parallel and publishes the transition batch. A dose batch
//! that is late, stale, malformed or from another cohort is never used: the slot gets its
//! scheduled basal, and the fallback is counted and logged. A recorder that cannot keep
//! up is waited for up to a timeout, then its loss is counted and reported.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use ipc_types::channel::{receive, wait_for, AdaptiveSpin, ChannelError, Channels, Ipc, Role, RECORDER_BATCH};
use ipc_types::{
    Batch, BatchHeader, BatchKind, DoseRecord, ObservationRecord, TransitionRecord, MESSAGE_VERSION,
    TRANSITION_DOSE_FALLBACK, TRANSITION_TRUNCATED,
};
use serde::{Deserialize, Serialize};

use crate::cohort::Cohort;
use crate::error::{Result, SimError};
use crate::ipc_convert::{observation_record, transition_record};
use crate::params::Catalog;
use crate::run_config::{RecorderLoss, RunConfig, ServeConfig};

/// What a run did.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ServeSummary {
    /// Ticks simulated.
    pub ticks: u64,
    /// Patients (slots) in the cohort.
    pub patients: usize,
    /// Transitions published (ticks × patients).
    pub transitions_published: u64,
    /// Transition batches no recorder received (back-pressure timeout or no recorder).
    pub transition_batches_lost: u64,
    /// Transition batches sent again because a subscribed recorder did not get them.
    pub transition_batches_resent: u64,
    /// Ticks whose doses came from the scheduled basal because no valid batch arrived
    /// before the deadline.
    pub deadline_fallback_ticks: u64,
    /// Dose batches discarded: stale tick, wrong cohort size, wrong version.
    pub rejected_dose_batches: u64,
    /// Single doses replaced by the scheduled basal (not finite or out of range).
    pub invalid_doses: u64,
    /// Time spent waiting for dose batches after the observations were sent, s (the
    /// controller's compute and the wake-ups).
    pub dose_wait_s: f64,
    /// Time spent stepping the cohort, s.
    pub step_s: f64,
    /// Time spent sending transition batches, s: normally microseconds a tick; more means
    /// the recorder's queue was full and held the simulator up (the recorder is the
    /// bottleneck).
    pub recorder_wait_s: f64,
    /// Whether the run stopped early because the recorder was lost.
    pub stopped_early: bool,
    /// Wall time of the tick loop, s.
    pub wall_s: f64,
    /// Transitions per second.
    pub transitions_per_s: f64,
    /// Observation → dose round trip (send of the observations to receipt of the valid
    /// dose batch, controller compute included), median over the answered ticks, µs.
    pub round_trip_p50_us: f64,
    /// The same, 99th percentile, µs.
    pub round_trip_p99_us: f64,
}

/// The `q`-quantile (0–1) of `values` (sorted in place), nearest rank; 0 when empty.
fn quantile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    values[rank - 1]
}

fn channel(e: ChannelError) -> SimError {
    SimError::Ipc(e.to_string())
}

/// What a received dose batch is worth.
enum DoseBatch {
    /// The doses of this tick.
    Valid(Vec<f64>),
    /// Not usable; the reason is logged.
    Rejected(String),
    /// For an earlier tick (a slow controller catching up).
    Stale,
}

fn check_doses(header: &BatchHeader, doses: &[DoseRecord], tick: u64, cohort_size: usize) -> DoseBatch {
    match ipc_types::check_batch(header, doses, cohort_size) {
        Err(e) => DoseBatch::Rejected(format!("dose batch refused: {e}")),
        Ok(Batch::EndOfRun { .. }) => {
            DoseBatch::Rejected("a dose batch marked end of run: only the simulator ends a run".into())
        }
        Ok(Batch::Data { tick: t }) if t < tick => DoseBatch::Stale,
        Ok(Batch::Data { tick: t }) if t > tick => {
            DoseBatch::Rejected(format!("dose batch for tick {t} while at tick {tick}"))
        }
        Ok(Batch::Data { .. }) => DoseBatch::Valid(doses.iter().map(|d| d.basal_u_per_min).collect()),
    }
}

fn header(kind: BatchKind, tick: u64, cohort_size: usize) -> BatchHeader {
    BatchHeader { version: MESSAGE_VERSION, kind: kind as u32, tick, cohort_size: cohort_size as u32, reserved: 0 }
}

/// Runs the service until `run.ticks` ticks are done (or the recorder is lost with
/// `on_recorder_loss = "stop"`). The tick loop runs on a thread of its own rayon pool, so
/// each tick's parallel step starts and joins on the calling worker instead of waking a
/// blocked thread outside the pool twice per tick.
pub fn serve(catalog: &Catalog, config: &ServeConfig) -> Result<ServeSummary> {
    let pool = rayon::ThreadPoolBuilder::new()
        .thread_name(|i| format!("sim-{i}"))
        .build()
        .map_err(|e| SimError::InvalidInput(format!("cannot start the simulator's threads: {e}")))?;
    pool.install(|| serve_in_pool(catalog, config))
}

/// The simulator's ports on the run's channels.
struct Ports {
    ch: Channels,
    obs_pub: Publisher<Ipc, [ObservationRecord], BatchHeader>,
    obs_ready: Notifier<Ipc>,
    dose_sub: Subscriber<Ipc, [DoseRecord], BatchHeader>,
    dose_ready: Listener<Ipc>,
    tr_pub: Publisher<Ipc, [TransitionRecord], BatchHeader>,
    tr_ready: Notifier<Ipc>,
    /// How long one transition batch waits for a full recorder queue.
    recorder_timeout: Duration,
}

impl Ports {
    fn open(config: &ServeConfig, n: usize) -> Result<Self> {
        let run = &config.run;
        let ch = Channels::open(&run.name, "sim-server", Role::Simulator).map_err(channel)?;
        let recorder_timeout = Duration::from_secs_f64(run.recorder_timeout_ms / 1000.0);
        Ok(Self {
            obs_pub: ch.observation_publisher(n).map_err(channel)?,
            obs_ready: ch.observations_notifier().map_err(channel)?,
            dose_sub: ch.dose_subscriber().map_err(channel)?,
            dose_ready: ch.doses_listener().map_err(channel)?,
            tr_pub: ch.transition_publisher(n, recorder_timeout).map_err(channel)?,
            tr_ready: ch.transitions_notifier().map_err(channel)?,
            recorder_timeout,
            ch,
        })
    }

    /// Publishes the cohort's observations for `tick`; returns when they were sent.
    fn send_observations(&self, tick: u64, cohort: &Cohort) -> Result<Instant> {
        let n = cohort.slots().len();
        let mut sample = self
            .obs_pub
            .loan_slice_uninit(n)
            .map_err(|e| SimError::Ipc(format!("loaning an observation batch: {e:?}")))?;
        *sample.user_header_mut() = header(BatchKind::Data, tick, n);
        let slots = cohort.slots();
        let sample = sample.write_from_fn(|i| observation_record(&slots[i].observation()));
        let sent_at = Instant::now();
        sample.send().map_err(|e| SimError::Ipc(format!("sending observations: {e:?}")))?;
        let _ = self.obs_ready.notify();
        Ok(sent_at)
    }

    /// The controller's valid dose batch for `tick`, waited for (spinning `spin` first)
    /// until `deadline`; `None` past it. Stale and refused batches are counted in `summary`.
    fn await_doses(
        &self,
        tick: u64,
        n: usize,
        spin: Duration,
        deadline: Instant,
        summary: &mut ServeSummary,
    ) -> Option<Vec<f64>> {
        wait_for(&self.dose_ready, spin, deadline, || loop {
            match receive(&self.ch, &self.dose_sub) {
                Ok(Some(s)) => match check_doses(s.user_header(), s.payload(), tick, n) {
                    DoseBatch::Valid(d) => break Some(d),
                    DoseBatch::Stale => summary.rejected_dose_batches += 1,
                    DoseBatch::Rejected(why) => {
                        summary.rejected_dose_batches += 1;
                        // the first and then every 1,000th, so a misbehaving peer cannot flood the log
                        if summary.rejected_dose_batches % 1000 == 1 {
                            tracing::warn!(
                                "sim-server: tick {tick}: {why}; dosing the scheduled basal if no valid batch comes ({} rejected so far)",
                                summary.rejected_dose_batches
                            );
                        }
                    }
                },
                Ok(None) => break None,
                Err(e) => {
                    tracing::warn!("sim-server: tick {tick}: receiving doses: {e}");
                    break None;
                }
            }
        })
    }

    /// Publishes `tick`'s transitions (sent again while a subscribed recorder's connection
    /// is being rebuilt, up to the recorder timeout); returns how many recorders got them.
    fn publish_transitions(
        &self,
        tick: u64,
        records: &[TransitionRecord],
        summary: &mut ServeSummary,
    ) -> Result<usize> {
        let n = records.len();
        let sending = Instant::now();
        let give_up = sending + self.recorder_timeout;
        let delivered = loop {
            let mut sample = self
                .tr_pub
                .loan_slice_uninit(n)
                .map_err(|e| SimError::Ipc(format!("loaning a transition batch: {e:?}")))?;
            *sample.user_header_mut() = header(BatchKind::Data, tick, n);
            let delivered = sample
                .write_from_slice(records)
                .send()
                .map_err(|e| SimError::Ipc(format!("sending transitions: {e:?}")))?;
            if delivered > 0 || self.ch.transition_subscribers() == 0 || Instant::now() >= give_up {
                break delivered;
            }
            // A recorder is subscribed but this batch did not reach it: its connection was
            // being rebuilt (a dead peer's cleanup). Send again; it drops duplicates by tick.
            summary.transition_batches_resent += 1;
            std::thread::yield_now();
        };
        summary.recorder_wait_s += sending.elapsed().as_secs_f64();
        Ok(delivered)
    }
}

/// Whether the controller answers: the doses to give this tick, its own or, past the
/// deadline, every patient's scheduled basal (said once when it stops and once when it
/// answers again).
struct Fallback {
    scheduled: Vec<f64>,
    controller_missing: bool,
}

impl Fallback {
    fn doses(&mut self, tick: u64, doses: Option<Vec<f64>>, ports: &Ports, deadline_ms: f64) -> (Vec<f64>, bool) {
        match doses {
            Some(d) => {
                if self.controller_missing {
                    tracing::info!(
                        "sim-server: tick {tick}: controller answering again; its doses are used from now on"
                    );
                    self.controller_missing = false;
                }
                (d, false)
            }
            None => {
                if !self.controller_missing {
                    tracing::warn!(
                        "sim-server: tick {tick}: no valid dose batch within {deadline_ms:.1} ms; dosing every patient's scheduled basal until the controller answers"
                    );
                    self.controller_missing = true;
                    ports.ch.cleanup_dead_peers();
                }
                (self.scheduled.clone(), true)
            }
        }
    }
}

/// The tick loop, as the protocol runs: 1. observations, 2. doses or the scheduled basal
/// past the deadline, 3. the cohort's step, 4. transitions (then the next observations).
fn serve_in_pool(catalog: &Catalog, config: &ServeConfig) -> Result<ServeSummary> {
    let run = &config.run;
    let patients = catalog.select(&run.patients)?;
    let mut cohort = Cohort::new(catalog, config.sim.clone(), &patients, run.copies, run.seed)?;
    let n = cohort.slots().len();
    let scheduled: Vec<f64> = cohort.slots().iter().map(|s| s.params().basal_u_per_min()).collect();
    let mut fallback = Fallback { scheduled, controller_missing: false };
    let ports = Ports::open(config, n)?;

    wait_for_peers(&ports.ch, &ports.dose_ready, config)?;
    let deadline = Duration::from_secs_f64(run.dose_deadline_ms / 1000.0);
    let mut spin = AdaptiveSpin::new(Duration::from_micros(run.spin_us));
    let mut summary = ServeSummary { patients: n, ..Default::default() };
    let mut round_trips_us = Vec::with_capacity(run.ticks.min(1 << 20) as usize);
    let mut records = vec![TransitionRecord::default(); n];
    let start = Instant::now();
    // 1. observations (of the first tick here, of the next one right after each step)
    let mut sent_at = ports.send_observations(0, &cohort)?;
    for tick in 0..run.ticks {
        // 2. doses, or the scheduled basal past the deadline. The spin adapts to how long
        //    this process itself waited; the round trip counts from the observations' send.
        let waiting = Instant::now();
        let answer = ports.await_doses(tick, n, spin.next(tick), sent_at + deadline, &mut summary);
        spin.record(waiting.elapsed());
        let stepping = Instant::now();
        summary.dose_wait_s += stepping.duration_since(waiting).as_secs_f64();
        if answer.is_some() {
            round_trips_us.push(sent_at.elapsed().as_secs_f64() * 1e6);
        }
        let (doses, fell_back) = fallback.doses(tick, answer, &ports, run.dose_deadline_ms);
        summary.deadline_fallback_ticks += u64::from(fell_back);

        // 3. step, each slot's record written by the thread that stepped it into a buffer
        //    kept across ticks (no allocation per tick)
        let last = tick + 1 == run.ticks;
        cohort.step_into(&doses, &mut records, |t| {
            let mut r = transition_record(t);
            if last && !t.terminated {
                r.flags |= TRANSITION_TRUNCATED; // the data ends here
            }
            r
        })?;
        summary.step_s += stepping.elapsed().as_secs_f64();
        summary.invalid_doses += records.iter().filter(|r| r.flags & TRANSITION_DOSE_FALLBACK != 0).count() as u64;
        // 4. transitions, then the next tick's observations. (Sending the observations
        //    first, so that the controller computes while the transitions are copied, was
        //    measured ~4 % slower at 1,024 patients: the two orders in the same runs.)
        let delivered = ports.publish_transitions(tick, &records, &mut summary)?;
        // The recorder is woken once per RECORDER_BATCH ticks and writes them together.
        if last || (tick + 1).is_multiple_of(RECORDER_BATCH as u64) {
            let _ = ports.tr_ready.notify();
        }
        summary.ticks = tick + 1;
        summary.transitions_published += n as u64;
        if delivered == 0 && count_lost_batch(tick, &ports, run, &mut summary) {
            break;
        }
        // 1. the next tick's observations (after a stop there is no next tick to answer)
        if !last {
            sent_at = ports.send_observations(tick + 1, &cohort)?;
        }
    }
    summary.wall_s = start.elapsed().as_secs_f64();
    summary.transitions_per_s = summary.transitions_published as f64 / summary.wall_s;
    summary.round_trip_p50_us = quantile(&mut round_trips_us, 0.5);
    summary.round_trip_p99_us = quantile(&mut round_trips_us, 0.99);
    let recorders = end_of_run(&ports.obs_pub, &ports.tr_pub, summary.ticks, n);
    let _ = ports.obs_ready.notify();
    let _ = ports.tr_ready.notify();
    if recorders > 0 {
        await_recorders(&ports.ch, Duration::from_secs_f64(run.idle_timeout_s));
    }
    Ok(summary)
}

/// Counts a transition batch that reached no recorder (said at the first); returns whether
/// the run stops for it (`on_recorder_loss = "stop"`).
fn count_lost_batch(tick: u64, ports: &Ports, run: &RunConfig, summary: &mut ServeSummary) -> bool {
    summary.transition_batches_lost += 1;
    if summary.transition_batches_lost == 1 {
        tracing::warn!("sim-server: tick {tick}: the transition batch reached no recorder (none subscribed, or one stalled {:.0} ms); the loss is counted", run.recorder_timeout_ms);
        ports.ch.cleanup_dead_peers();
    }
    if run.on_recorder_loss == RecorderLoss::Stop {
        tracing::warn!("sim-server: stopping at tick {tick} as run.on_recorder_loss = \"stop\"");
        summary.stopped_early = true;
        return true;
    }
    false
}

/// Keeps the transitions publisher (and the shared memory its queued batches live in)
/// until every recorder that got the end-of-run batch has read to it and left, or `limit`
/// passes. A recorder can be many ticks behind at the end, and one that has not read yet
/// (a short run) could not reach the batches of a publisher that is already gone.
fn await_recorders(ch: &Channels, limit: Duration) {
    let start = Instant::now();
    let until = start + limit;
    let mut next_cleanup = start + Duration::from_millis(200);
    while ch.transition_subscribers() > 0 {
        let now = Instant::now();
        if now >= until {
            tracing::warn!(
                "sim-server: a recorder is still subscribed {:.0} s after the end of the run; exiting without waiting for it further",
                limit.as_secs_f64()
            );
            return;
        }
        if now >= next_cleanup {
            ch.cleanup_dead_peers(); // a recorder that died without leaving
            next_cleanup = Instant::now() + Duration::from_millis(500);
        }
        // no event announces a departure: look again in 2 ms (once, at the end of a run)
        std::thread::sleep((until - now).min(Duration::from_millis(2)));
    }
}

/// Sends the end-of-run batches; returns how many recorders got theirs.
fn end_of_run(
    obs_pub: &Publisher<Ipc, [ObservationRecord], BatchHeader>,
    tr_pub: &Publisher<Ipc, [TransitionRecord], BatchHeader>,
    ticks: u64,
    n: usize,
) -> usize {
    if let Ok(mut s) = obs_pub.loan_slice_uninit(0) {
        *s.user_header_mut() = header(BatchKind::EndOfRun, ticks, n);
        let _ = s.write_from_slice(&[]).send();
    }
    match tr_pub.loan_slice_uninit(0) {
        Ok(mut s) => {
            *s.user_header_mut() = header(BatchKind::EndOfRun, ticks, n);
            s.write_from_slice(&[]).send().unwrap_or(0)
        }
        Err(_) => 0,
    }
}

/// Waits until a controller (and, if required, a recorder) has subscribed: with no
/// history kept, batches sent before that would be lost.
fn wait_for_peers(ch: &Channels, listener: &Listener<Ipc>, config: &ServeConfig) -> Result<()> {
    let until = Instant::now() + Duration::from_secs_f64(config.run.startup_timeout_s);
    let ready = wait_for(listener, Duration::ZERO, until, || {
        let controller = ch.observation_subscribers() >= 1;
        let recorder = !config.run.require_recorder || ch.transition_subscribers() >= 1;
        (controller && recorder).then_some(())
    });
    ready.ok_or_else(|| {
        SimError::Ipc(format!(
            "no {} subscribed to run '{}' within {} s: start `controller serve --config FILE`{} with the same config",
            if ch.observation_subscribers() == 0 { "controller" } else { "recorder" },
            config.run.name,
            config.run.startup_timeout_s,
            if config.run.require_recorder { " and `trainer record --config FILE`" } else { "" }
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doses(n: usize) -> Vec<DoseRecord> {
        (0..n).map(|i| DoseRecord { slot: i as u32, reserved: 0, basal_u_per_min: 0.02 }).collect()
    }

    #[test]
    fn quantiles_by_nearest_rank() {
        let mut v = vec![5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(quantile(&mut v, 0.5), 3.0);
        assert_eq!(quantile(&mut v, 0.99), 5.0);
        assert_eq!(quantile(&mut [], 0.5), 0.0);
    }

    #[test]
    fn dose_batches_are_checked() {
        let ok = header(BatchKind::Data, 5, 3);
        assert!(matches!(check_doses(&ok, &doses(3), 5, 3), DoseBatch::Valid(d) if d == vec![0.02; 3]));
        assert!(matches!(check_doses(&ok, &doses(3), 6, 3), DoseBatch::Stale));
        assert!(
            matches!(check_doses(&ok, &doses(3), 4, 3), DoseBatch::Rejected(m) if m.contains("tick 5 while at tick 4"))
        );
        let wrong_version = BatchHeader { version: MESSAGE_VERSION + 1, ..ok };
        assert!(
            matches!(check_doses(&wrong_version, &doses(3), 5, 3), DoseBatch::Rejected(m) if m.contains("message version"))
        );
        let short = header(BatchKind::Data, 5, 2);
        assert!(
            matches!(check_doses(&short, &doses(2), 5, 3), DoseBatch::Rejected(m) if m.contains("cohort has 2 patients (2 records) but this receiver's config has 3"))
        );
        let end = header(BatchKind::EndOfRun, 5, 3);
        assert!(matches!(check_doses(&end, &doses(3), 5, 3), DoseBatch::Rejected(m) if m.contains("end of run")));
        let unknown = BatchHeader { kind: 7, ..ok };
        assert!(
            matches!(check_doses(&unknown, &doses(3), 5, 3), DoseBatch::Rejected(m) if m.contains("unknown batch kind 7"))
        );
        let mut shuffled = doses(3);
        shuffled.swap(0, 1);
        assert!(matches!(check_doses(&ok, &shuffled, 5, 3), DoseBatch::Rejected(m) if m.contains("out of order")));
    }
}
