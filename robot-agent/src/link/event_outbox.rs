//! Events leave the control threads through here, so that a tick never waits on the
//! network. Events go out with `CongestionControl::Block` (they say what happened and
//! are not to be dropped), and on a congested link such a put waits for room, up to
//! Zenoh's `wait_before_close` (5 s) or the link's lease. A control thread waiting there
//! would neither tick nor fail safe nor answer a stop. Zenoh queues two batches of
//! 64 KiB per priority, some hundreds of events; a fleet's stop posts a thousand mode
//! changes in one round of ticks. One thread per process does the waiting instead, in
//! the order the events were posted.

use super::publish;
use crate::metrics::AgentMetrics;
use proto::{Event, Level};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use tracing::{info, warn};

/// Events waiting for the network, over all robots of the process: a thousand robots'
/// stop and its mode changes twice over. Past it, events are dropped and counted: the
/// link has been stalled for longer than any event is worth waiting for.
pub const OUTBOX_CAPACITY: usize = 4096;

/// The control threads' end: posting never waits. Cheap to clone.
#[derive(Debug, Clone)]
pub(super) struct EventOutbox {
    queue: SyncSender<(usize, Event)>,
    dropped: Arc<AtomicU64>,
    /// `vibrobot_agent_events_dropped_total`, where the agent keeps metrics.
    metrics: Option<Arc<AgentMetrics>>,
}

impl EventOutbox {
    /// An outbox and the end its sender reads, holding `capacity` events.
    fn bounded(
        capacity: usize,
        metrics: Option<Arc<AgentMetrics>>,
    ) -> (EventOutbox, Receiver<(usize, Event)>) {
        let (queue, waiting) = std::sync::mpsc::sync_channel(capacity);
        let outbox = EventOutbox {
            queue,
            dropped: Arc::default(),
            metrics,
        };
        (outbox, waiting)
    }

    /// Starts the thread that logs each robot's events under its id and publishes them
    /// on its publisher (both by the robot's index); it ends, having sent everything
    /// posted, once every clone of the outbox is gone.
    pub(super) fn start(
        robots: Vec<RobotEvents>,
        metrics: Option<Arc<AgentMetrics>>,
    ) -> std::io::Result<(EventOutbox, std::thread::JoinHandle<()>)> {
        let (outbox, waiting) = EventOutbox::bounded(OUTBOX_CAPACITY, metrics);
        let sender = std::thread::Builder::new()
            .name("event-outbox".into())
            .spawn(move || send_all(&robots, &waiting))?;
        Ok((outbox, sender))
    }

    /// Hands `events` of robot `robot` to the sending thread, without waiting.
    pub(super) fn post(&self, robot: usize, events: Vec<Event>) {
        for event in events {
            match self.queue.try_send((robot, event)) {
                Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                Err(TrySendError::Full(_)) => {
                    if let Some(metrics) = &self.metrics {
                        metrics.event_dropped();
                    }
                    let dropped = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
                    if dropped == 1 || dropped % 1000 == 0 {
                        warn!(
                            "{dropped} event(s) dropped: the link has not taken them for too long"
                        );
                    }
                }
            }
        }
    }
}

/// Where one robot's events go: the log, under its id (a fleet process logs for many
/// robots), and its events publisher.
pub(super) struct RobotEvents {
    pub(super) robot_id: String,
    pub(super) publisher: zenoh::pubsub::Publisher<'static>,
}

fn send_all(robots: &[RobotEvents], waiting: &Receiver<(usize, Event)>) {
    for (index, event) in waiting {
        // An index without a robot is a caller's mistake: skipped, not a panic.
        let Some(robot) = robots.get(index) else {
            continue;
        };
        let id = robot.robot_id.as_str();
        match event.level {
            Level::Error => warn!(robot = %id, kind = ?event.kind, "{}", event.message),
            _ => info!(robot = %id, kind = ?event.kind, "{}", event.message),
        }
        publish(&robot.publisher, &event);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proto::{EventKind, Mode};

    fn events(n: usize) -> Vec<Event> {
        (0..n)
            .map(|i| Event {
                t_ns: i as u64,
                kind: EventKind::ModeChanged,
                level: Level::Info,
                mode: Mode::Idle,
                message: format!("event {i}"),
            })
            .collect()
    }

    #[test]
    fn posting_never_waits_and_an_outbox_nobody_empties_drops_past_its_capacity() {
        let metrics = Arc::new(AgentMetrics::new("r1"));
        let (outbox, waiting) = EventOutbox::bounded(8, Some(metrics.clone()));
        // Nobody reads `waiting`, as when the link is stalled: posting returns anyway.
        outbox.post(0, events(20));
        assert_eq!(outbox.dropped.load(Ordering::Relaxed), 12);
        let text = metrics.encode().unwrap();
        assert!(
            text.contains("\nvibrobot_agent_events_dropped_total 12\n"),
            "{text}"
        );
        let taken: Vec<(usize, u64)> = waiting.try_iter().map(|(r, e)| (r, e.t_ns)).collect();
        assert_eq!(
            taken,
            (0..8).map(|t| (0, t)).collect::<Vec<_>>(),
            "in order"
        );
    }

    #[test]
    fn the_sender_publishes_every_robot_s_events_in_order_then_ends() {
        use zenoh::Wait;
        let config = fleet_link::loopback::loopback_config(None, None).unwrap();
        let session = zenoh::open(config).wait().unwrap();
        let seen = session.declare_subscriber("outbox-test/**").wait().unwrap();
        let publishers = ["r1", "r2"]
            .map(|id| RobotEvents {
                robot_id: id.into(),
                publisher: session
                    .declare_publisher(format!("outbox-test/{id}"))
                    .wait()
                    .unwrap(),
            })
            .into();
        let (outbox, sender) = EventOutbox::start(publishers, None).unwrap();
        outbox.post(1, events(3));
        outbox.post(0, events(2));
        // An index without a publisher is skipped, not a panic.
        outbox.post(7, events(1));
        drop(outbox);
        sender.join().unwrap();
        let mut got = Vec::new();
        while got.len() < 5 {
            let sample = seen
                .recv_timeout(std::time::Duration::from_secs(5))
                .unwrap()
                .expect("all five events");
            let event: Event = proto::decode(&sample.payload().to_bytes()).unwrap();
            got.push((sample.key_expr().as_str().to_owned(), event.t_ns));
        }
        let key = |r: &str, t| (format!("outbox-test/{r}"), t);
        assert_eq!(
            got,
            [
                key("r2", 0),
                key("r2", 1),
                key("r2", 2),
                key("r1", 0),
                key("r1", 1)
            ]
        );
    }

    #[test]
    fn each_event_is_logged_under_its_robot_s_id() {
        use zenoh::Wait;
        let config = fleet_link::loopback::loopback_config(None, None).unwrap();
        let session = zenoh::open(config).wait().unwrap();
        let robots = ["r1", "r2"].map(|id| RobotEvents {
            robot_id: id.into(),
            publisher: session
                .declare_publisher(format!("outbox-log-test/{id}"))
                .wait()
                .unwrap(),
        });
        let (outbox, waiting) = EventOutbox::bounded(8, None);
        let mut reached = events(1);
        reached[0].message = "goal of 0.3 m reached".into();
        outbox.post(1, reached);
        drop(outbox);
        let log = crate::log_capture::logged(|| send_all(&robots, &waiting));
        let line = log
            .lines()
            .find(|l| l.contains("goal of 0.3 m reached"))
            .unwrap_or_else(|| panic!("not logged: {log}"));
        assert!(line.contains("robot=r2"), "{line}");
    }
}
