//! What the station knows of each robot: presence (liveliness), the latest state, recent
//! events; and the live feed of frames that WebSocket clients follow.

use proto::{Event, State};
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::sync::broadcast;

/// Events kept per robot for `GET /robots/{id}/events`.
const RECENT_EVENTS: usize = 200;
/// Frames buffered per WebSocket client before a slow one starts losing them.
pub const FEED_CAPACITY: usize = 1024;

/// A robot as the REST API shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotView {
    pub id: String,
    pub online: bool,
    pub state: Option<State>,
}

/// One message of the live feed, serialised once for every client.
#[derive(Debug, Clone)]
pub struct Frame {
    pub robot_id: Arc<str>,
    pub json: Arc<str>,
}

#[derive(Debug, Default)]
struct Robot {
    online: bool,
    state: Option<State>,
    events: VecDeque<Event>,
    states_received: u64,
}

/// The fleet registry. Cheap to share; every method takes `&self`.
#[derive(Debug)]
pub struct Fleet {
    robots: Mutex<BTreeMap<String, Robot>>,
    feed: broadcast::Sender<Frame>,
}

impl Default for Fleet {
    fn default() -> Self {
        Fleet {
            robots: Mutex::new(BTreeMap::new()),
            feed: broadcast::channel(FEED_CAPACITY).0,
        }
    }
}

impl Fleet {
    fn robots(&self) -> MutexGuard<'_, BTreeMap<String, Robot>> {
        self.robots
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub fn set_online(&self, robot_id: &str, online: bool) {
        self.robots().entry(robot_id.to_owned()).or_default().online = online;
    }

    pub fn update_state(&self, robot_id: &str, state: State) {
        let frame = frame_json("state", robot_id, &state);
        {
            let mut robots = self.robots();
            let robot = robots.entry(robot_id.to_owned()).or_default();
            robot.state = Some(state);
            robot.states_received += 1;
        }
        self.broadcast(robot_id, frame);
    }

    pub fn push_event(&self, robot_id: &str, event: Event) {
        let frame = frame_json("event", robot_id, &event);
        {
            let mut robots = self.robots();
            let events = &mut robots.entry(robot_id.to_owned()).or_default().events;
            if events.len() == RECENT_EVENTS {
                events.pop_front();
            }
            events.push_back(event);
        }
        self.broadcast(robot_id, frame);
    }

    fn broadcast(&self, robot_id: &str, json: Option<String>) {
        if let Some(json) = json {
            // No subscriber is not an error: nobody is watching.
            let _ = self.feed.send(Frame {
                robot_id: robot_id.into(),
                json: json.into(),
            });
        }
    }

    /// Every robot ever seen, sorted by id.
    pub fn list(&self) -> Vec<RobotView> {
        self.robots()
            .iter()
            .map(|(id, r)| RobotView {
                id: id.clone(),
                online: r.online,
                state: r.state.clone(),
            })
            .collect()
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

    pub fn states_received(&self, robot_id: &str) -> u64 {
        self.robots().get(robot_id).map_or(0, |r| r.states_received)
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Frame> {
        self.feed.subscribe()
    }
}

/// `{"type": kind, "robot_id": id, ...fields of value}`.
fn frame_json<T: Serialize>(kind: &str, robot_id: &str, value: &T) -> Option<String> {
    let mut object = match serde_json::to_value(value).ok()? {
        serde_json::Value::Object(map) => map,
        _ => return None,
    };
    object.insert("type".into(), kind.into());
    object.insert("robot_id".into(), robot_id.into());
    serde_json::to_string(&object).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_are_listed_sorted_and_frames_carry_type_and_id() {
        let fleet = Fleet::default();
        let mut feed = fleet.subscribe();
        fleet.set_online("r2", true);
        fleet.update_state("r1", State::default());
        fleet.set_online("r1", false);
        let ids: Vec<_> = fleet.list().into_iter().map(|r| r.id).collect();
        assert_eq!(ids, ["r1", "r2"]);
        assert_eq!(fleet.online("r1"), Some(false));
        assert_eq!(fleet.online("r9"), None);
        let frame = feed.try_recv().unwrap();
        let v: serde_json::Value = serde_json::from_str(&frame.json).unwrap();
        assert_eq!(v["type"], "state");
        assert_eq!(v["robot_id"], "r1");
        assert_eq!(v["mode"], "idle");
    }
}
