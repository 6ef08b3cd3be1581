//! The agent's Zenoh link (interfaces §3): state at `telemetry_hz`, events as they
//! happen, the command queryable answering an `Ack`, the liveliness token, and the
//! heartbeat watchdog. Commands are applied by the control loop before their ack leaves.

mod command_inbox;
mod duty;
mod event_outbox;
mod heartbeat_gate;
pub mod info;
mod lateness;
pub mod realtime;
mod robot_loop;
mod scheduler;
mod station_clock;
mod timer_slack;
mod watchdog;

pub use info::RobotAbout;
pub use lateness::LatenessHistogram;
pub use station_clock::StationClocks;
pub use watchdog::Watchdog;

use crate::control::Controller;
use proto::{keys, Ack, Command, CommandKind, Heartbeat, Refusal};
use robot_loop::RobotLoop;
use scheduler::Pool;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tracing::{debug, info, warn};
use zenoh::Wait;

/// The control period of the agent as a program runs it.
pub const CONTROL_PERIOD: Duration = Duration::from_millis(10);

/// The slowest telemetry the loop schedules: a state at least every 10 s.
pub const MIN_TELEMETRY_HZ: f64 = 0.1;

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
    /// `SCHED_FIFO` priority for the control thread (`--realtime-priority`); `None`: the
    /// normal scheduler.
    pub realtime_priority: Option<u8>,
    /// The robot's description, which its info queryable answers with the agent's
    /// settings (`info.rs`); `None` declares no info queryable.
    pub about: Option<RobotAbout>,
}

impl AgentOptions {
    pub fn new(robot_id: impl Into<String>) -> Self {
        AgentOptions {
            robot_id: robot_id.into(),
            namespace: keys::DEFAULT_NAMESPACE.to_owned(),
            telemetry_hz: 50.0,
            failsafe_timeout: Duration::from_millis(500),
            control_period: CONTROL_PERIOD,
            lateness_samples: 0,
            metrics: None,
            realtime_priority: None,
            about: None,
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
    /// How late every tick started.
    pub lateness: LatenessHistogram,
    pub states_published: u64,
    /// How often a control thread slept to a deadline.
    pub sleeps: u64,
    /// Control threads that gave up real-time priority, awake too much of the time to
    /// leave the agent's other threads their share (`duty.rs`).
    pub realtime_given_up: u64,
}

struct CommandRequest {
    command: Command,
    reply: oneshot::Sender<Ack>,
}

/// Runs the agent on `session` until `shutdown` resolves; then stops the motor, publishes
/// a last state and withdraws the liveliness token.
///
/// The controller runs on a dedicated thread with its own deadline clock (see
/// `scheduler.rs`); Zenoh callbacks and the queryable task reach it through channels.
pub async fn run(
    session: zenoh::Session,
    controller: Controller,
    options: AgentOptions,
    shutdown: impl Future<Output = ()>,
) -> Result<LoopStats, LinkError> {
    let pools = Pools {
        realtime_priority: options.realtime_priority,
        ..Pools::single(format!("control-{}", options.robot_id))
    };
    let stats = run_robots(session, vec![(controller, options)], pools, shutdown).await?;
    Ok(stats)
}

/// A fleet's `Pools::gather`: 5 % of the default 10 ms period (and never more than 5 %
/// of the period: the scheduler caps it).
pub const FLEET_GATHER: Duration = Duration::from_micros(500);

/// How the robots of one process are spread over control threads.
#[derive(Debug, Clone)]
pub struct Pools {
    pub threads: usize,
    /// Robots due within this of each other are stepped in one wake-up, up to this
    /// early. A fleet's thousand robots are staggered over the period, one due every
    /// 20 µs on each thread, and a tick is ~7 µs of work: rather than sleep 20 µs at a
    /// time, a thread wakes about every 0.5 ms. Zero for a single robot.
    pub gather: Duration,
    /// Thread names: this, then `-{k}` when there are several.
    pub name: String,
    /// `SCHED_FIFO` priority for the control threads (see `realtime`).
    pub realtime_priority: Option<u8>,
}

impl Pools {
    /// One robot on its own thread (what the `robot-agent` program runs).
    pub fn single(name: String) -> Pools {
        Pools {
            threads: 1,
            gather: Duration::ZERO,
            name,
            realtime_priority: None,
        }
    }

    /// A fleet: `threads` threads, each stepping its share of the robots.
    pub fn fleet(threads: usize) -> Pools {
        Pools {
            threads: threads.max(1),
            gather: FLEET_GATHER,
            name: "control-pool".to_owned(),
            realtime_priority: None,
        }
    }
}

/// Stations address robots by id alone: refuse to start robots whose id another process
/// already holds (one liveliness query for all of them).
async fn refuse_taken_ids(
    session: &zenoh::Session,
    ns: &str,
    ids: &std::collections::BTreeSet<&str>,
) -> Result<(), LinkError> {
    if ids.len() == 1 {
        if let Some(id) = ids.first() {
            return refuse_duplicate_robot_id(session, ns, id).await;
        }
    }
    let replies = session
        .liveliness()
        .get(keys::robot_presence(ns, "*"))
        .timeout(PRESENCE_PROBE_TIMEOUT)
        .await
        .map_err(zenoh_error)?;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        if let Some(id) = keys::robot_id_in(ns, sample.key_expr().as_str()) {
            if ids.contains(id) {
                return Err(LinkError::DuplicateRobotId(id.to_owned()));
            }
        }
    }
    Ok(())
}

/// What one robot holds on Zenoh while it runs.
struct Declared {
    queries: tokio::task::JoinHandle<()>,
    /// Answers info queries (holding the queryable) while the robot runs.
    info: Option<tokio::task::JoinHandle<()>>,
    /// Hands each command query to `queries` (held: dropping it withdraws it).
    _queryable: zenoh::query::Queryable<()>,
    token: zenoh::liveliness::LivelinessToken,
}

/// Runs every robot of `robots` (each with its own keys, presence token, command
/// queryable, heartbeat watchdog and failsafe) on `session`, stepped by `pools`, until
/// `shutdown`; then stops every motor, publishes the last states and withdraws the
/// tokens. All robots share the namespace of the first.
pub async fn run_robots(
    session: zenoh::Session,
    robots: Vec<(Controller, AgentOptions)>,
    pools: Pools,
    shutdown: impl Future<Output = ()>,
) -> Result<LoopStats, LinkError> {
    let Some((_, first)) = robots.first() else {
        return Ok(LoopStats::default());
    };
    let ns = first.namespace.clone();
    let period = first.control_period;
    let lateness_samples = first.lateness_samples;
    let ids: std::collections::BTreeSet<&str> =
        robots.iter().map(|(_, o)| o.robot_id.as_str()).collect();
    if ids.len() != robots.len() {
        return Err(LinkError::Zenoh(
            "two robots of this process share an id".into(),
        ));
    }
    refuse_taken_ids(&session, &ns, &ids).await?;
    drop(ids);
    // In the robots' order: a robot's index is its event publisher's.
    let names: Vec<String> = robots.iter().map(|(_, o)| o.robot_id.clone()).collect();
    let start = Instant::now();
    // Every robot hears the same beats: one clocks table for the process.
    let clocks = Arc::new(Mutex::new(StationClocks::default()));
    let watchdogs: Vec<Arc<Mutex<Watchdog>>> = robots
        .iter()
        .map(|(_, o)| {
            Arc::new(Mutex::new(Watchdog::sharing(
                o.failsafe_timeout,
                clocks.clone(),
            )))
        })
        .collect();
    // One subscriber for every robot's watchdog: a station's beat is news to all.
    let heard = watchdogs.clone();
    let heartbeat_ns = ns.clone();
    // Only Zenoh's receiving thread takes this lock: it never waits.
    let gate = Mutex::new(heartbeat_gate::HeartbeatGate::default());
    let gate_metrics = robots.first().and_then(|(_, o)| o.metrics.clone());
    let heartbeats = session
        .declare_subscriber(keys::station_heartbeat(&ns, "*"))
        .callback(move |sample| {
            // Who beats is the key's station id, which the router's access control
            // vouches for; the id inside the payload is the sender's claim only.
            let key = sample.key_expr().as_str();
            let Some(station) = keys::station_id_in_heartbeat(&heartbeat_ns, key) else {
                return;
            };
            let now = start.elapsed();
            {
                let mut gate = lock(&gate);
                if !gate.admit(station, now) {
                    if let Some(metrics) = &gate_metrics {
                        metrics.heartbeat_dropped();
                    }
                    let dropped = gate.dropped();
                    if dropped == 1 || dropped % 10_000 == 0 {
                        warn!(
                            station,
                            "{dropped} heartbeat(s) dropped: beats came closer than {} ms apart, or more than {} a second arrived",
                            heartbeat_gate::MIN_INTERVAL.as_millis(),
                            heartbeat_gate::BUDGET_PER_S
                        );
                    }
                    return;
                }
            }
            match proto::decode::<Heartbeat>(&sample.payload().to_bytes()) {
                Ok(beat) => {
                    // Released before any watchdog is locked: `apply_command` takes
                    // a watchdog's lock, then the clocks'.
                    lock(&clocks).heard(station, beat.t_ns, now);
                    for watchdog in &heard {
                        lock(watchdog).heard(station, now);
                    }
                }
                Err(e) => debug!(station, "ignoring malformed heartbeat: {e}"),
            }
        })
        .await
        .map_err(zenoh_error)?;
    let threads = pools.threads.min(robots.len()).max(1);
    let mut senders = Vec::with_capacity(threads);
    let mut receivers = Vec::with_capacity(threads);
    for _ in 0..threads {
        let (tx, rx) = std::sync::mpsc::channel::<(usize, CommandRequest)>();
        senders.push(tx);
        receivers.push(rx);
    }
    let mut loops: Vec<RobotLoop> = Vec::with_capacity(robots.len());
    let mut members: Vec<Vec<usize>> = (0..threads).map(|_| Vec::new()).collect();
    let mut declared = Vec::with_capacity(robots.len());
    let mut event_pubs = Vec::with_capacity(robots.len());
    // One registry for the process: each robot's series under its index.
    let metrics = robots.first().and_then(|(_, o)| o.metrics.clone());
    for id in &names {
        // Events are rare and say what happened: ahead of states, never dropped; they
        // wait for the network on the outbox's thread, never on a control thread.
        let event_pub = session
            .declare_publisher(keys::robot_events(&ns, id))
            .priority(zenoh::qos::Priority::InteractiveLow)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(zenoh_error)?;
        event_pubs.push(event_outbox::RobotEvents {
            robot_id: id.clone(),
            publisher: event_pub,
        });
    }
    let (outbox, outbox_thread) = event_outbox::EventOutbox::start(event_pubs, metrics)
        .map_err(|e| LinkError::Zenoh(format!("cannot start the event thread: {e}")))?;
    for (i, ((controller, options), watchdog)) in robots.into_iter().zip(watchdogs).enumerate() {
        let id = options.robot_id.clone();
        let state_pub = session
            .declare_publisher(keys::robot_state(&ns, &id))
            .await
            .map_err(zenoh_error)?;
        // Zenoh's thread hands each query over without waiting (`command_inbox`).
        let (inbox, outlet) = command_inbox::inbox(&id, options.metrics.clone().map(|m| (m, i)));
        let queryable = session
            .declare_queryable(keys::robot_commands(&ns, &id))
            .callback(move |query| inbox.offer(query))
            .await
            .map_err(zenoh_error)?;
        let info = match &options.about {
            Some(about) => {
                let answer = info::describe(about, &controller, &options);
                Some(info::declare(&session, &ns, &id, &answer).await?)
            }
            None => None,
        };
        let token = session
            .liveliness()
            .declare_token(keys::robot_presence(&ns, &id))
            .await
            .map_err(zenoh_error)?;
        let thread = i % threads;
        if let Some(lane) = members.get_mut(thread) {
            lane.push(i);
        }
        let queries = tokio::spawn(serve_commands(
            outlet,
            senders[thread].clone(),
            i,
            (ns.clone(), id.clone()),
        ));
        loops.push(RobotLoop::new(
            controller,
            watchdog,
            state_pub,
            (outbox.clone(), i),
            options,
        ));
        declared.push(Declared {
            queries,
            info,
            _queryable: queryable,
            token,
        });
    }
    drop(senders);
    // The robots hold the outbox now; its thread ends once their loops are gone.
    drop(outbox);
    let stop = Arc::new(AtomicBool::new(false));
    let pool = Arc::new(Pool::new(
        loops,
        members.into_iter().zip(receivers).collect(),
        (period, start),
        stop.clone(),
        pools.gather,
        lateness_samples,
    ));
    let mut handles = Vec::with_capacity(threads);
    for k in 0..pool.lanes() {
        let name = if threads == 1 {
            pools.name.clone()
        } else {
            format!("{}-{k}", pools.name)
        };
        let realtime_priority = pools.realtime_priority;
        let pool = pool.clone();
        let handle = std::thread::Builder::new()
            .name(name)
            .spawn(move || {
                if !timer_slack::tighten() {
                    debug!("the control thread keeps the kernel's default timer slack");
                }
                if let Some(priority) = realtime_priority {
                    // The robot still runs without it, at the normal priority: say why.
                    match realtime::enter(priority) {
                        Ok(()) => info!(
                            priority,
                            "control thread at real-time priority (SCHED_FIFO)"
                        ),
                        Err(e) => warn!("{e}"),
                    }
                }
                pool.run(k)
            })
            .map_err(|e| LinkError::Zenoh(format!("cannot start a control thread: {e}")))?;
        handles.push(handle);
    }
    shutdown.await;
    stop.store(true, Ordering::SeqCst);
    let (joined, published, outbox_sent) = tokio::task::spawn_blocking(move || {
        let joined = handles
            .into_iter()
            .map(std::thread::JoinHandle::join)
            .collect::<Vec<_>>();
        // Every thread has returned: no robot is being stepped.
        let published = pool.finish();
        // The robots hold the outbox: its thread ends once they are gone.
        drop(pool);
        // The last events (the motors' stop) go out before the tokens are withdrawn.
        (joined, published, outbox_thread.join())
    })
    .await
    .map_err(|e| LinkError::Zenoh(format!("control threads lost: {e}")))?;
    if outbox_sent.is_err() {
        warn!("the event thread panicked; events may be missing");
    }
    let mut stats = LoopStats {
        states_published: published,
        ..LoopStats::default()
    };
    for result in joined {
        let part = result.map_err(|_| LinkError::Zenoh("a control thread panicked".into()))?;
        stats.ticks += part.ticks;
        stats.sleeps += part.sleeps;
        stats.realtime_given_up += part.realtime_given_up;
        stats.lateness_us.extend(part.lateness_us);
        stats.lateness.merge(&part.lateness);
    }
    drop(heartbeats);
    for robot in declared {
        robot.queries.abort();
        if let Some(info) = robot.info {
            info.abort();
        }
        if let Err(e) = robot.token.undeclare().await {
            warn!("could not withdraw a liveliness token: {e}");
        }
    }
    match names.as_slice() {
        [id] => info!(robot = %id, "motor stopped, agent exiting"),
        _ => info!(robots = names.len(), "every motor stopped, agent exiting"),
    }
    Ok(stats)
}

/// A lock whose holder panicked still guards plain data (a watchdog, the clocks, the
/// heartbeat gate): take it rather than lose the robot's failsafe.
fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// [`lock`] if no one holds it now, without waiting: a fleet's lane whose thread died
/// (poisoning its locks) is still served, its stops included.
fn try_lock<T>(mutex: &Mutex<T>) -> Option<std::sync::MutexGuard<'_, T>> {
    match mutex.try_lock() {
        Ok(guard) => Some(guard),
        Err(std::sync::TryLockError::Poisoned(poisoned)) => Some(poisoned.into_inner()),
        Err(std::sync::TryLockError::WouldBlock) => None,
    }
}

fn apply_command(
    robot_id: &str,
    controller: &mut Controller,
    watchdog: &mut Watchdog,
    command: &Command,
    now: Duration,
) -> Ack {
    if !keys::is_valid_id(&command.station_id) {
        // Never logged as given: it could carry newlines or terminal escapes.
        return Ack::rejected(
            command.command_id,
            Some(Refusal::Stale),
            format!("the station id must be {}", keys::ID_RULE),
        );
    }
    // Drive commands only: a stop is always welcome, however late.
    let drives = match command.kind {
        CommandKind::Drive { speed, .. } | CommandKind::DriveUntil { speed, .. } => speed > 0.0,
        CommandKind::Stop | CommandKind::ZeroPosition => false,
    };
    let late = watchdog
        .clocks()
        .age(&command.station_id, command.sent_unix_ns, now)
        .filter(|age| *age > MAX_COMMAND_AGE);
    if let (true, Some(age)) = (drives, late) {
        let reason = format!(
            "the command arrived {} ms after it was sent; its station gave up on it after {} ms, so it is not carried out",
            age.as_millis(),
            MAX_COMMAND_AGE.as_millis()
        );
        warn!(robot = %robot_id, station = %command.station_id, id = command.command_id, "{reason}");
        return Ack::rejected(command.command_id, Some(Refusal::Stale), reason);
    }
    let result = controller.command(&command.kind);
    match result {
        Ok(()) => {
            watchdog.commanded_by(&command.station_id, now);
            controller.clear_failsafe();
            info!(robot = %robot_id, station = %command.station_id, id = command.command_id, "command {:?} accepted", command.kind);
            Ack::accepted(command.command_id)
        }
        Err(refused) => {
            info!(robot = %robot_id, station = %command.station_id, id = command.command_id, "command rejected: {refused}");
            Ack::rejected(
                command.command_id,
                Some(refused.code()),
                refused.to_string(),
            )
        }
    }
}

/// Answers every command query the inbox took with an ack from the control loop, in
/// order.
async fn serve_commands(
    mut outlet: command_inbox::Outlet,
    control: std::sync::mpsc::Sender<(usize, CommandRequest)>,
    robot: usize,
    (ns, robot_id): (String, String),
) {
    while let Some(command_inbox::Taken {
        query,
        command,
        place: _answering,
        stop,
    }) = outlet.next().await
    {
        let ack = match command {
            Err(e) => Ack::rejected(0, None, format!("malformed command: {e}")),
            Ok(command) if command.kind.moves() && outlet.stop_waiting() => Ack::rejected(
                command.command_id,
                Some(Refusal::Stale),
                "a stop sent after this drive came first: the drive is not carried out",
            ),
            Ok(mut command) => {
                // The commanding station is the one the key names, which the router's
                // access control vouches for; the payload's `station_id` is not trusted
                // (the robot follows this station's heartbeats). A key naming none
                // (`cmd/*`) leaves an id `apply_command` refuses.
                command.station_id =
                    keys::station_id_in_command(&ns, &robot_id, query.key_expr().as_str())
                        .unwrap_or_default()
                        .to_owned();
                let command_id = command.command_id;
                let (reply, answer) = oneshot::channel();
                let rejected = |reason: &str| Ack::rejected(command_id, None, reason);
                if control
                    .send((robot, CommandRequest { command, reply }))
                    .is_err()
                {
                    rejected("the agent is shutting down")
                } else {
                    match tokio::time::timeout(Duration::from_secs(1), answer).await {
                        Ok(Ok(ack)) => ack,
                        // Dropping `answer` tells the loop: it then skips all but a stop.
                        _ if stop => rejected(
                            "the control loop did not answer in time: the stop is carried out as soon as it runs",
                        ),
                        _ => rejected(
                            "the control loop did not answer in time: the command is not carried out",
                        ),
                    }
                }
            }
        };
        match proto::encode(&ack) {
            Ok(payload) => {
                // The ack takes its query's priority and congestion control (the
                // station sends commands ahead of telemetry, never dropped).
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
