//! The station's one ingest loop. Zenoh callbacks only decode and offer an [`Inbound`]
//! to a bounded queue; one thread owns what follows: the fleet view and the archive,
//! mission rotation included (which joins a writer thread, and must never run inside a
//! Zenoh callback). A full queue drops the message and counts it; Zenoh is never
//! blocked. The thread takes everything queued per wake-up: at 50,000 states a second a
//! wake-up per message cost the Zenoh threads and this one more than the work.

use crate::archive::{self, Archive, Topic};
use crate::batch_queue::{BatchQueue, PushError};
use crate::fleet::Fleet;
use compact_str::CompactString;
use proto::{Event, State};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tracing::warn;

/// Messages waiting for the ingest thread: 1.3 s of a 1000-robot fleet at 50 Hz. A
/// station starved of CPU for a quarter of a second (a noisy host) gets the backlog
/// from Zenoh in one burst: 14,000 states were seen at once, and 16,384 places dropped
/// some.
pub const INGEST_QUEUE: usize = 65_536;

/// Places beyond [`INGEST_QUEUE`] for presence changes, events and command records: a
/// queue full of states must not lose a robot's arrival or departure (the fleet view
/// would be wrong until its next change) nor an event (a fault, a robot carried away),
/// which the agent sends as never to be dropped. Bounded too: a flood of those is
/// dropped and counted like states.
pub const INGEST_RESERVE: usize = 8192;

/// How long the ingest thread lets messages gather after a batch: what the fleet view
/// and the live clients lag by at most.
const GATHER: Duration = Duration::from_millis(2);

/// How long the ingest thread sleeps with nothing queued before looking again; it is
/// woken by the first message, so this only bounds a missed close.
const IDLE_WAIT: Duration = Duration::from_secs(1);

/// What the Zenoh side hands over, already decoded, with the station's receive time.
#[derive(Debug)]
pub enum Inbound {
    State {
        robot: CompactString,
        received_ns: u64,
        state: State,
    },
    Event {
        robot: CompactString,
        received_ns: u64,
        event: Event,
    },
    Presence {
        robot: CompactString,
        online: bool,
    },
    /// What a robot said about itself when it came online: for `/metrics` and the
    /// archive.
    Info {
        robot: CompactString,
        received_ns: u64,
        info: Box<proto::RobotInfo>,
    },
    /// A command this station sent and what came of it, for the archive only.
    Command {
        robot: CompactString,
        received_ns: u64,
        sent_ns: u64,
        record: archive::CommandRecord,
    },
}

/// The callbacks' end of the queue. Cheap to clone; the ingest thread ends when the
/// last clone is gone.
#[derive(Debug, Clone)]
pub struct IngestSender {
    queue: Arc<BatchQueue<Inbound>>,
    dropped: Arc<AtomicU64>,
    _closes: Arc<CloseOnDrop>,
}

/// Closes the queue when the last sender is dropped.
#[derive(Debug)]
struct CloseOnDrop(Arc<BatchQueue<Inbound>>);

impl Drop for CloseOnDrop {
    fn drop(&mut self) {
        self.0.close();
    }
}

impl IngestSender {
    fn new(queue: Arc<BatchQueue<Inbound>>, dropped: Arc<AtomicU64>) -> IngestSender {
        IngestSender {
            _closes: Arc::new(CloseOnDrop(queue.clone())),
            queue,
            dropped,
        }
    }

    /// Hands `message` over without waiting; a full queue drops it (counted, and
    /// logged at most once per 10,000). States see the queue full first; the rarer
    /// messages have [`INGEST_RESERVE`] more places.
    pub fn offer(&self, message: Inbound) {
        let queued = match message {
            Inbound::State { .. } => self.queue.push(message, false),
            Inbound::Event { .. }
            | Inbound::Presence { .. }
            | Inbound::Command { .. }
            | Inbound::Info { .. } => self.queue.push_beyond(message, INGEST_RESERVE),
        };
        match queued {
            Ok(()) | Err(PushError::Closed(_)) => {}
            Err(PushError::Full(_)) => {
                let dropped = self.dropped.fetch_add(1, Ordering::Relaxed);
                if dropped % 10_000 == 0 {
                    warn!(
                        "the ingest queue is full: {} message(s) dropped so far",
                        dropped + 1
                    );
                }
            }
        }
    }
}

/// Starts the ingest thread; it ends when every sender is gone.
pub fn start(
    fleet: Arc<Fleet>,
    archive: Option<Arc<Archive>>,
) -> std::io::Result<(IngestSender, Arc<AtomicU64>)> {
    let queue = Arc::new(BatchQueue::new(INGEST_QUEUE));
    let dropped = Arc::new(AtomicU64::new(0));
    let taken = queue.clone();
    std::thread::Builder::new()
        .name("ingest".into())
        .spawn(move || run(&taken, &fleet, archive.as_deref()))?;
    Ok((IngestSender::new(queue, dropped.clone()), dropped))
}

fn run(queue: &BatchQueue<Inbound>, fleet: &Fleet, archive: Option<&Archive>) {
    // Swapped with the queue's own, so both keep their capacity.
    let mut batch = Vec::new();
    while queue.take(&mut batch, IDLE_WAIT) {
        let busy = !batch.is_empty();
        for message in batch.drain(..) {
            apply(message, fleet, archive);
        }
        if busy {
            // Let the next batch gather, so a busy fleet costs the Zenoh threads a
            // wake-up of this one per batch, not per message.
            std::thread::sleep(GATHER);
        }
    }
}

/// One message into the fleet and, for robots the fleet knows (they hold a presence
/// token), the mission.
pub fn apply(message: Inbound, fleet: &Fleet, archive: Option<&Archive>) {
    match message {
        Inbound::Presence { robot, online } => {
            if let (false, Some(archive)) = (online, archive) {
                archive.forget_info(&robot);
            }
            fleet.set_online(&robot, online);
        }
        Inbound::Info {
            robot,
            received_ns,
            info,
        } => {
            fleet.set_info(&robot, &info);
            // An answer that comes after its robot left would name it in files it is
            // not in.
            if let (Some(true), Some(archive)) = (fleet.online(&robot), archive) {
                archive.record_info(&robot, received_ns, &info);
            }
        }
        Inbound::State {
            robot,
            received_ns,
            state,
        } => {
            let t_ns = state.t_ns;
            // Encoded once, by the fleet: the archive records the same bytes.
            if let (Some(taken), Some(archive)) =
                (fleet.update_state(&robot, state, received_ns), archive)
            {
                archive.record_encoded(taken.robot_id, Topic::State, received_ns, t_ns, taken.json);
            }
        }
        Inbound::Event {
            robot,
            received_ns,
            event,
        } => {
            let t_ns = event.t_ns;
            // Cut and encoded once, by the fleet: the archive records the live feed's log.
            if let (Some(log), Some(archive)) =
                (fleet.push_event(&robot, event, received_ns), archive)
            {
                archive.record_encoded(
                    Arc::from(robot.as_str()),
                    Topic::Events,
                    received_ns,
                    t_ns,
                    log,
                );
            }
        }
        Inbound::Command {
            robot,
            received_ns,
            sent_ns,
            record,
        } => {
            if let Some(archive) = archive {
                archive.record(&robot, Topic::Commands, received_ns, sent_ns, &record);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(n: u64) -> Inbound {
        Inbound::State {
            robot: format!("r{}", n % 1000 + 1).into(),
            received_ns: n,
            state: State::default(),
        }
    }

    fn presence(robot: &str, online: bool) -> Inbound {
        Inbound::Presence {
            robot: robot.into(),
            online,
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_blocking() {
        let sender = IngestSender::new(Arc::new(BatchQueue::new(2)), Arc::new(AtomicU64::new(0)));
        for n in 0..5 {
            sender.offer(state(n));
        }
        assert_eq!(sender.dropped.load(Ordering::Relaxed), 3);
    }

    #[test]
    fn a_queue_full_of_states_still_takes_presence_and_events_up_to_its_reserve() {
        let queue = Arc::new(BatchQueue::new(4));
        let sender = IngestSender::new(queue.clone(), Arc::new(AtomicU64::new(0)));
        for n in 0..6 {
            sender.offer(state(n));
        }
        assert_eq!(sender.dropped.load(Ordering::Relaxed), 2);
        // r9 leaves and r10 arrives while the ingest thread is behind; a fault comes.
        sender.offer(presence("r9", false));
        sender.offer(presence("r10", true));
        sender.offer(Inbound::Event {
            robot: "r1".into(),
            received_ns: 7,
            event: proto::Event {
                t_ns: 7,
                kind: proto::EventKind::Fault,
                level: proto::Level::Error,
                mode: proto::Mode::Fault,
                message: "the board stopped the motor".into(),
            },
        });
        assert_eq!(
            sender.dropped.load(Ordering::Relaxed),
            2,
            "none of those lost"
        );
        let fleet = Fleet::default();
        let mut batch = Vec::new();
        assert!(queue.take(&mut batch, Duration::ZERO));
        assert_eq!(batch.len(), 7);
        for message in batch.drain(..) {
            apply(message, &fleet, None);
        }
        assert_eq!(fleet.online("r10"), Some(true));
        // The reserve is bounded as well: a flood of presence changes is dropped too.
        for n in 0..INGEST_RESERVE + 10 {
            sender.offer(presence(&format!("x{n}"), true));
        }
        // 4 places and the reserve's 8192 take all but 6 of them.
        assert_eq!(sender.dropped.load(Ordering::Relaxed), 2 + 6);
    }

    #[test]
    fn a_starved_stations_backlog_arrives_at_once_and_is_all_taken() {
        // A thousand robots at 50 Hz for 0.4 s, handed over in one burst while the
        // ingest thread takes nothing (Zenoh delivering after the station was starved
        // of the CPU): the 16,384 places of before dropped 3,616 of these.
        let dropped = Arc::new(AtomicU64::new(0));
        let sender = IngestSender::new(Arc::new(BatchQueue::new(INGEST_QUEUE)), dropped.clone());
        for n in 0..20_000 {
            sender.offer(state(n));
        }
        assert_eq!(dropped.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn the_queue_closes_when_the_last_sender_is_gone() {
        let queue = Arc::new(BatchQueue::new(4));
        let sender = IngestSender::new(queue.clone(), Arc::new(AtomicU64::new(0)));
        let second = sender.clone();
        drop(sender);
        second.offer(Inbound::Presence {
            robot: "r1".into(),
            online: true,
        });
        let mut batch = Vec::new();
        assert!(queue.take(&mut batch, Duration::ZERO));
        assert_eq!(batch.len(), 1, "a sender still open took the message");
        batch.clear();
        drop(second);
        assert!(
            !queue.take(&mut batch, Duration::from_secs(5)),
            "the ingest thread would wait on a queue nobody can fill"
        );
    }

    #[test]
    fn the_ingest_thread_applies_what_is_offered() {
        let fleet = Arc::new(Fleet::default());
        let (sender, dropped) = start(fleet.clone(), None).unwrap();
        sender.offer(presence("r1", true));
        sender.offer(state(0));
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while fleet.states_received("r1") == 0 {
            assert!(std::time::Instant::now() < deadline, "nothing was applied");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(fleet.online("r1"), Some(true));
        assert_eq!(dropped.load(Ordering::Relaxed), 0);
    }

    #[test]
    fn states_of_robots_without_presence_stay_out() {
        let fleet = Fleet::default();
        let state = |robot: &str| Inbound::State {
            robot: robot.into(),
            received_ns: 1,
            state: State::default(),
        };
        apply(state("r1"), &fleet, None);
        assert_eq!(fleet.online("r1"), None);
        apply(
            Inbound::Presence {
                robot: "r1".into(),
                online: true,
            },
            &fleet,
            None,
        );
        apply(state("r1"), &fleet, None);
        assert_eq!(fleet.states_received("r1"), 1);
    }
}

#[cfg(test)]
mod info_tests {
    use super::*;

    fn info_of(robot: &str) -> Inbound {
        Inbound::Info {
            robot: robot.into(),
            received_ns: 1,
            info: Box::new(crate::robot_info::example()),
        }
    }

    /// The info topics of a finished mission file.
    fn info_topics(path: &std::path::Path) -> Vec<String> {
        let bytes = std::fs::read(path).unwrap();
        let mut topics: Vec<String> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap().channel.topic.clone())
            .filter(|t| t.ends_with("/info"))
            .collect();
        topics.dedup();
        topics
    }

    /// An answer that comes after its robot has left is not taken for a robot present:
    /// the files that follow do not name it. One that stays is named in each.
    #[test]
    fn an_answer_after_its_robot_left_names_it_in_no_file() {
        let scratch = tempfile::tempdir().unwrap();
        let archive = Arc::new(Archive::open(scratch.path()).unwrap());
        archive.start_mission(None).unwrap();
        let fleet = Fleet::default();
        for message in [
            presence_of("stays", true),
            info_of("stays"),
            presence_of("leaves", true),
            presence_of("leaves", false),
            info_of("leaves"),
        ] {
            apply(message, &fleet, Some(&archive));
        }
        let next = archive.start_mission(None).unwrap();
        archive.stop_mission().unwrap();
        assert_eq!(
            info_topics(&scratch.path().join(next)),
            ["/robots/stays/info"]
        );
        assert!(
            fleet.counts().iter().all(|r| r.agent.is_some()),
            "the fleet keeps both"
        );
    }

    fn presence_of(robot: &str, online: bool) -> Inbound {
        Inbound::Presence {
            robot: robot.into(),
            online,
        }
    }
}
