//! What the station knows of each robot: presence (liveliness), the latest state, recent
//! events; and the live feed of frames that WebSocket clients follow.

use axum::extract::ws::Utf8Bytes;
use bytes::Bytes;
use compact_str::CompactString;
use foldhash::HashMap;
use proto::{Event, EventKind, Level, State};
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::sync::broadcast;
use tracing::warn;

/// Events kept per robot for `GET /robots/{id}/events`.
const RECENT_EVENTS: usize = 200;
/// Robots the station keeps at most (live and replayed, online or not): anyone who can
/// publish on the fleet's keys could otherwise grow the table without end.
pub const MAX_ROBOTS: usize = 2048;
/// Longest event message kept (bytes); longer ones are cut, and say so.
pub const MAX_EVENT_MESSAGE: usize = 1024;
/// States buffered per live client before a slow one starts losing them: a third of a
/// second of a 1000-robot fleet at 50 Hz, as much as the ingest queue holds (the ingest
/// thread delivers in bursts after a stall; 4096 was 82 ms of such a fleet, and a busy
/// machine's client tasks fell that far behind). The ring keeps its last frames alive:
/// about 20 MB at full rate.
pub const FEED_CAPACITY: usize = 16_384;
/// Events buffered per live client, in a lane of their own: a slow client loses states
/// first; one that lets this many events pile up is closed rather than lose one.
pub const EVENT_LANE_CAPACITY: usize = 1024;

/// A robot as the REST API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RobotView {
    pub id: String,
    pub online: bool,
    pub state: Option<State>,
}

/// How long a replayed robot stays visible to live viewers after its last state.
pub const REPLAY_LINGER: Duration = Duration::from_secs(2);

/// What a frame of the live feed carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    State,
    Event,
}

/// One message of the live feed, serialised once for every client.
#[derive(Debug, Clone)]
pub struct Frame {
    pub robot_id: Arc<str>,
    pub kind: FrameKind,
    /// When the station took the message in, ns since the Unix epoch (the archive's
    /// `log_time`): one timeline for every robot, whatever its own clock says.
    pub time_ns: u64,
    /// The `/ws` frame: `{"type", "robot_id", ...fields}`, as every `/ws` client sends
    /// it (a clone shares the bytes).
    pub json: Utf8Bytes,
    /// The message alone, as Foxglove clients get it: the state's JSON, or the event
    /// as a `foxglove.Log`.
    pub payload: Bytes,
}

/// A subscriber's two receivers of the live feed.
#[derive(Debug)]
pub struct Lanes {
    pub states: broadcast::Receiver<Frame>,
    pub events: broadcast::Receiver<Frame>,
}

#[derive(Debug, Default)]
struct Robot {
    online: bool,
    /// Has held a presence token (or is replayed): only such ids enter the fleet.
    present: bool,
    state: Option<State>,
    events: VecDeque<Event>,
    states_received: u64,
    events_received: u64,
    /// Error-level events taken in, by kind (`EventKind::index`).
    error_events: ErrorCounts,
    last_state_at: Option<Instant>,
    /// The id as frames and the archive share it (made at the first state).
    shared_id: Option<Arc<str>>,
    /// What the robot last said about itself (asked when it came online).
    info: Option<Arc<proto::RobotInfo>>,
}

/// What `/metrics` says of a robot's agent (`vibrobot_robot_info`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AgentLabels {
    pub agent_version: String,
    pub protocol_version: u16,
    /// `sim` or `serial`.
    pub backend: &'static str,
}

impl AgentLabels {
    fn of(info: &proto::RobotInfo) -> AgentLabels {
        AgentLabels {
            agent_version: info.agent_version.clone(),
            protocol_version: info.protocol_version,
            backend: info.backend.name(),
        }
    }
}

/// A state the fleet took: the robot's shared id and the state's JSON, encoded once for
/// the live feed, Foxglove and the archive.
#[derive(Debug, Clone)]
pub struct TakenState {
    pub robot_id: Arc<str>,
    pub json: Bytes,
}

/// A state's JSON is about 560 bytes: one allocation, no regrowth.
const STATE_JSON_CAPACITY: usize = 768;

/// A count per event kind, in the order of `EventKind::ALL`.
pub type ErrorCounts = [u64; EventKind::ALL.len()];

/// One robot as the metrics see it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotCounts {
    pub id: String,
    pub online: bool,
    pub states_received: u64,
    pub events_received: u64,
    /// Error-level events by kind (`EventKind::index`): what an operator is paged for.
    pub error_events: ErrorCounts,
    /// Since the robot's last state; `None` before its first.
    pub state_age: Option<Duration>,
    /// What its agent said of itself, if it did.
    pub agent: Option<AgentLabels>,
}

/// The fleet registry. Cheap to share; every method takes `&self`.
#[derive(Debug)]
pub struct Fleet {
    /// By id; hashed, not ordered: a thousand robots' states look their robot up 50,000
    /// times a second, the sorted views are asked for rarely and sort what they return.
    /// Short ids sit in the table itself, so a lookup does not miss the cache twice.
    robots: Mutex<HashMap<CompactString, Robot>>,
    states: broadcast::Sender<Frame>,
    events: broadcast::Sender<Frame>,
    /// States and events refused: from an id with no presence token, or past the cap.
    refused: std::sync::atomic::AtomicU64,
}

impl Default for Fleet {
    fn default() -> Self {
        Fleet {
            robots: Mutex::new(HashMap::default()),
            states: broadcast::channel(FEED_CAPACITY).0,
            events: broadcast::channel(EVENT_LANE_CAPACITY).0,
            refused: std::sync::atomic::AtomicU64::new(0),
        }
    }
}

/// Who vouches for the robot a message is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Voucher {
    /// Its presence token on Zenoh: a robot the fleet has seen.
    Presence,
    /// The station itself: a replayed robot, admitted when its first message comes.
    Station,
}

/// [`Fleet::admit_replayed`] on the fleet's table, its lock held.
fn admit_replayed(robots: &mut HashMap<CompactString, Robot>, robot_id: &str) -> bool {
    if let Some(robot) = robots.get_mut(robot_id) {
        robot.present = true;
        return true;
    }
    let room = make_room(robots);
    if room {
        robots.insert(
            robot_id.into(),
            Robot {
                present: true,
                ..Robot::default()
            },
        );
    }
    room
}

/// Makes room for one more robot in a full table: the offline robot first, else none.
fn make_room(robots: &mut HashMap<CompactString, Robot>) -> bool {
    if robots.len() < MAX_ROBOTS {
        return true;
    }
    // The first by id, so which one goes does not depend on the hash.
    let offline = robots
        .iter()
        .filter(|(_, r)| !r.online)
        .map(|(id, _)| id)
        .min()
        .cloned();
    match offline {
        Some(id) => {
            robots.remove(&id);
            true
        }
        None => false,
    }
}

impl Fleet {
    fn robots(&self) -> MutexGuard<'_, HashMap<CompactString, Robot>> {
        self.robots
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// A presence token appeared (`true`) or went away. Only valid ids get here.
    /// Notes what robot `robot_id`, already in the fleet, said about itself.
    pub fn set_info(&self, robot_id: &str, info: &proto::RobotInfo) {
        if let Some(robot) = self.robots().get_mut(robot_id) {
            robot.info = Some(Arc::new(info.clone()));
        }
    }

    /// What each robot that said it is, said, sorted by id.
    pub fn infos(&self) -> Vec<(String, Arc<proto::RobotInfo>)> {
        let mut infos: Vec<(String, Arc<proto::RobotInfo>)> = self
            .robots()
            .iter()
            .filter_map(|(id, r)| r.info.clone().map(|info| (id.to_string(), info)))
            .collect();
        infos.sort_unstable_by(|a, b| a.0.cmp(&b.0));
        infos
    }

    pub fn set_online(&self, robot_id: &str, online: bool) {
        let mut robots = self.robots();
        if let Some(robot) = robots.get_mut(robot_id) {
            robot.online = online;
            robot.present = true;
        } else if online && make_room(&mut robots) {
            robots.insert(
                robot_id.into(),
                Robot {
                    online,
                    present: true,
                    ..Robot::default()
                },
            );
        }
    }

    /// A replayed robot (`replay.{robot}`): it has no presence on Zenoh, but the station
    /// itself vouches for it.
    pub fn admit_replayed(&self, robot_id: &str) -> bool {
        admit_replayed(&mut self.robots(), robot_id)
    }

    /// Runs `update` on a robot that is in the fleet (or, vouched for by the station, is
    /// admitted to it now, under the same lock); counts the message refused if not.
    fn with_known<R>(
        &self,
        robot_id: &str,
        voucher: Voucher,
        update: impl FnOnce(&mut Robot) -> R,
    ) -> Option<R> {
        let mut robots = self.robots();
        if voucher == Voucher::Station {
            admit_replayed(&mut robots, robot_id);
        }
        match robots.get_mut(robot_id).filter(|r| r.present) {
            Some(robot) => Some(update(robot)),
            None => {
                self.refused
                    .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                None
            }
        }
    }

    /// States and events refused since start (unknown ids, full table).
    pub fn refused(&self) -> u64 {
        self.refused.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Takes a state of a known robot, received at `received_ns`, and puts it on the
    /// live feed; `None` (and nothing kept) for an unknown id.
    pub fn update_state(
        &self,
        robot_id: &str,
        state: State,
        received_ns: u64,
    ) -> Option<TakenState> {
        self.take_state(robot_id, state, received_ns, Voucher::Presence)
    }

    /// [`Fleet::update_state`] for a replayed robot (`replay.{robot}`), admitted to the
    /// fleet by its first message (as [`Fleet::admit_replayed`]).
    pub fn update_replayed_state(
        &self,
        robot_id: &str,
        state: State,
        received_ns: u64,
    ) -> Option<TakenState> {
        self.take_state(robot_id, state, received_ns, Voucher::Station)
    }

    fn take_state(
        &self,
        robot_id: &str,
        state: State,
        received_ns: u64,
        voucher: Voucher,
    ) -> Option<TakenState> {
        let mut json = Vec::with_capacity(STATE_JSON_CAPACITY);
        crate::state_json::write_state(&state, &mut json);
        let shared_id = self.with_known(robot_id, voucher, |robot| {
            robot.state = Some(state);
            robot.states_received += 1;
            robot.last_state_at = Some(Instant::now());
            robot
                .shared_id
                .get_or_insert_with(|| Arc::from(robot_id))
                .clone()
        })?;
        let json = Bytes::from(json);
        // The /ws frame is the state's own JSON with two fields put in front.
        let frame = frame_around("state", robot_id, &json);
        // No subscriber is not an error: nobody is watching.
        let _ = self.states.send(Frame {
            robot_id: shared_id.clone(),
            kind: FrameKind::State,
            time_ns: received_ns,
            json: frame.into(),
            payload: json.clone(),
        });
        Some(TakenState {
            robot_id: shared_id,
            json,
        })
    }

    /// Takes an event of a known robot (its message cut to `MAX_EVENT_MESSAGE` bytes)
    /// and puts it on the live feed; returns its `foxglove.Log` (stamped with the
    /// robot's time) for the archive to record the same bytes, or `None` (and nothing
    /// kept) for an unknown id.
    pub fn push_event(&self, robot_id: &str, event: Event, received_ns: u64) -> Option<Bytes> {
        self.take_event(robot_id, event, received_ns, Voucher::Presence)
    }

    /// [`Fleet::push_event`] for a replayed robot, admitted by its first message.
    pub fn push_replayed_event(
        &self,
        robot_id: &str,
        event: Event,
        received_ns: u64,
    ) -> Option<Bytes> {
        self.take_event(robot_id, event, received_ns, Voucher::Station)
    }

    fn take_event(
        &self,
        robot_id: &str,
        mut event: Event,
        received_ns: u64,
        voucher: Voucher,
    ) -> Option<Bytes> {
        truncate_message(&mut event.message);
        let (event_kind, event_level) = (event.kind, event.level);
        let own = serde_json::to_vec(&event);
        let log = Bytes::from(crate::archive::schema::event_as_log(robot_id, &event).to_string());
        self.with_known(robot_id, voucher, |robot| {
            if robot.events.len() == RECENT_EVENTS {
                robot.events.pop_front();
            }
            robot.events.push_back(event);
            robot.events_received += 1;
            if event_level == Level::Error {
                robot.error_events[event_kind.index()] += 1;
            }
        })?;
        match own {
            Ok(own) => {
                self.broadcast_event(
                    robot_id,
                    received_ns,
                    frame_around("event", robot_id, &own),
                    log.clone(),
                );
            }
            Err(e) => warn!("cannot encode an event of {robot_id} for the live feed: {e}"),
        }
        Some(log)
    }

    fn broadcast_event(&self, robot_id: &str, time_ns: u64, json: String, payload: Bytes) {
        // No subscriber is not an error: nobody is watching.
        let _ = self.events.send(Frame {
            robot_id: robot_id.into(),
            kind: FrameKind::Event,
            time_ns,
            json: json.into(),
            payload,
        });
    }

    /// The robots live viewers should see now, sorted: those online, and replayed ones
    /// that sent a state in the last [`REPLAY_LINGER`].
    pub fn visible(&self) -> Vec<String> {
        let now = Instant::now();
        let mut visible = self
            .robots()
            .iter()
            .filter(|(id, r)| {
                r.online
                    || (id.starts_with(proto::keys::REPLAY_PREFIX)
                        && r.last_state_at
                            .is_some_and(|at| now.duration_since(at) < REPLAY_LINGER))
            })
            .map(|(id, _)| id.to_string())
            .collect::<Vec<_>>();
        visible.sort_unstable();
        visible
    }

    /// Every robot ever seen, sorted by id.
    pub fn list(&self) -> Vec<RobotView> {
        let mut list = self
            .robots()
            .iter()
            .map(|(id, r)| RobotView {
                id: id.to_string(),
                online: r.online,
                state: r.state.clone(),
            })
            .collect::<Vec<_>>();
        list.sort_unstable_by(|a, b| a.id.cmp(&b.id));
        list
    }

    pub fn get(&self, robot_id: &str) -> Option<RobotView> {
        self.robots().get(robot_id).map(|r| RobotView {
            id: robot_id.to_owned(),
            online: r.online,
            state: r.state.clone(),
        })
    }

    /// Whether the robot is online; `None` if it was never seen.
    pub fn online(&self, robot_id: &str) -> Option<bool> {
        self.robots().get(robot_id).map(|r| r.online)
    }

    /// Recent events, oldest first.
    pub fn events(&self, robot_id: &str) -> Option<Vec<Event>> {
        self.robots()
            .get(robot_id)
            .map(|r| r.events.iter().cloned().collect())
    }

    /// Every robot's counters, sorted by id (for `/metrics`).
    pub fn counts(&self) -> Vec<RobotCounts> {
        let now = Instant::now();
        let mut counts = self
            .robots()
            .iter()
            .map(|(id, r)| RobotCounts {
                id: id.to_string(),
                online: r.online,
                states_received: r.states_received,
                events_received: r.events_received,
                error_events: r.error_events,
                state_age: r.last_state_at.map(|at| now.duration_since(at)),
                agent: r.info.as_deref().map(AgentLabels::of),
            })
            .collect::<Vec<_>>();
        counts.sort_unstable_by(|a, b| a.id.cmp(&b.id));
        counts
    }

    pub fn states_received(&self, robot_id: &str) -> u64 {
        self.robots().get(robot_id).map_or(0, |r| r.states_received)
    }

    /// The live feed from now on: states, and events in their own lane.
    pub fn subscribe(&self) -> Lanes {
        Lanes {
            states: self.states.subscribe(),
            events: self.events.subscribe(),
        }
    }
}

/// Cuts `message` to at most `MAX_EVENT_MESSAGE` bytes, on a character boundary.
fn truncate_message(message: &mut String) {
    if message.len() > MAX_EVENT_MESSAGE {
        let mut end = MAX_EVENT_MESSAGE - " [cut]".len();
        while !message.is_char_boundary(end) {
            end -= 1;
        }
        message.truncate(end);
        message.push_str(" [cut]");
    }
}

/// `{"type": kind, "robot_id": id, ...fields of own}`, where `own` is a JSON object.
fn frame_around(kind: &str, robot_id: &str, own: &[u8]) -> String {
    let fields = std::str::from_utf8(own)
        .ok()
        .and_then(|text| text.strip_prefix('{'))
        .unwrap_or("}");
    let separator = if fields.trim_start().starts_with('}') {
        ""
    } else {
        ","
    };
    let mut frame = String::with_capacity(32 + kind.len() + 2 * robot_id.len() + own.len());
    frame.push_str("{\"type\":\"");
    frame.push_str(kind);
    frame.push_str("\",\"robot_id\":");
    if robot_id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
    {
        frame.push('"');
        frame.push_str(robot_id);
        frame.push('"');
    } else {
        // Escaped as JSON wants (valid ids need none).
        frame.push_str(&serde_json::Value::from(robot_id).to_string());
    }
    frame.push_str(separator);
    frame.push_str(fields);
    frame
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_are_listed_sorted_and_frames_carry_type_and_id() {
        let fleet = Fleet::default();
        let mut feed = fleet.subscribe();
        fleet.set_online("r2", true);
        fleet.set_online("r1", true);
        let state = State {
            seq: 7,
            ..State::default()
        };
        let taken = fleet.update_state("r1", state.clone(), 1).unwrap();
        // What the archive records is the state's own JSON, and the frames share it.
        assert_eq!(&*taken.robot_id, "r1");
        assert_eq!(serde_json::from_slice::<State>(&taken.json).unwrap(), state);
        fleet.set_online("r1", false);
        let ids: Vec<_> = fleet.list().into_iter().map(|r| r.id).collect();
        assert_eq!(ids, ["r1", "r2"]);
        assert_eq!(fleet.online("r1"), Some(false));
        assert_eq!(fleet.online("r9"), None);
        let frame = feed.states.try_recv().unwrap();
        let v: serde_json::Value = serde_json::from_str(&frame.json).unwrap();
        assert_eq!(v["type"], "state");
        assert_eq!(v["robot_id"], "r1");
        assert_eq!(v["mode"], "idle");
        assert_eq!(v["seq"], 7);
        assert_eq!(frame.payload, taken.json);
        assert!(Arc::ptr_eq(&frame.robot_id, &taken.robot_id));
    }

    #[test]
    fn frames_escape_ids_that_json_would_not_take_as_they_are() {
        for id in ["r1", "replay.r-1_x", "a\"b\\c", "é"] {
            let frame = frame_around("state", id, br#"{"seq":1}"#);
            let v: serde_json::Value = serde_json::from_str(&frame).unwrap();
            assert_eq!(v["robot_id"], id, "{frame}");
            assert_eq!(v["seq"], 1);
        }
        let empty = frame_around("event", "r1", b"{}");
        assert_eq!(empty, r#"{"type":"event","robot_id":"r1"}"#);
    }

    fn event(message: &str) -> Event {
        Event {
            t_ns: 0,
            kind: proto::EventKind::Fault,
            level: proto::Level::Error,
            mode: proto::Mode::Fault,
            message: message.to_owned(),
        }
    }

    #[test]
    fn ids_without_presence_and_past_the_cap_stay_out() {
        let fleet = Fleet::default();
        assert!(fleet.update_state("forged", State::default(), 1).is_none());
        assert!(fleet.push_event("forged", event("x"), 1).is_none());
        assert_eq!(fleet.online("forged"), None);
        assert_eq!(fleet.refused(), 2);
        for i in 0..MAX_ROBOTS + 100 {
            fleet.set_online(&format!("r{i}"), true);
        }
        assert_eq!(fleet.list().len(), MAX_ROBOTS);
        // An offline robot makes room for a new one: the first by id, whatever the
        // table's order.
        fleet.set_online("r1", false);
        fleet.set_online("r0", false);
        fleet.set_online("newcomer", true);
        assert_eq!(fleet.online("newcomer"), Some(true));
        assert_eq!(fleet.online("r0"), None);
        assert_eq!(fleet.online("r1"), Some(false));
        let list = fleet.list();
        assert_eq!(list.len(), MAX_ROBOTS);
        assert!(
            list.windows(2).all(|w| w[0].id < w[1].id),
            "not sorted by id"
        );
    }

    #[test]
    fn the_last_200_events_are_kept_and_every_one_and_each_error_counted() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        for n in 0..RECENT_EVENTS + 50 {
            let mut e = event(&n.to_string());
            (e.kind, e.level) = match n % 10 {
                0 => (EventKind::Fault, Level::Error),
                1 => (EventKind::CarriedAway, Level::Warning),
                _ => (EventKind::ModeChanged, Level::Info),
            };
            fleet.push_event("r1", e, n as u64).unwrap();
        }
        let kept: Vec<String> = fleet
            .events("r1")
            .unwrap()
            .into_iter()
            .map(|e| e.message)
            .collect();
        let last: Vec<String> = (50..RECENT_EVENTS + 50).map(|n| n.to_string()).collect();
        assert_eq!(kept, last);
        let counts = &fleet.counts()[0];
        assert_eq!(counts.events_received, RECENT_EVENTS as u64 + 50);
        let mut errors = [0; EventKind::ALL.len()];
        errors[EventKind::Fault.index()] = 25;
        assert_eq!(counts.error_events, errors, "warnings are not errors");
    }

    #[test]
    fn states_are_counted_and_the_latest_shown() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        assert_eq!(fleet.get("r1").unwrap().state, None);
        for seq in 1..=3 {
            let state = State {
                seq,
                ..State::default()
            };
            fleet.update_state("r1", state, seq).unwrap();
        }
        assert_eq!(fleet.states_received("r1"), 3);
        assert_eq!(fleet.states_received("r9"), 0);
        let view = fleet.get("r1").unwrap();
        assert_eq!((view.online, view.state.map(|s| s.seq)), (true, Some(3)));
        assert_eq!(fleet.get("r9"), None);
        let counts = fleet.counts();
        assert_eq!(counts.len(), 1);
        assert_eq!(
            (counts[0].id.as_str(), counts[0].states_received),
            ("r1", 3)
        );
        assert!(counts[0].state_age.is_some());
    }

    #[test]
    fn live_viewers_see_robots_online_and_replays_that_spoke_lately() {
        let fleet = Fleet::default();
        fleet.set_online("r2", true);
        fleet.set_online("r1", true);
        fleet.set_online("gone", true);
        fleet.set_online("gone", false);
        let (fresh, stale, silent) = ("replay.1.r1", "replay.1.r2", "replay.1.r3");
        for id in [fresh, stale, silent] {
            assert!(fleet.admit_replayed(id));
        }
        // A replayed robot is in the fleet: its states are taken without a presence.
        fleet.update_state(fresh, State::default(), 1).unwrap();
        fleet.update_state(stale, State::default(), 1).unwrap();
        let long_ago = Instant::now() - REPLAY_LINGER - Duration::from_millis(10);
        fleet.robots().get_mut(stale).unwrap().last_state_at = Some(long_ago);
        // An id that is not a replay's does not linger, online or not.
        fleet.update_state("r2", State::default(), 1).unwrap();
        assert_eq!(fleet.visible(), ["r1", "r2", fresh]);
    }

    #[test]
    fn a_replay_needs_room_as_a_robot_does() {
        let fleet = Fleet::default();
        for i in 0..MAX_ROBOTS {
            fleet.set_online(&format!("r{i}"), true);
        }
        assert!(!fleet.admit_replayed("replay.1.r1"));
        assert!(fleet
            .update_state("replay.1.r1", State::default(), 1)
            .is_none());
        fleet.set_online("r7", false);
        assert!(fleet.admit_replayed("replay.1.r1"));
        assert_eq!(fleet.online("r7"), None, "the offline robot made the room");
        assert!(
            fleet.admit_replayed("replay.1.r1"),
            "admitted again: still in"
        );
        assert!(fleet
            .update_state("replay.1.r1", State::default(), 1)
            .is_some());
    }

    #[test]
    fn a_replayed_message_admits_its_robot_if_there_is_room() {
        let fleet = Fleet::default();
        // A live robot's message needs its presence; a replayed one's the station vouches for.
        assert!(fleet.update_state("r1", State::default(), 1).is_none());
        assert!(fleet
            .update_replayed_state("replay.1.r1", State::default(), 1)
            .is_some());
        assert!(fleet
            .push_replayed_event("replay.1.r2", event("hello"), 2)
            .is_some());
        assert_eq!(fleet.events("replay.1.r2").unwrap().len(), 1);
        assert_eq!(fleet.refused(), 1);
        for i in 0..MAX_ROBOTS {
            fleet.set_online(&format!("r{i}"), true);
        }
        // No room (every place a robot online; the replayed ones made room for them):
        // refused, and counted.
        assert!(fleet
            .update_replayed_state("replay.1.r3", State::default(), 3)
            .is_none());
        assert!(fleet.online("replay.1.r3").is_none());
        assert_eq!(fleet.refused(), 2);
    }

    #[test]
    fn long_event_messages_are_cut() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        assert!(fleet
            .push_event("r1", event(&"é".repeat(1 << 19)), 1)
            .is_some());
        // One of exactly the longest kept is kept whole.
        let longest = "x".repeat(MAX_EVENT_MESSAGE);
        fleet.push_event("r1", event(&longest), 3).unwrap();
        assert_eq!(fleet.events("r1").unwrap().pop().unwrap().message, longest);
        // Three bytes a character: the cut falls inside one and moves back to its start.
        assert!(fleet
            .push_event("r1", event(&"€".repeat(1000)), 2)
            .is_some());
        let events = fleet.events("r1").unwrap();
        for kept in [&events[0], &events[2]] {
            let kept = &kept.message;
            assert!(kept.len() <= MAX_EVENT_MESSAGE, "{}", kept.len());
            assert!(kept.len() >= MAX_EVENT_MESSAGE - 3, "{}", kept.len());
            assert!(kept.ends_with("[cut]"));
        }
    }
}
