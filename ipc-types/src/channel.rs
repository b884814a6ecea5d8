//! The agreed iceoryx2 services of one run and their quality of service, opened the same
//! way by every process (an overflow setting that differs would make opening fail). The
//! run name comes in; publishers, subscribers, notifiers and listeners come out.
//!
//! - observations and doses: latest-wins (safe overflow), one message per tick;
//! - transitions: lossless (no overflow); a slow recorder applies back-pressure, and the
//!   publisher gives up on it after a timeout so a dead recorder cannot hang the run;
//! - one event service per direction to wake a blocked peer;
//! - control: λ commands to the controller as requests, each answered (taken or refused,
//!   and from which tick) once the controller has read it between two ticks.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;

use crate::{BatchHeader, DoseRecord, LambdaCommand, LambdaReply, ObservationRecord, ServiceNames, TransitionRecord};

/// The iceoryx2 service flavour used by every process (inter-process, shared memory).
pub type Ipc = ipc::Service;

/// Failure to set up or use a service; the message names the service and the cause.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 {what} '{name}': {cause}. If a previous run crashed, its resources are cleaned when the next node starts; check that /dev/shm is writable and that every process uses the same paint-rs version")]
pub struct ChannelError {
    /// What failed (node, service, port).
    pub what: &'static str,
    /// Service or node name.
    pub name: String,
    /// The iceoryx2 error.
    pub cause: String,
}

fn err<'a, E: core::fmt::Debug>(what: &'static str, name: &'a str) -> impl FnOnce(E) -> ChannelError + 'a {
    move |e| ChannelError { what, name: name.to_owned(), cause: format!("{e:?}") }
}

/// Subscriber queue of the transitions service, in batches (ticks).
pub const TRANSITION_BUFFER: usize = 64;
/// Recorders that may subscribe to one run's transitions at once.
pub const TRANSITION_SUBSCRIBERS: usize = 4;
/// The recorder is woken once per this many tick batches (and at the end of the run) and
/// holds up to this many at once, so it writes each file in chunks of rows rather than
/// one row per tick.
pub const RECORDER_BATCH: usize = 32;

type PubSub<P> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [P], BatchHeader>;
type Event = iceoryx2::service::port_factory::event::PortFactory<Ipc>;
type Control = iceoryx2::service::port_factory::request_response::PortFactory<Ipc, LambdaCommand, (), LambdaReply, ()>;
/// The controller's end of the control service.
pub type ControlServer = iceoryx2::port::server::Server<Ipc, LambdaCommand, (), LambdaReply, ()>;
/// An operator's end of the control service.
pub type ControlClient = iceoryx2::port::client::Client<Ipc, LambdaCommand, (), LambdaReply, ()>;

/// Which side of the run a process is; it opens only the services it uses, so its death
/// (and the cleanup of its node) never touches the others' services.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// sim-server: observations out, doses in, transitions out.
    Simulator,
    /// controller: observations in, doses out.
    Controller,
    /// trainer recorder: transitions in.
    Recorder,
    /// an operator (`controller set-lambda`, the sketch page): λ commands out.
    Operator,
}

/// The services of one run, as far as this process's role needs them.
#[derive(Debug)]
pub struct Channels {
    /// This process's node.
    pub node: Node<Ipc>,
    /// Names of the services.
    pub names: ServiceNames,
    observations: Option<PubSub<ObservationRecord>>,
    doses: Option<PubSub<DoseRecord>>,
    transitions: Option<PubSub<TransitionRecord>>,
    observations_ready: Option<Event>,
    doses_ready: Option<Event>,
    transitions_ready: Option<Event>,
    control: Option<Control>,
}

fn missing(what: &'static str, name: &str) -> ChannelError {
    ChannelError { what, name: name.to_owned(), cause: "not opened for this process's role".into() }
}

impl Channels {
    /// Creates this process's node (`node_name`) and opens or creates the services `role`
    /// uses.
    pub fn open(run: &str, node_name: &str, role: Role) -> Result<Self, ChannelError> {
        set_log_level(LogLevel::Error);
        let names = ServiceNames::new(run);
        let node = NodeBuilder::new()
            .name(&NodeName::new(node_name).map_err(err("node name", node_name))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(err("node", node_name))?;
        // Clean what crashed runs left behind (dead nodes' shared memory and ports) before
        // any port exists, waiting for a cleanup another process is doing.
        let _ = node.blocking_cleanup_dead_nodes(Duration::from_secs(2));
        let service_name = |n: &str| ServiceName::new(n).map_err(err("service name", n));
        let (sim, ctl, rec) = (role == Role::Simulator, role == Role::Controller, role == Role::Recorder);
        let observations = if sim || ctl {
            Some(
                node.service_builder(&service_name(&names.observations)?)
                    .publish_subscribe::<[ObservationRecord]>()
                    .user_header::<BatchHeader>()
                    .max_publishers(2)
                    .max_subscribers(8)
                    .subscriber_max_buffer_size(4)
                    .enable_safe_overflow(true)
                    .open_or_create()
                    .map_err(err("service", &names.observations))?,
            )
        } else {
            None
        };
        let doses = if sim || ctl {
            Some(
                node.service_builder(&service_name(&names.doses)?)
                    .publish_subscribe::<[DoseRecord]>()
                    .user_header::<BatchHeader>()
                    .max_publishers(8)
                    .max_subscribers(2)
                    .subscriber_max_buffer_size(4)
                    .enable_safe_overflow(true)
                    .open_or_create()
                    .map_err(err("service", &names.doses))?,
            )
        } else {
            None
        };
        let transitions = if sim || rec {
            Some(
                node.service_builder(&service_name(&names.transitions)?)
                    .publish_subscribe::<[TransitionRecord]>()
                    .user_header::<BatchHeader>()
                    .max_publishers(2)
                    // a recorder and one restarted beside it, with room to spare: the
                    // publisher's shared memory (zeroed at its start) holds
                    // (queue + borrowed) batches per possible subscriber, 165 MB at 1,024
                    // slots for 4
                    .max_subscribers(TRANSITION_SUBSCRIBERS)
                    .subscriber_max_buffer_size(TRANSITION_BUFFER)
                    .subscriber_max_borrowed_samples(RECORDER_BATCH)
                    .enable_safe_overflow(false)
                    .open_or_create()
                    .map_err(err("service", &names.transitions))?,
            )
        } else {
            None
        };
        let event = |open: bool, n: String| -> Result<Option<Event>, ChannelError> {
            if !open {
                return Ok(None);
            }
            node.service_builder(&service_name(&n)?)
                .event()
                .max_notifiers(8)
                .max_listeners(8)
                .open_or_create()
                .map(Some)
                .map_err(err("event service", &n))
        };
        let control = if ctl || role == Role::Operator {
            Some(
                node.service_builder(&service_name(&names.control)?)
                    .request_response::<LambdaCommand, LambdaReply>()
                    .max_servers(2)
                    .max_clients(8)
                    .open_or_create()
                    .map_err(err("service", &names.control))?,
            )
        } else {
            None
        };
        let observations_ready = event(sim || ctl, format!("{}.ready", names.observations))?;
        let doses_ready = event(sim || ctl, format!("{}.ready", names.doses))?;
        let transitions_ready = event(sim || rec, format!("{}.ready", names.transitions))?;
        Ok(Self {
            node,
            names,
            observations,
            doses,
            transitions,
            observations_ready,
            doses_ready,
            transitions_ready,
            control,
        })
    }

    fn obs(&self) -> Result<&PubSub<ObservationRecord>, ChannelError> {
        self.observations.as_ref().ok_or_else(|| missing("service", &self.names.observations))
    }

    fn dose(&self) -> Result<&PubSub<DoseRecord>, ChannelError> {
        self.doses.as_ref().ok_or_else(|| missing("service", &self.names.doses))
    }

    fn tr(&self) -> Result<&PubSub<TransitionRecord>, ChannelError> {
        self.transitions.as_ref().ok_or_else(|| missing("service", &self.names.transitions))
    }

    fn ready<'a>(&self, e: &'a Option<Event>, name: &str) -> Result<&'a Event, ChannelError> {
        e.as_ref().ok_or_else(|| missing("event service", name))
    }

    /// Subscribers of the observations service now (dead ones count until cleaned up).
    pub fn observation_subscribers(&self) -> usize {
        self.observations.as_ref().map_or(0, |s| s.dynamic_config().number_of_subscribers())
    }

    /// Subscribers of the transitions service now.
    pub fn transition_subscribers(&self) -> usize {
        self.transitions.as_ref().map_or(0, |s| s.dynamic_config().number_of_subscribers())
    }

    /// Removes the ports of processes that died.
    pub fn cleanup_dead_peers(&self) -> usize {
        let state = self.node.blocking_cleanup_dead_nodes(Duration::from_millis(500));
        state.cleanups as usize
    }

    /// The observations publisher (sim-server).
    pub fn observation_publisher(
        &self,
        cohort_size: usize,
    ) -> Result<Publisher<Ipc, [ObservationRecord], BatchHeader>, ChannelError> {
        self.obs()?
            .publisher_builder()
            .initial_max_slice_len(cohort_size)
            .create()
            .map_err(err("publisher", &self.names.observations))
    }

    /// The observations subscriber (controller).
    pub fn observation_subscriber(&self) -> Result<Subscriber<Ipc, [ObservationRecord], BatchHeader>, ChannelError> {
        self.obs()?.subscriber_builder().create().map_err(err("subscriber", &self.names.observations))
    }

    /// The doses publisher (controller).
    pub fn dose_publisher(
        &self,
        cohort_size: usize,
    ) -> Result<Publisher<Ipc, [DoseRecord], BatchHeader>, ChannelError> {
        self.dose()?
            .publisher_builder()
            .initial_max_slice_len(cohort_size)
            .create()
            .map_err(err("publisher", &self.names.doses))
    }

    /// The doses subscriber (sim-server).
    pub fn dose_subscriber(&self) -> Result<Subscriber<Ipc, [DoseRecord], BatchHeader>, ChannelError> {
        self.dose()?.subscriber_builder().create().map_err(err("subscriber", &self.names.doses))
    }

    /// The transitions publisher (sim-server): waits for a full recorder queue up to
    /// `give_up_after`, then discards that batch for that recorder (the caller sees it in
    /// the delivery count and reports the loss).
    pub fn transition_publisher(
        &self,
        cohort_size: usize,
        give_up_after: Duration,
    ) -> Result<Publisher<Ipc, [TransitionRecord], BatchHeader>, ChannelError> {
        self.tr()?
            .publisher_builder()
            .initial_max_slice_len(cohort_size)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                if info.elapsed_time > give_up_after {
                    BackpressureAction::DiscardData
                } else {
                    std::thread::yield_now();
                    BackpressureAction::Retry
                }
            })
            .create()
            .map_err(err("publisher", &self.names.transitions))
    }

    /// The transitions subscriber (trainer).
    pub fn transition_subscriber(&self) -> Result<Subscriber<Ipc, [TransitionRecord], BatchHeader>, ChannelError> {
        self.tr()?
            .subscriber_builder()
            .buffer_size(TRANSITION_BUFFER)
            .create()
            .map_err(err("subscriber", &self.names.transitions))
    }

    /// The λ-command client (an operator).
    pub fn control_client(&self) -> Result<ControlClient, ChannelError> {
        let control = self.control.as_ref().ok_or_else(|| missing("service", &self.names.control))?;
        control.client_builder().create().map_err(err("client", &self.names.control))
    }

    /// The λ-command server (the controller).
    pub fn control_server(&self) -> Result<ControlServer, ChannelError> {
        let control = self.control.as_ref().ok_or_else(|| missing("service", &self.names.control))?;
        control.server_builder().create().map_err(err("server", &self.names.control))
    }

    /// Controllers answering λ commands now (dead ones count until cleaned up).
    pub fn control_servers(&self) -> usize {
        self.control.as_ref().map_or(0, |s| s.dynamic_config().number_of_servers())
    }

    /// Notifier: an observation batch was sent.
    pub fn observations_notifier(&self) -> Result<Notifier<Ipc>, ChannelError> {
        self.ready(&self.observations_ready, &self.names.observations)?
            .notifier_builder()
            .create()
            .map_err(err("notifier", &self.names.observations))
    }

    /// Listener: wakes when an observation batch was sent.
    pub fn observations_listener(&self) -> Result<Listener<Ipc>, ChannelError> {
        self.ready(&self.observations_ready, &self.names.observations)?
            .listener_builder()
            .create()
            .map_err(err("listener", &self.names.observations))
    }

    /// Notifier: a dose batch was sent.
    pub fn doses_notifier(&self) -> Result<Notifier<Ipc>, ChannelError> {
        self.ready(&self.doses_ready, &self.names.doses)?
            .notifier_builder()
            .create()
            .map_err(err("notifier", &self.names.doses))
    }

    /// Listener: wakes when a dose batch was sent.
    pub fn doses_listener(&self) -> Result<Listener<Ipc>, ChannelError> {
        self.ready(&self.doses_ready, &self.names.doses)?
            .listener_builder()
            .create()
            .map_err(err("listener", &self.names.doses))
    }

    /// Notifier: a transition batch was sent.
    pub fn transitions_notifier(&self) -> Result<Notifier<Ipc>, ChannelError> {
        self.ready(&self.transitions_ready, &self.names.transitions)?
            .notifier_builder()
            .create()
            .map_err(err("notifier", &self.names.transitions))
    }

    /// Listener: wakes when a transition batch was sent.
    pub fn transitions_listener(&self) -> Result<Listener<Ipc>, ChannelError> {
        self.ready(&self.transitions_ready, &self.names.transitions)?
            .listener_builder()
            .create()
            .map_err(err("listener", &self.names.transitions))
    }
}

/// Receives one batch. A receive error means a connection to a publisher that died (its
/// shared memory is gone): the dead peers are cleaned up so the live publishers are read
/// again, and the error is returned for the caller to log.
pub fn receive<P: core::fmt::Debug + ZeroCopySend>(
    channels: &Channels,
    subscriber: &Subscriber<Ipc, [P], BatchHeader>,
) -> Result<Option<iceoryx2::sample::Sample<Ipc, [P], BatchHeader>>, String> {
    match subscriber.receive() {
        Ok(sample) => Ok(sample),
        Err(e) => {
            let cleaned = channels.cleanup_dead_peers();
            Err(format!("{e:?} (cleaned up {cleaned} dead peer(s))"))
        }
    }
}

/// A spin budget that adapts to the peer: spin only while the last wait ended within the
/// budget. A peer that answers in microseconds is caught spinning (low latency); one that
/// takes longer than the budget (a large cohort stepping) is waited for blocking, so the
/// spinning does not take the CPU the peer needs on a two-core machine.
///
/// A blocked wait also pays the wake-up of both processes, so once both block, each
/// one's wait can stay above the budget although neither peer computes for that long: a
/// VM's slow spell of wake-ups (≈ 200 µs each) once left a whole collection at 430 µs a
/// tick against ≈ 40 (docs/decisions/0004-three-processes.md). So on two ticks of every
/// [`SPIN_PROBE_EVERY`] both peers spin [`SPIN_PROBE_FACTOR`] × the budget whatever their
/// last wait (the simulator waiting for that tick's doses, the controller for that tick's
/// observations): the first probe catches the blocked peer's answer without a wake-up of
/// its own, the second the answer of a peer that is spinning too, and two fast peers spin
/// again from there.
#[derive(Debug, Clone, Copy)]
pub struct AdaptiveSpin {
    budget: Duration,
    last_wait: Duration,
}

/// The period, in ticks, of [`AdaptiveSpin`]'s probes: against a peer that really is slow
/// (a large cohort stepping), they cost the spinner 2 × [`SPIN_PROBE_FACTOR`] × the budget
/// per 64 ticks.
pub const SPIN_PROBE_EVERY: u64 = 64;

/// How many budgets a probe spins: long enough for a blocked peer's wake-up and answer.
pub const SPIN_PROBE_FACTOR: u32 = 5;

impl AdaptiveSpin {
    /// A budget of `budget` (0 = always block).
    pub fn new(budget: Duration) -> Self {
        Self { budget, last_wait: Duration::ZERO }
    }

    /// The spin for the wait for the batch of `tick`.
    pub fn next(&self, tick: u64) -> Duration {
        if tick % SPIN_PROBE_EVERY < 2 {
            self.budget * SPIN_PROBE_FACTOR
        } else if self.last_wait <= self.budget {
            self.budget
        } else {
            Duration::ZERO
        }
    }

    /// Records how long the last wait took.
    pub fn record(&mut self, waited: Duration) {
        self.last_wait = waited;
    }
}

/// Waits for `poll` to return `Some`: spins for `spin` first (the peer usually answers in
/// microseconds), then blocks on `listener` in slices of at most `slice` until `deadline`.
/// Returns `None` when the deadline passes. Never sleeps in a loop.
pub fn wait_for<T>(
    listener: &Listener<Ipc>,
    spin: Duration,
    deadline: std::time::Instant,
    poll: impl FnMut() -> Option<T>,
) -> Option<T> {
    wait_for_sliced(listener, spin, deadline, Duration::from_millis(10), poll)
}

/// `wait_for`, blocking in slices of at most `slice`: between notifications, `poll` runs
/// once per slice. A consumer that is notified only every few batches (the recorder) uses
/// a longer slice so that it is not woken in between.
pub fn wait_for_sliced<T>(
    listener: &Listener<Ipc>,
    spin: Duration,
    deadline: std::time::Instant,
    slice: Duration,
    mut poll: impl FnMut() -> Option<T>,
) -> Option<T> {
    let start = std::time::Instant::now();
    loop {
        if let Some(v) = poll() {
            return Some(v);
        }
        let now = std::time::Instant::now();
        if now >= deadline {
            return None;
        }
        if now.duration_since(start) < spin {
            std::hint::spin_loop();
            continue;
        }
        // A notification that arrived while spinning is consumed here and the loop polls
        // again, so none is missed.
        let _ = listener.timed_wait(|_| {}, (deadline - now).min(slice));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_spin_stops_spinning_for_slow_peers() {
        let budget = Duration::from_micros(200);
        let mut s = AdaptiveSpin::new(budget);
        assert_eq!(s.next(5), budget);
        s.record(Duration::from_micros(30));
        assert_eq!(s.next(6), budget);
        s.record(Duration::from_micros(900));
        assert_eq!(s.next(7), Duration::ZERO);
        // blocked, except on the probe ticks
        assert_eq!(s.next(SPIN_PROBE_EVERY), budget * SPIN_PROBE_FACTOR);
        assert_eq!(s.next(SPIN_PROBE_EVERY + 1), budget * SPIN_PROBE_FACTOR);
        assert_eq!(s.next(SPIN_PROBE_EVERY + 2), Duration::ZERO);
        s.record(Duration::from_micros(50));
        assert_eq!(s.next(8), budget);
        assert_eq!(AdaptiveSpin::new(Duration::ZERO).next(0), Duration::ZERO);
    }

    /// A model of the two peers: each answers `work` µs after the other's message, and a
    /// peer that does not catch the message spinning pays `wake` µs to be woken. Returns
    /// the simulator's mean µs per tick over `ticks` ticks from a start where both block;
    /// `probe_ticks` false numbers the ticks so that none is a probe tick.
    fn mean_tick_us(ticks: u64, wake: u64, work: u64, probe_ticks: bool) -> f64 {
        let budget = Duration::from_micros(200);
        // (wait, woken) of a peer that spins `spin` for a message arriving after `arrival`
        let wait = |spin: Duration, arrival: u64| {
            if Duration::from_micros(arrival) <= spin {
                (arrival, false)
            } else {
                (arrival + wake, true)
            }
        };
        let (mut sim, mut ctl) = (AdaptiveSpin::new(budget), AdaptiveSpin::new(budget));
        sim.record(Duration::from_millis(1));
        ctl.record(Duration::from_millis(1));
        let number = |t: u64| if probe_ticks { t } else { 2 + t % (SPIN_PROBE_EVERY - 2) };
        let (mut sim_woken, mut total) = (true, 0);
        for tick in (0..ticks).map(number) {
            // the observations come after the simulator's wake-up (if it blocked for the
            // last doses) and its step
            let (ctl_wait, ctl_woken) = wait(ctl.next(tick), if sim_woken { wake } else { 0 } + work);
            ctl.record(Duration::from_micros(ctl_wait));
            // the doses come after the controller's wake-up and its answer
            let (sim_wait, woken) = wait(sim.next(tick), if ctl_woken { wake } else { 0 } + work);
            sim.record(Duration::from_micros(sim_wait));
            sim_woken = woken;
            total += sim_wait + work;
        }
        total as f64 / ticks as f64
    }

    #[test]
    fn both_peers_spin_again_after_a_slow_spell() {
        // 20 µs of work a side and 195 µs a wake-up: blocked, every wait is over the budget
        // (the 430 µs a tick of the slow collection)
        let trapped = mean_tick_us(6_400, 195, 20, false);
        assert!((trapped - 430.0).abs() < 1.0, "the model's trap: {trapped} µs a tick");
        let probed = mean_tick_us(6_400, 195, 20, true);
        assert!(probed < 50.0, "with probes both spin again: {probed} µs a tick");
        // a slow peer stays waited for blocking: the probes take CPU, not time
        let (slow, slow_unprobed) = (mean_tick_us(6_400, 15, 2_000, true), mean_tick_us(6_400, 15, 2_000, false));
        assert!((slow - slow_unprobed).abs() < 1.0, "{slow} against {slow_unprobed} µs a tick");
    }
}
