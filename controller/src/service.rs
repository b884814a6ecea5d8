//! `controller serve`: answers each observation batch with one batched dose computation.
//! Every dose passes the safety limits before it is sent. A batch from another message
//! version or another cohort size is a clear error: this controller was started with a
//! config that does not match the simulator's.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use ipc_types::channel::{receive, wait_for, AdaptiveSpin, Channels, ControlServer, Role};
use ipc_types::{Batch, BatchHeader, BatchKind, DoseRecord, LambdaCommand, LambdaReply, MESSAGE_VERSION};
use serde::{Deserialize, Serialize};
use sim_server::ipc_convert::observation_from_record;
use sim_server::run_config::ServeConfig;
use sim_server::Catalog;

use crate::policy::{build, Policy, PolicySpec};
use crate::safety::SafetyLimits;

/// What the service did.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ServiceSummary {
    /// Policy served.
    pub policy: String,
    /// Observation batches answered.
    pub batches: u64,
    /// Batches skipped because a newer one was already waiting.
    pub skipped_batches: u64,
    /// Doses the safety limits replaced by the scheduled basal.
    pub doses_replaced: u64,
    /// λ commands taken (a slider policy).
    pub lambda_changes: u64,
    /// λ commands refused (beyond the safe range, not a slider, another message version).
    pub lambda_refused: u64,
    /// The λ served at the end (a slider policy).
    pub lambda: Option<f64>,
}

/// Takes every λ command waiting: each is applied from this tick's doses on, or refused
/// with its reason; both are logged and answered with the tick they take effect at.
fn take_lambda_commands(server: &ControlServer, policy: &mut dyn Policy, tick: u64, summary: &mut ServiceSummary) {
    loop {
        let request = match server.receive() {
            Ok(Some(request)) => request,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!("controller: receiving λ commands: {e:?}");
                return;
            }
        };
        let command = *request.payload();
        let taken = if command.version != MESSAGE_VERSION {
            Err(format!("message version {} (this controller's: {MESSAGE_VERSION})", command.version))
        } else {
            policy.set_lambda(command.lambda)
        };
        match &taken {
            Ok(()) => {
                summary.lambda_changes += 1;
                tracing::info!("controller: λ = {} from tick {tick} (command {})", command.lambda, command.sequence);
            }
            Err(e) => {
                summary.lambda_refused += 1;
                let now = policy.lambda().map_or("none".to_string(), |l| l.to_string());
                tracing::warn!("controller: λ command {} refused: {e}; λ stays {now}", command.sequence);
            }
        }
        let reply = LambdaReply {
            version: MESSAGE_VERSION,
            taken: u32::from(taken.is_ok()),
            sequence: command.sequence,
            lambda: policy.lambda().unwrap_or(f64::NAN),
            from_tick: tick,
        };
        if let Err(e) = request.send_copy(reply) {
            tracing::warn!("controller: answering λ command {}: {e:?}", command.sequence);
        }
    }
}

/// Sends one λ command to the controller of the run `run` and waits for its answer: taken
/// (from the tick it names) or refused (the reason is in the controller's log). An error
/// when no controller answers within `timeout`.
pub fn send_lambda(run: &str, lambda: f64, sequence: u64, timeout: Duration) -> anyhow::Result<LambdaReply> {
    if !(lambda.is_finite() && lambda >= 0.0) {
        bail!("λ = {lambda} is not a number >= 0 (0 is π_priori)");
    }
    let ch = Channels::open(run, &format!("operator-{}", std::process::id()), Role::Operator)?;
    let client = ch.control_client()?;
    let since = Instant::now();
    let no_answer = || {
        anyhow::anyhow!(
            "no controller of run '{run}' answered within {} s: is `controller serve` running with run.name = \"{run}\" (and its simulator ticking)?",
            timeout.as_secs_f64()
        )
    };
    while ch.control_servers() == 0 {
        if since.elapsed() > timeout {
            return Err(no_answer());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let command = LambdaCommand { version: MESSAGE_VERSION, reserved: 0, sequence, lambda };
    let pending = client.send_copy(command).map_err(|e| anyhow::anyhow!("{e:?}")).context("sending the λ command")?;
    loop {
        match pending.receive().map_err(|e| anyhow::anyhow!("{e:?}")).context("receiving the controller's answer")? {
            Some(reply) => return Ok(*reply.payload()),
            None if since.elapsed() > timeout => return Err(no_answer()),
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

/// Serves `spec` (at `lambda`, for a slider policy) for the run in `config` until the
/// simulator sends its end-of-run batch, taking λ commands between batches.
// Long on purpose: the receive → act → send loop is the controller's whole protocol, kept
// in one place with its fallback and skip rules beside each other.
pub fn serve(
    spec: &PolicySpec,
    lambda: Option<f64>,
    config: &ServeConfig,
    catalog: &Catalog,
) -> anyhow::Result<ServiceSummary> {
    let (mut policy, slots) = build(spec, config, catalog)?;
    // a slider starts at --lambda, else at the λ it was saved with: either must be servable
    match (lambda, policy.lambda()) {
        (Some(lambda), _) => policy.set_lambda(lambda).map_err(|e| anyhow::anyhow!("--lambda: {e}"))?,
        (None, Some(saved)) => policy.set_lambda(saved).map_err(|e| {
            anyhow::anyhow!("{}: saved at {e}; serve it with --lambda L in its safe range", policy.name())
        })?,
        (None, None) => {}
    }
    let n = slots.len();
    let scheduled: Vec<f64> = slots.iter().map(|(p, _)| p.basal_u_per_min()).collect();
    let max = slots.iter().map(|(p, _)| config.action_max_u_per_min(catalog, p)).collect::<Result<Vec<f64>, _>>()?;
    let mut limits = SafetyLimits::new(scheduled, max);

    let ch = Channels::open(&config.run.name, "controller", Role::Controller)?;
    let sub = ch.observation_subscriber()?;
    let ready = ch.observations_listener()?;
    let publisher = ch.dose_publisher(n)?;
    let notify = ch.doses_notifier()?;
    let control = ch.control_server()?;
    // A simulator waiting for its peers looks again at once instead of at its next wake-up.
    let _ = notify.notify();
    let mut spin = AdaptiveSpin::new(Duration::from_micros(config.run.spin_us));
    let idle = Duration::from_secs_f64(config.run.idle_timeout_s);
    let mut summary = ServiceSummary { policy: policy.name(), lambda: policy.lambda(), ..Default::default() };
    let mut doses = vec![0.0; n];
    let mut observations = Vec::with_capacity(n);
    // the tick of the batch waited for (the spin probes on the simulator's ticks)
    let mut tick = 0u64;
    loop {
        let mut skipped = 0u64;
        let waiting_since = Instant::now();
        let sample = wait_for(&ready, spin.next(tick), waiting_since + idle, || {
            // Answer only the newest batch: older ones are past their deadline.
            let mut newest = None;
            loop {
                match receive(&ch, &sub) {
                    Ok(Some(s)) => {
                        skipped += u64::from(newest.is_some());
                        newest = Some(s);
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!("controller: receiving observations: {e}");
                        break;
                    }
                }
            }
            newest
        });
        spin.record(waiting_since.elapsed());
        summary.skipped_batches += skipped;
        let Some(sample) = sample else {
            bail!(
                "no observation batch for {} s: is `sim-server serve` running with run.name = \"{}\"?",
                config.run.idle_timeout_s,
                config.run.name
            );
        };
        let h: BatchHeader = *sample.user_header();
        // (wrapping: the header is checked only below, and a corrupt tick must be refused there)
        tick = h.tick.wrapping_add(1);
        match ipc_types::check_batch(&h, sample.payload(), n) {
            Ok(Batch::EndOfRun { .. }) => {
                summary.lambda = policy.lambda();
                return Ok(summary);
            }
            Ok(Batch::Data { .. }) => {}
            Err(e) => bail!(
                "observation batch refused: {e} (this controller's config: {}, {} copies)",
                config.run.patients,
                config.run.copies
            ),
        }
        observations.clear();
        observations.extend(sample.payload().iter().map(observation_from_record));
        drop(sample);
        take_lambda_commands(&control, policy.as_mut(), h.tick, &mut summary);
        policy.act(&observations, &mut doses);
        summary.doses_replaced += limits.apply(&mut doses) as u64;
        let mut out =
            publisher.loan_slice_uninit(n).map_err(|e| anyhow::anyhow!("{e:?}")).context("loaning a dose batch")?;
        *out.user_header_mut() = BatchHeader {
            version: MESSAGE_VERSION,
            kind: BatchKind::Data as u32,
            tick: h.tick,
            cohort_size: n as u32,
            reserved: 0,
        };
        out.write_from_fn(|i| DoseRecord { slot: i as u32, reserved: 0, basal_u_per_min: doses[i] })
            .send()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .context("sending a dose batch")?;
        let _ = notify.notify();
        summary.batches += 1;
    }
}
