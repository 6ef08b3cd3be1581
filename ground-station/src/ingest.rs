//! The station's one ingest loop. Zenoh callbacks only decode and `try_send` an
//! [`Inbound`] into a bounded channel; one thread owns what follows: the fleet view and
//! the archive, mission rotation included (which joins a writer thread, and must never
//! run inside a Zenoh callback). A full channel drops the message and counts it; Zenoh
//! is never blocked.

use crate::archive::{self, Archive, Topic};
use crate::fleet::Fleet;
use proto::{Event, State};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use tracing::warn;

/// Messages waiting for the ingest thread: 3 s of a 100-robot fleet at 50 Hz.
pub const INGEST_QUEUE: usize = 16_384;

/// What the Zenoh side hands over, already decoded, with the station's receive time.
#[derive(Debug)]
pub enum Inbound {
    State {
        robot: String,
        received_ns: u64,
        state: State,
    },
    Event {
        robot: String,
        received_ns: u64,
        event: Event,
    },
    Presence {
        robot: String,
        online: bool,
    },
    /// A command this station sent and what came of it, for the archive only.
    Command {
        robot: String,
        received_ns: u64,
        sent_ns: u64,
        record: archive::CommandRecord,
    },
}

/// The callbacks' end of the channel. Cheap to clone.
#[derive(Debug, Clone)]
pub struct IngestSender {
    tx: SyncSender<Inbound>,
    dropped: Arc<AtomicU64>,
}

impl IngestSender {
    /// Hands `message` over without waiting; a full queue drops it (counted, and
    /// logged at most once per 10,000).
    pub fn offer(&self, message: Inbound) {
        match self.tx.try_send(message) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => {}
            Err(TrySendError::Full(_)) => {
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
    let (tx, rx) = sync_channel(INGEST_QUEUE);
    let dropped = Arc::new(AtomicU64::new(0));
    std::thread::Builder::new()
        .name("ingest".into())
        .spawn(move || run(&rx, &fleet, archive.as_deref()))?;
    Ok((
        IngestSender {
            tx,
            dropped: dropped.clone(),
        },
        dropped,
    ))
}

fn run(rx: &Receiver<Inbound>, fleet: &Fleet, archive: Option<&Archive>) {
    while let Ok(message) = rx.recv() {
        apply(message, fleet, archive);
    }
}

/// One message into the fleet and, for robots the fleet knows (they hold a presence
/// token), the mission.
pub fn apply(message: Inbound, fleet: &Fleet, archive: Option<&Archive>) {
    match message {
        Inbound::Presence { robot, online } => fleet.set_online(&robot, online),
        Inbound::State {
            robot,
            received_ns,
            state,
        } => {
            let t_ns = state.t_ns;
            // Encoded once, by the fleet: the archive records the same bytes.
            if let (Some(taken), Some(archive)) = (fleet.update_state(&robot, state), archive) {
                archive.record_encoded(taken.robot_id, Topic::State, received_ns, t_ns, taken.json);
            }
        }
        Inbound::Event {
            robot,
            received_ns,
            mut event,
        } => {
            crate::fleet::truncate_message(&mut event.message);
            if fleet.knows(&robot) {
                if let Some(archive) = archive {
                    let log = archive::schema::event_as_log(&robot, &event, received_ns);
                    archive.record(&robot, Topic::Events, received_ns, event.t_ns, &log);
                }
            }
            fleet.push_event(&robot, event);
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

    #[test]
    fn a_full_queue_drops_and_counts_without_blocking() {
        let (tx, _rx) = sync_channel(2);
        let sender = IngestSender {
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
        };
        for _ in 0..5 {
            sender.offer(Inbound::Presence {
                robot: "r1".into(),
                online: true,
            });
        }
        assert_eq!(sender.dropped.load(Ordering::Relaxed), 3);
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
