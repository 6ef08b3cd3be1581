//! The station's Zenoh side: follows robots' presence, state and events into the fleet,
//! beats at 10 Hz, and turns commands into queries answered by acks.

use crate::archive::{self, Archive};
use crate::fleet::Fleet;
use crate::ingest::Inbound;
use proto::{keys, Ack, Command, CommandKind, Event, Heartbeat, State};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::task::JoinHandle;
use tracing::{debug, error, warn};
use zenoh::sample::{Locality, SampleKind};

/// What goes wrong on the station's Zenoh side: at start-up, or a command without an ack.
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    #[error("robot {0} did not acknowledge within {1} ms")]
    NoAck(String, u128),
    /// The query ended before the ack timeout with no answer: nothing that took it
    /// answered (a robot drops a command when more wait than it holds).
    #[error(
        "robot {0} answered nothing: the command was not taken (the robot is not taking commands, or more were waiting than it holds)"
    )]
    Unanswered(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("robot {0} sent an unreadable ack: {1}")]
    BadAck(String, String),
    #[error(
        "another station on this network already beats as {0:?}; give each station its own --station-id"
    )]
    DuplicateStationId(String),
    #[error("cannot start the ingest thread: {0}")]
    Ingest(std::io::Error),
}

/// How often the station beats (10 Hz).
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);
/// How long a starting station listens for another one beating under its id, once it
/// has a link: five heartbeat periods.
const DUPLICATE_PROBE: Duration = Duration::from_millis(500);
/// How long it waits for that first link (a duplicate is only heard over one), where it
/// connects somewhere (`StationOptions::link_wait`).
pub const LINK_WAIT: Duration = Duration::from_secs(1);

/// Warn at most this often while another station beats under our id.
const DUPLICATE_WARN_EVERY_NS: u64 = 10_000_000_000;

/// The heartbeat's clock. After a stall (a busy machine keeping the task off a core) it
/// beats once and goes on a period from then: tokio's default would send the beats it
/// missed back to back, which tell a robot nothing more, and which its heartbeat gate
/// drops as a station beating too fast (and warns of).
fn heartbeat_ticks() -> tokio::time::Interval {
    let mut ticks = tokio::time::interval(HEARTBEAT_PERIOD);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    ticks
}

/// `GET /network`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
pub struct NetworkView {
    pub station_id: String,
    pub zid: String,
    pub namespace: String,
    pub routers: Vec<String>,
    pub peers: Vec<String>,
    /// Heartbeats heard under this station's id from another process: not 0 means two
    /// stations share an id, and a robot may keep obeying the wrong one.
    pub duplicate_id_heartbeats: u64,
    /// States, events and presence changes dropped because the ingest queue was full
    /// (the station could not keep up); not 0 means the fleet view and archive miss some.
    pub ingest_dropped: u64,
}

/// The station on Zenoh. Dropping it stops the heartbeat and the subscriptions.
pub struct StationLink {
    session: zenoh::Session,
    namespace: String,
    station_id: String,
    ack_timeout: Duration,
    next_command_id: AtomicU64,
    heartbeat: JoinHandle<()>,
    duplicate_id_heartbeats: Arc<AtomicU64>,
    ingest_dropped: Arc<AtomicU64>,
    malformed: Arc<AtomicU64>,
    /// Each live robot's cap on the states taken in (`state_rate.rs`).
    state_rate: Arc<crate::state_rate::StateRate>,
    ingest: crate::ingest::IngestSender,
    _subscriptions: Vec<zenoh::pubsub::Subscriber<()>>,
    /// A declared querier per robot commanded (the fleet bounds them). A query on an
    /// undeclared key had Zenoh match that key against every resource of the session,
    /// for every command: with 1000 robots a single stop took 6–7 ms and a stop to all
    /// of them 1.3–2.7 s.
    queriers: std::sync::Mutex<HashMap<String, Arc<zenoh::query::Querier<'static>>>>,
}

impl std::fmt::Debug for StationLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StationLink")
            .field("namespace", &self.namespace)
            .field("station_id", &self.station_id)
            .finish_non_exhaustive()
    }
}

impl Drop for StationLink {
    fn drop(&mut self) {
        self.heartbeat.abort();
    }
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Robots tell stations apart by id only: a second station beating under ours would keep
/// alive a robot whose commanding station is gone. Before a station beats, it waits up to
/// `link_wait` for a first link, listens for five heartbeat periods, and refuses to start
/// if someone already beats under its id.
pub async fn refuse_duplicate_station_id(
    session: &zenoh::Session,
    namespace: &str,
    station_id: &str,
    link_wait: Duration,
) -> Result<(), CommandError> {
    let heard = session
        .declare_subscriber(keys::station_heartbeat(namespace, station_id))
        .allowed_origin(Locality::Remote)
        .await
        .map_err(|e| CommandError::Zenoh(e.to_string()))?;
    // A duplicate is only heard over a link: a window that closed before the first link
    // came up (a router slow to answer) heard nobody.
    let link_deadline = tokio::time::Instant::now() + link_wait;
    while !has_link(session).await && tokio::time::Instant::now() < link_deadline {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(DUPLICATE_PROBE).await;
    match heard.try_recv() {
        Ok(Some(_)) => Err(CommandError::DuplicateStationId(station_id.to_owned())),
        _ => Ok(()),
    }
}

/// Whether the session has a router or a peer to hear from.
async fn has_link(session: &zenoh::Session) -> bool {
    let (routers, peers) = fleet_link::link_watch::link_counts(session).await;
    routers + peers > 0
}

impl StationLink {
    pub async fn start(
        session: zenoh::Session,
        namespace: &str,
        station_id: &str,
        ack_timeout: Duration,
        states_per_robot_s: f64,
        fleet: Arc<Fleet>,
        archive: Option<Arc<Archive>>,
    ) -> Result<StationLink, CommandError> {
        let z = |e: zenoh::Error| CommandError::Zenoh(e.to_string());
        let mut subscriptions = Vec::new();
        // Another station beating under our id after we started (a partition healed, a
        // copied configuration): say so, loudly but not on every beat.
        let duplicate_id_heartbeats = Arc::new(AtomicU64::new(0));
        let (count, last_warned, id) = (
            duplicate_id_heartbeats.clone(),
            AtomicU64::new(0),
            station_id.to_owned(),
        );
        subscriptions.push(
            session
                .declare_subscriber(keys::station_heartbeat(namespace, station_id))
                .allowed_origin(Locality::Remote)
                .callback(move |sample| {
                    // Garbage on our key is not a station: only a real heartbeat counts.
                    if proto::decode::<Heartbeat>(&sample.payload().to_bytes()).is_err() {
                        return;
                    }
                    count.fetch_add(1, Ordering::Relaxed);
                    let now = unix_ns();
                    let last = last_warned.load(Ordering::Relaxed);
                    if now.saturating_sub(last) >= DUPLICATE_WARN_EVERY_NS
                        && last_warned
                            .compare_exchange(last, now, Ordering::Relaxed, Ordering::Relaxed)
                            .is_ok()
                    {
                        error!(station = %id, "another station beats under this station's id: robots cannot tell the two apart; give each station its own --station-id");
                    }
                })
                .await
                .map_err(z)?,
        );
        // The callbacks decode and hand over; the ingest thread does the rest.
        let (ingest, ingest_dropped) =
            crate::ingest::start(fleet, archive).map_err(CommandError::Ingest)?;
        // Undecodable states and events: garbage, or a robot on another version of the
        // wire (a reader refuses fields it does not know). Counted, so it shows.
        let malformed = Arc::new(AtomicU64::new(0));
        let state_rate = Arc::new(crate::state_rate::StateRate::new(states_per_robot_s));
        let (ns, to_ingest, bad) = (namespace.to_owned(), ingest.clone(), malformed.clone());
        let capped = state_rate.clone();
        subscriptions.push(
            session
                .declare_subscriber(keys::all_robots_state(namespace))
                .callback(move |sample| {
                    let received_ns = archive::unix_ns();
                    let key = sample.key_expr().as_str();
                    let Some(robot) = keys::robot_id_in(&ns, key) else {
                        return;
                    };
                    // Before decoding: a flood costs as little as it can.
                    if !capped.admit(robot, std::time::Instant::now()) {
                        return;
                    }
                    match proto::decode::<State>(&sample.payload().to_bytes()) {
                        Ok(state) => to_ingest.offer(Inbound::State {
                            robot: robot.into(),
                            received_ns,
                            state,
                        }),
                        Err(e) => {
                            bad.fetch_add(1, Ordering::Relaxed);
                            debug!(?key, "ignoring malformed state: {e}");
                        }
                    }
                })
                .await
                .map_err(z)?,
        );
        let (ns, to_ingest, bad) = (namespace.to_owned(), ingest.clone(), malformed.clone());
        subscriptions.push(
            session
                .declare_subscriber(keys::all_robots_events(namespace))
                .callback(move |sample| {
                    let received_ns = archive::unix_ns();
                    let key = sample.key_expr().as_str();
                    let Some(robot) = keys::robot_id_in(&ns, key) else {
                        return;
                    };
                    match proto::decode::<Event>(&sample.payload().to_bytes()) {
                        Ok(event) => to_ingest.offer(Inbound::Event {
                            robot: robot.into(),
                            received_ns,
                            event,
                        }),
                        Err(e) => {
                            bad.fetch_add(1, Ordering::Relaxed);
                            debug!(?key, "ignoring malformed event: {e}");
                        }
                    }
                })
                .await
                .map_err(z)?,
        );
        let (ns, to_ingest) = (namespace.to_owned(), ingest.clone());
        let declarer = crate::declared_keys::KeyDeclarer::start(session.clone(), namespace);
        // What robots say about themselves, for `/metrics` and the archive.
        let collector = crate::robot_info::InfoCollector::start(
            session.clone(),
            namespace,
            ack_timeout,
            ingest.clone(),
        );
        subscriptions.push(
            session
                .liveliness()
                .declare_subscriber(keys::all_robots_presence(namespace))
                .history(true)
                .callback(move |sample| {
                    if let Some(robot) = keys::robot_id_in(&ns, sample.key_expr().as_str()) {
                        let online = sample.kind() == SampleKind::Put;
                        if online {
                            declarer.offer(robot);
                        }
                        // Presence first: the info it brings follows the robot's arrival.
                        to_ingest.offer(Inbound::Presence {
                            robot: robot.into(),
                            online,
                        });
                        if online {
                            collector.offer(robot);
                        }
                    }
                })
                .await
                .map_err(z)?,
        );
        // A dropped beat could fail robots safe under load: ahead of telemetry, never
        // dropped.
        let publisher = session
            .declare_publisher(keys::station_heartbeat(namespace, station_id))
            .priority(zenoh::qos::Priority::InteractiveHigh)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(z)?;
        let id = station_id.to_owned();
        let heartbeat = tokio::spawn(async move {
            let mut interval = heartbeat_ticks();
            let mut seq = 0;
            loop {
                interval.tick().await;
                let beat = Heartbeat {
                    station_id: id.clone(),
                    seq,
                    t_ns: unix_ns(),
                };
                seq += 1;
                match proto::encode(&beat) {
                    Ok(bytes) => {
                        if let Err(e) = publisher.put(bytes).await {
                            warn!("heartbeat not sent: {e}");
                        }
                    }
                    Err(e) => warn!("heartbeat not encoded: {e}"),
                }
            }
        });
        Ok(StationLink {
            session,
            namespace: namespace.to_owned(),
            station_id: station_id.to_owned(),
            ack_timeout,
            next_command_id: AtomicU64::new(1),
            heartbeat,
            duplicate_id_heartbeats,
            ingest_dropped,
            malformed,
            state_rate,
            ingest,
            _subscriptions: subscriptions,
            queriers: std::sync::Mutex::default(),
        })
    }

    /// Hands a message to the ingest thread (never waits).
    pub fn ingest(&self, message: Inbound) {
        self.ingest.offer(message);
    }

    pub fn station_id(&self) -> &str {
        &self.station_id
    }

    /// Where this station is on the Zenoh network: its own id and the routers and peers
    /// it has a link to now (sorted), to tell at a glance whether a site router is up.
    pub async fn network(&self) -> NetworkView {
        let info = self.session.info();
        let mut routers: Vec<String> = info.routers_zid().await.map(|z| z.to_string()).collect();
        let mut peers: Vec<String> = info.peers_zid().await.map(|z| z.to_string()).collect();
        routers.sort();
        peers.sort();
        NetworkView {
            station_id: self.station_id.clone(),
            zid: info.zid().await.to_string(),
            namespace: self.namespace.clone(),
            routers,
            peers,
            duplicate_id_heartbeats: self.duplicate_id_heartbeats.load(Ordering::Relaxed),
            ingest_dropped: self.ingest_dropped.load(Ordering::Relaxed),
        }
    }

    /// States and events that could not be decoded, since start.
    pub fn malformed(&self) -> u64 {
        self.malformed.load(Ordering::Relaxed)
    }

    /// Live robots' states dropped for coming faster than any agent sends them, since
    /// start (`state_rate.rs`).
    pub fn states_over_rate(&self) -> u64 {
        self.state_rate.dropped()
    }

    /// Messages the ingest queue has dropped since start.
    pub fn ingest_dropped(&self) -> u64 {
        self.ingest_dropped.load(Ordering::Relaxed)
    }

    /// Whether the Zenoh session is closed (the station can neither hear nor command).
    pub fn session_closed(&self) -> bool {
        self.session.is_closed()
    }

    /// Sends a command and waits for the robot's ack.
    /// The querier of `robot_id`'s command key `key`, declared on its first command.
    async fn querier(
        &self,
        robot_id: &str,
        key: &str,
    ) -> Result<Arc<zenoh::query::Querier<'static>>, CommandError> {
        if let Some(querier) = self.known_queriers().get(robot_id) {
            return Ok(querier.clone());
        }
        let declared = self
            .session
            .declare_querier(key.to_owned())
            // Commands (stops above all) go ahead of telemetry and are never dropped
            // by a congested link: a loaded network must still carry the stop.
            .priority(zenoh::qos::Priority::InteractiveHigh)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .timeout(self.ack_timeout)
            .await
            .map_err(|e| CommandError::Zenoh(e.to_string()))?;
        let mut queriers = self.known_queriers();
        if queriers.len() >= crate::fleet::MAX_ROBOTS && !queriers.contains_key(robot_id) {
            // Past the fleet's bound (it never holds more robots): this one is not kept.
            return Ok(Arc::new(declared));
        }
        // Another command may have declared it meanwhile: one querier per robot.
        let querier = queriers
            .entry(robot_id.to_owned())
            .or_insert_with(|| Arc::new(declared));
        Ok(querier.clone())
    }

    fn known_queriers(
        &self,
    ) -> std::sync::MutexGuard<'_, HashMap<String, Arc<zenoh::query::Querier<'static>>>> {
        self.queriers.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// What robot `robot_id` says about itself, within the ack timeout.
    pub async fn robot_info(
        &self,
        robot_id: &str,
    ) -> Result<proto::RobotInfo, crate::robot_info::InfoError> {
        crate::robot_info::ask(&self.session, &self.namespace, robot_id, self.ack_timeout).await
    }

    pub async fn command(&self, robot_id: &str, kind: CommandKind) -> Result<Ack, CommandError> {
        let command = Command {
            command_id: self.next_command_id.fetch_add(1, Ordering::Relaxed),
            station_id: self.station_id.clone(),
            kind,
            sent_unix_ns: unix_ns(),
        };
        let payload = proto::encode(&command).map_err(|e| CommandError::Zenoh(e.to_string()))?;
        let key = keys::robot_command(&self.namespace, robot_id, &self.station_id);
        let querier = self.querier(robot_id, &key).await?;
        // Taken before the query leaves: a query that its timeout ended is then never
        // younger than the timeout here.
        let sent = std::time::Instant::now();
        let replies = querier
            .get()
            .payload(payload)
            .await
            .map_err(|e| CommandError::Zenoh(e.to_string()))?;
        // Zenoh ends a query at its timeout, never before: ended sooner, nobody answered.
        let no_ack = || {
            if sent.elapsed() < self.ack_timeout {
                CommandError::Unanswered(robot_id.to_owned())
            } else {
                CommandError::NoAck(robot_id.to_owned(), self.ack_timeout.as_millis())
            }
        };
        // Any queryable on the key may answer: only an ack of this very command, from
        // the robot's own key, counts. Others are logged and the wait goes on.
        let mut unreadable = None;
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            if sample.key_expr().as_str() != key {
                warn!(robot = %robot_id, "ignoring an answer from another key");
                continue;
            }
            match proto::decode::<Ack>(&sample.payload().to_bytes()) {
                Ok(ack) if ack.command_id == command.command_id => return Ok(ack),
                Ok(ack) => warn!(
                    robot = %robot_id,
                    "ignoring an ack of command {} while waiting for {}",
                    ack.command_id,
                    command.command_id
                ),
                Err(e) => unreadable = Some(e.to_string()),
            }
        }
        Err(match unreadable {
            Some(e) => CommandError::BadAck(robot_id.to_owned(), e),
            None => no_ack(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn after_a_stall_the_heartbeat_beats_once_then_a_period_apart() {
        let mut ticks = heartbeat_ticks();
        ticks.tick().await;
        // The task kept off a core for three and a half periods.
        tokio::time::advance(HEARTBEAT_PERIOD * 7 / 2).await;
        // When the beats go out, not the deadlines `tick` reports: under tokio's default
        // the missed ones report their old deadlines a period apart but fire at once.
        ticks.tick().await;
        let late = tokio::time::Instant::now();
        ticks.tick().await;
        let next = tokio::time::Instant::now();
        assert!(
            next.duration_since(late) >= HEARTBEAT_PERIOD,
            "two beats {:?} apart after a stall",
            next.duration_since(late)
        );
    }
}
