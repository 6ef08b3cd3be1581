//! The agent's Zenoh link (interfaces §3): state at `telemetry_hz`, events as they
//! happen, the command queryable answering an `Ack`, the liveliness token, and the
//! heartbeat watchdog. Commands are applied by the control loop before their ack leaves.

mod station_clock;
mod watchdog;

pub use station_clock::StationClocks;
pub use watchdog::Watchdog;

use crate::control::Controller;
use proto::{keys, Ack, AckResult, Command, CommandKind, Event, Heartbeat, Level, Mode};
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tracing::{debug, info, warn};
use zenoh::Wait;

/// How the agent runs.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    pub robot_id: String,
    pub namespace: String,
    pub telemetry_hz: f64,
    pub failsafe_timeout: Duration,
    /// Control period; the controller and watchdog run at this rate.
    pub control_period: Duration,
    /// Tick lateness samples kept for `LoopStats` (benchmarks); 0 in service, where a
    /// growing record would be a leak (100 demo robots grew 2.4 MB a minute).
    pub lateness_samples: usize,
    /// Where the control loop's numbers go for `--metrics-bind`; `None` keeps none.
    pub metrics: Option<Arc<crate::metrics::AgentMetrics>>,
}

impl AgentOptions {
    pub fn new(robot_id: impl Into<String>) -> Self {
        AgentOptions {
            robot_id: robot_id.into(),
            namespace: keys::DEFAULT_NAMESPACE.to_owned(),
            telemetry_hz: 50.0,
            failsafe_timeout: Duration::from_millis(500),
            control_period: Duration::from_millis(10),
            lateness_samples: 0,
            metrics: None,
        }
    }
}

/// The link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("another robot on this network is already {0:?} (its presence token is live); give each robot its own --id")]
    DuplicateRobotId(String),
}

/// A drive command older than this on arrival is refused: the station waits 1 s for the
/// ack before telling its operator the command failed.
pub const MAX_COMMAND_AGE: Duration = Duration::from_secs(1);

/// How long a starting agent waits for the answer to "is anyone already this robot?".
const PRESENCE_PROBE_TIMEOUT: Duration = Duration::from_millis(500);

/// Stations address robots by id alone: a second agent under the same id would answer
/// the same commands and interleave its state with the first's. Refuse to start under an
/// id whose presence token another process already holds.
async fn refuse_duplicate_robot_id(
    session: &zenoh::Session,
    ns: &str,
    id: &str,
) -> Result<(), LinkError> {
    let replies = session
        .liveliness()
        .get(keys::robot_presence(ns, id))
        .timeout(PRESENCE_PROBE_TIMEOUT)
        .await
        .map_err(zenoh_error)?;
    while let Ok(reply) = replies.recv_async().await {
        if reply.result().is_ok() {
            return Err(LinkError::DuplicateRobotId(id.to_owned()));
        }
    }
    Ok(())
}

fn zenoh_error(e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// Control-loop timing, for the benchmark.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    pub ticks: u64,
    /// How late each tick started, in microseconds (the first
    /// `AgentOptions::lateness_samples` ticks).
    pub lateness_us: Vec<u32>,
    pub states_published: u64,
}

struct CommandRequest {
    command: Command,
    reply: oneshot::Sender<Ack>,
}

/// Runs the agent on `session` until `shutdown` resolves; then stops the motor, publishes
/// a last state and withdraws the liveliness token.
///
/// The controller runs on a dedicated thread with its own deadline clock (tokio's timer
/// has a 1 ms grain, too coarse for the control period); Zenoh callbacks and the
/// queryable task reach it through channels.
pub async fn run(
    session: zenoh::Session,
    controller: Controller,
    options: AgentOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<LoopStats, LinkError> {
    let ns = &options.namespace;
    let id = &options.robot_id;
    refuse_duplicate_robot_id(&session, ns, id).await?;
    let state_pub = session
        .declare_publisher(keys::robot_state(ns, id))
        .await
        .map_err(zenoh_error)?;
    let event_pub = session
        .declare_publisher(keys::robot_events(ns, id))
        .await
        .map_err(zenoh_error)?;
    let start = Instant::now();
    let watchdog = Arc::new(Mutex::new(Watchdog::new(options.failsafe_timeout)));
    let heard = watchdog.clone();
    let heartbeat_ns = ns.clone();
    let heartbeats = session
        .declare_subscriber(keys::station_heartbeat(ns, "*"))
        .callback(move |sample| {
            // Who beats is the key's station id, which the router's access control
            // vouches for; the id inside the payload is the sender's claim only.
            let key = sample.key_expr().as_str();
            let Some(station) = keys::station_id_in_heartbeat(&heartbeat_ns, key) else {
                return;
            };
            match proto::decode::<Heartbeat>(&sample.payload().to_bytes()) {
                Ok(beat) => {
                    let now = start.elapsed();
                    let mut watchdog = lock(&heard);
                    watchdog.heard(station, now);
                    watchdog.clocks.heard(station, beat.t_ns, now);
                }
                Err(e) => debug!(station, "ignoring malformed heartbeat: {e}"),
            }
        })
        .await
        .map_err(zenoh_error)?;
    let queryable = session
        .declare_queryable(keys::robot_command(ns, id))
        .await
        .map_err(zenoh_error)?;
    let token = session
        .liveliness()
        .declare_token(keys::robot_presence(ns, id))
        .await
        .map_err(zenoh_error)?;

    let (command_tx, command_rx) = std::sync::mpsc::channel::<CommandRequest>();
    let queries = tokio::spawn(serve_commands(queryable, command_tx));
    let stop = Arc::new(AtomicBool::new(false));
    let control = ControlLoop {
        controller,
        watchdog,
        commands: command_rx,
        state_pub,
        event_pub,
        options: options.clone(),
        start,
        stop: stop.clone(),
    };
    let thread = std::thread::Builder::new()
        .name(format!("control-{id}"))
        .spawn(move || control.run())
        .map_err(|e| LinkError::Zenoh(format!("cannot start the control thread: {e}")))?;
    shutdown.await;
    stop.store(true, Ordering::SeqCst);
    let stats = tokio::task::spawn_blocking(move || thread.join())
        .await
        .map_err(|e| LinkError::Zenoh(format!("control thread lost: {e}")))?
        .map_err(|_| LinkError::Zenoh("the control thread panicked".into()))?;
    queries.abort();
    drop(heartbeats);
    if let Err(e) = token.undeclare().await {
        warn!("could not withdraw the liveliness token: {e}");
    }
    info!(robot = %id, "motor stopped, agent exiting");
    Ok(stats)
}

fn lock(watchdog: &Mutex<Watchdog>) -> std::sync::MutexGuard<'_, Watchdog> {
    watchdog
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The control thread's state.
struct ControlLoop {
    controller: Controller,
    watchdog: Arc<Mutex<Watchdog>>,
    commands: std::sync::mpsc::Receiver<CommandRequest>,
    state_pub: zenoh::pubsub::Publisher<'static>,
    event_pub: zenoh::pubsub::Publisher<'static>,
    options: AgentOptions,
    start: Instant,
    stop: Arc<AtomicBool>,
}

impl ControlLoop {
    fn run(mut self) -> LoopStats {
        let period = self.options.control_period;
        let telemetry_period = Duration::from_secs_f64(1.0 / self.options.telemetry_hz.max(0.1));
        let mut next_tick = self.start + period;
        let mut next_state = Duration::ZERO;
        let mut stats = LoopStats::default();
        let mut seq = 0u64;
        while !self.stop.load(Ordering::SeqCst) {
            self.wait_until(next_tick);
            let lateness = next_tick.elapsed();
            if stats.lateness_us.len() < self.options.lateness_samples {
                stats
                    .lateness_us
                    .push(lateness.as_micros().min(u128::from(u32::MAX)) as u32);
            }
            // Skip missed periods rather than bursting to catch up.
            next_tick += period;
            while next_tick < Instant::now() {
                next_tick += period;
            }
            stats.ticks += 1;
            if let Some(metrics) = &self.options.metrics {
                metrics.tick(lateness);
            }
            let now = self.start.elapsed();
            while let Ok(request) = self.commands.try_recv() {
                self.answer(request);
            }
            self.controller.tick(now);
            self.watch(now);
            let events = self.controller.drain_events();
            if let Some(metrics) = &self.options.metrics {
                metrics.events(&events);
            }
            publish_events(&self.event_pub, events);
            if now >= next_state {
                // A fixed schedule, so that the rate does not drift down to the control
                // period's multiples; after a stall, start afresh.
                next_state += telemetry_period;
                if next_state < now {
                    next_state = now + telemetry_period;
                }
                let state = self.controller.state(seq);
                publish(&self.state_pub, &state);
                if let Some(metrics) = &self.options.metrics {
                    metrics.state(&state);
                    metrics.heartbeat(lock(&self.watchdog).commander_heard(), now);
                }
                seq += 1;
                stats.states_published += 1;
            }
        }
        // Motor first, then the goodbye. Stop is always accepted.
        let now = self.start.elapsed();
        let _ = self.controller.command(&CommandKind::Stop);
        self.controller.tick(now);
        publish_events(&self.event_pub, self.controller.drain_events());
        publish(&self.state_pub, &self.controller.state(seq));
        stats
    }

    /// Waits for the next tick, answering commands the moment they arrive (an operator
    /// should not wait for the period); sleeps until shortly before the deadline, then
    /// spins, because a plain sleep wakes 50–150 µs late (timer slack).
    fn wait_until(&mut self, deadline: Instant) {
        const SPIN: Duration = Duration::from_micros(200);
        loop {
            let now = Instant::now();
            if deadline <= now + SPIN {
                break;
            }
            match self.commands.recv_timeout(deadline - now - SPIN) {
                Ok(request) => self.answer(request),
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => break,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(deadline.saturating_duration_since(Instant::now() + SPIN));
                    break;
                }
            }
        }
        while Instant::now() < deadline {
            std::hint::spin_loop();
        }
    }

    fn answer(&mut self, request: CommandRequest) {
        let now = self.start.elapsed();
        let ack = apply_command(
            &mut self.controller,
            &mut lock(&self.watchdog),
            &request.command,
            now,
        );
        // The queryable side may have given up; nothing to do then.
        let _ = request.reply.send(ack);
    }

    /// Failsafe when the commanding station has gone silent while the robot drives.
    fn watch(&mut self, now: Duration) {
        if matches!(
            self.controller.mode(),
            Mode::Idle | Mode::Failsafe | Mode::Fault
        ) {
            return;
        }
        let silent = lock(&self.watchdog)
            .silent_commander(now)
            .map(|(station, silence)| (station.to_owned(), silence));
        if let Some((station, silence)) = silent {
            let reason = format!(
                "station {station} silent for {} ms (failsafe after {} ms)",
                silence.as_millis(),
                self.options.failsafe_timeout.as_millis()
            );
            warn!(robot = %self.options.robot_id, "{reason}: stopping the motor");
            self.controller.enter_failsafe(reason);
            self.controller.tick(now);
        }
    }
}

fn apply_command(
    controller: &mut Controller,
    watchdog: &mut Watchdog,
    command: &Command,
    now: Duration,
) -> Ack {
    if !keys::is_valid_id(&command.station_id) {
        // Never logged as given: it could carry newlines or terminal escapes.
        return Ack {
            command_id: command.command_id,
            result: AckResult::Rejected,
            reason: Some(format!("the station id must be {}", keys::ID_RULE)),
        };
    }
    // Drive commands only: a stop is always welcome, however late.
    let drives = matches!(command.kind, CommandKind::Drive { speed, .. } if speed > 0.0);
    let late = watchdog
        .clocks
        .age(&command.station_id, command.sent_unix_ns, now)
        .filter(|age| *age > MAX_COMMAND_AGE);
    if let (true, Some(age)) = (drives, late) {
        let reason = format!(
            "the command arrived {} ms after it was sent; its station gave up on it after {} ms, so it is not carried out",
            age.as_millis(),
            MAX_COMMAND_AGE.as_millis()
        );
        warn!(station = %command.station_id, id = command.command_id, "{reason}");
        return Ack {
            command_id: command.command_id,
            result: AckResult::Rejected,
            reason: Some(reason),
        };
    }
    let result = controller.command(&command.kind);
    match result {
        Ok(()) => {
            watchdog.commanded_by(&command.station_id, now);
            controller.clear_failsafe();
            info!(station = %command.station_id, id = command.command_id, "command {:?} accepted", command.kind);
            Ack {
                command_id: command.command_id,
                result: AckResult::Accepted,
                reason: None,
            }
        }
        Err(refused) => {
            info!(station = %command.station_id, id = command.command_id, "command rejected: {refused}");
            Ack {
                command_id: command.command_id,
                result: AckResult::Rejected,
                reason: Some(refused.to_string()),
            }
        }
    }
}

/// Answers every command query with an ack from the control loop.
async fn serve_commands(
    queryable: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    control: std::sync::mpsc::Sender<CommandRequest>,
) {
    while let Ok(query) = queryable.recv_async().await {
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let ack = match proto::decode::<Command>(&bytes) {
            Err(e) => Ack {
                command_id: 0,
                result: AckResult::Rejected,
                reason: Some(format!("malformed command: {e}")),
            },
            Ok(command) => {
                let command_id = command.command_id;
                let (reply, answer) = oneshot::channel();
                let rejected = |reason: &str| Ack {
                    command_id,
                    result: AckResult::Rejected,
                    reason: Some(reason.to_owned()),
                };
                if control.send(CommandRequest { command, reply }).is_err() {
                    rejected("the agent is shutting down")
                } else {
                    match tokio::time::timeout(Duration::from_secs(1), answer).await {
                        Ok(Ok(ack)) => ack,
                        _ => rejected("the control loop did not answer in time"),
                    }
                }
            }
        };
        match proto::encode(&ack) {
            Ok(payload) => {
                if let Err(e) = query.reply(query.key_expr().clone(), payload).await {
                    warn!("could not reply to a command: {e}");
                }
            }
            Err(e) => warn!("could not encode an ack: {e}"),
        }
    }
}

fn publish<T: serde::Serialize>(publisher: &zenoh::pubsub::Publisher<'_>, message: &T) {
    match proto::encode(message) {
        Ok(bytes) => {
            if let Err(e) = publisher.put(bytes).wait() {
                warn!("publish failed: {e}");
            }
        }
        Err(e) => warn!("could not encode: {e}"),
    }
}

fn publish_events(publisher: &zenoh::pubsub::Publisher<'_>, events: Vec<Event>) {
    for event in events {
        match event.level {
            Level::Error => warn!(kind = ?event.kind, "{}", event.message),
            _ => info!(kind = ?event.kind, "{}", event.message),
        }
        publish(publisher, &event);
    }
}
