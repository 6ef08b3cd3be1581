//! The agent's Zenoh link (contract section 3): state at `telemetry_hz`, events as they
//! happen, the command queryable answering an `Ack`, the liveliness token, and the
//! heartbeat watchdog. The controller runs in the same task as the link's timer, so a
//! command is applied before its ack leaves.

mod watchdog;
mod zenoh_args;

pub use watchdog::Watchdog;
pub use zenoh_args::{describe_endpoints, ZenohArgs, ZenohConfigError, ZenohMode};

use crate::control::Controller;
use proto::{keys, Ack, AckResult, Command, CommandKind, Event, EventKind, Heartbeat, Level, Mode};
use std::future::Future;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};
use tracing::{debug, info, warn};

/// How the agent runs.
#[derive(Debug, Clone)]
pub struct AgentOptions {
    pub robot_id: String,
    pub namespace: String,
    pub telemetry_hz: f64,
    pub failsafe_timeout: Duration,
    /// Control period; the controller and watchdog run at this rate.
    pub control_period: Duration,
}

impl AgentOptions {
    pub fn new(robot_id: impl Into<String>) -> Self {
        AgentOptions {
            robot_id: robot_id.into(),
            namespace: keys::DEFAULT_NAMESPACE.to_owned(),
            telemetry_hz: 50.0,
            failsafe_timeout: Duration::from_millis(500),
            control_period: Duration::from_millis(10),
        }
    }
}

/// The link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn zenoh_error(e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// Control-loop timing, for the benchmark.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    pub ticks: u64,
    /// How late each tick started, in microseconds (first million ticks).
    pub lateness_us: Vec<u32>,
    pub states_published: u64,
}

struct CommandRequest {
    command: Command,
    reply: oneshot::Sender<Ack>,
}

/// Runs the agent on `session` until `shutdown` resolves; then stops the motor, publishes
/// a last state and withdraws the liveliness token.
pub async fn run(
    session: zenoh::Session,
    mut controller: Controller,
    options: AgentOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<LoopStats, LinkError> {
    let ns = &options.namespace;
    let id = &options.robot_id;
    let state_pub = session
        .declare_publisher(keys::robot_state(ns, id))
        .await
        .map_err(zenoh_error)?;
    let event_pub = session
        .declare_publisher(keys::robot_events(ns, id))
        .await
        .map_err(zenoh_error)?;
    let heartbeats = session
        .declare_subscriber(keys::station_heartbeat(ns, "*"))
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

    let (command_tx, mut command_rx) = mpsc::channel::<CommandRequest>(32);
    let queries = tokio::spawn(serve_commands(queryable, command_tx));

    let start = Instant::now();
    let mut watchdog = Watchdog::new(options.failsafe_timeout);
    let mut interval = tokio::time::interval(options.control_period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let telemetry_period = Duration::from_secs_f64(1.0 / options.telemetry_hz.max(0.1));
    let mut next_state = Duration::ZERO;
    let mut stats = LoopStats::default();
    let mut seq = 0u64;
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            biased;
            () = &mut shutdown => break,
            Some(request) = command_rx.recv() => {
                let now = start.elapsed();
                let ack = apply_command(&mut controller, &mut watchdog, &request.command, now);
                // The queryable side may have given up; nothing to do then.
                let _ = request.reply.send(ack);
            }
            Ok(sample) = heartbeats.recv_async() => {
                match proto::decode::<Heartbeat>(&sample.payload().to_bytes()) {
                    Ok(beat) => watchdog.heard(&beat.station_id, start.elapsed()),
                    Err(e) => debug!(key = %sample.key_expr(), "ignoring malformed heartbeat: {e}"),
                }
            }
            scheduled = interval.tick() => {
                let lateness = scheduled.elapsed();
                if stats.lateness_us.len() < 1_000_000 {
                    stats.lateness_us.push(lateness.as_micros().min(u128::from(u32::MAX)) as u32);
                }
                stats.ticks += 1;
                let now = start.elapsed();
                controller.tick(now);
                if controller.mode() != Mode::Idle && controller.mode() != Mode::Failsafe {
                    if let Some((station, silence)) = watchdog.silent_commander(now) {
                        let reason = format!(
                            "station {station} silent for {} ms (failsafe after {} ms)",
                            silence.as_millis(),
                            options.failsafe_timeout.as_millis()
                        );
                        warn!(robot = %id, "{reason}: stopping the motor");
                        controller.enter_failsafe(reason);
                        controller.tick(now);
                    }
                }
                publish_events(&event_pub, controller.drain_events()).await;
                if now >= next_state {
                    // A fixed schedule, so that the rate does not drift down to the
                    // control period's multiples; after a stall, start afresh.
                    next_state += telemetry_period;
                    if next_state < now {
                        next_state = now + telemetry_period;
                    }
                    let state = controller.state(seq);
                    seq += 1;
                    publish(&state_pub, &state).await;
                    stats.states_published += 1;
                }
            }
        }
    }
    // Motor first, then the goodbye.
    let now = start.elapsed();
    // Stop is always accepted.
    let _ = controller.command(&CommandKind::Stop);
    controller.tick(now);
    publish_events(&event_pub, controller.drain_events()).await;
    publish(&state_pub, &controller.state(seq)).await;
    queries.abort();
    if let Err(e) = token.undeclare().await {
        warn!("could not withdraw the liveliness token: {e}");
    }
    info!(robot = %id, "motor stopped, agent exiting");
    Ok(stats)
}

fn apply_command(
    controller: &mut Controller,
    watchdog: &mut Watchdog,
    command: &Command,
    now: Duration,
) -> Ack {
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
        Err(reason) => {
            info!(station = %command.station_id, id = command.command_id, "command rejected: {reason}");
            Ack {
                command_id: command.command_id,
                result: AckResult::Rejected,
                reason: Some(reason),
            }
        }
    }
}

/// Answers every command query with an ack from the control loop.
async fn serve_commands(
    queryable: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<zenoh::query::Query>>,
    control: mpsc::Sender<CommandRequest>,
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
                if control
                    .send(CommandRequest { command, reply })
                    .await
                    .is_err()
                {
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

async fn publish<T: serde::Serialize>(publisher: &zenoh::pubsub::Publisher<'_>, message: &T) {
    match proto::encode(message) {
        Ok(bytes) => {
            if let Err(e) = publisher.put(bytes).await {
                warn!("publish failed: {e}");
            }
        }
        Err(e) => warn!("could not encode: {e}"),
    }
}

async fn publish_events(publisher: &zenoh::pubsub::Publisher<'_>, events: Vec<Event>) {
    for event in events {
        match event.level {
            Level::Error => warn!(kind = ?event.kind, "{}", event.message),
            _ => info!(kind = ?event.kind, "{}", event.message),
        }
        publish(publisher, &event).await;
    }
}

/// Whether `event` reports the failsafe.
pub fn is_failsafe(event: &Event) -> bool {
    event.kind == EventKind::Failsafe
}
