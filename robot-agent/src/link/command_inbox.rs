//! Where a robot's command queries wait for its control loop.
//!
//! Zenoh's default queryable handler is a channel of 256 whose sender waits when it is
//! full, and it sends from Zenoh's own receiving thread. Commands arriving faster than
//! the control loop answers them (a station's script gone wrong, several stations at
//! once) would fill it and then hold that thread: no heartbeat would land, for any robot
//! on the session, and every robot would fail safe; a stop would wait its turn. Here the
//! query is handed over without waiting. Past [`WAITING`] waiting commands a new one is
//! dropped unanswered (its sender sees no ack); a stop is taken up to [`STOPS_BEYOND`]
//! more, so that stops are the last thing a flood keeps out.

use crate::metrics::AgentMetrics;
use proto::Command;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use tokio::sync::mpsc;
use tracing::warn;

/// The most commands of one robot waiting for its control loop.
pub const WAITING: usize = 256;
/// How many more stops may wait once [`WAITING`] commands do.
pub const STOPS_BEYOND: usize = 1024;

/// Where the queryable's callback puts a robot's command queries.
pub struct Inbox {
    /// The robot's id, for the log (a fleet process has many inboxes).
    robot_id: String,
    admission: Arc<Admission>,
    queries: mpsc::UnboundedSender<Taken>,
    /// Counts what is dropped, as robot `.1` of the process.
    metrics: Option<(Arc<AgentMetrics>, usize)>,
}

/// Where the robot's task takes them from, in the order they came.
pub struct Outlet {
    queries: mpsc::UnboundedReceiver<Taken>,
    admission: Arc<Admission>,
}

/// A command query taken in, and what its payload decoded to.
pub struct Taken {
    pub query: zenoh::query::Query,
    pub command: Result<Command, proto::DecodeError>,
    /// Its place among the waiting, given back when dropped: keep it until answered.
    pub place: Place,
    /// Whether it only stops the robot (decoded, `CommandKind::is_stop`).
    pub stop: bool,
}

/// One waiting command's place in its robot's inbox.
pub struct Place(Arc<Admission>);

/// A robot's inbox and its outlet; `metrics` counts what is dropped, as robot `.1` of
/// the process.
pub fn inbox(robot_id: &str, metrics: Option<(Arc<AgentMetrics>, usize)>) -> (Inbox, Outlet) {
    let (queries, taken) = mpsc::unbounded_channel();
    let admission = Arc::<Admission>::default();
    let outlet = Outlet {
        queries: taken,
        admission: admission.clone(),
    };
    let inbox = Inbox {
        robot_id: robot_id.to_owned(),
        admission,
        queries,
        metrics,
    };
    (inbox, outlet)
}

impl Inbox {
    /// Takes `query` in, or drops it (its sender's query then ends with no reply). For
    /// Zenoh's callback: never waits.
    pub fn offer(&self, query: zenoh::query::Query) {
        let bytes = query
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let command = proto::decode::<Command>(&bytes);
        let stop = command.as_ref().is_ok_and(|c| c.kind.is_stop());
        if !self.admit(stop) {
            if let Some((metrics, robot)) = &self.metrics {
                metrics.command_dropped(*robot);
            }
            return;
        }
        if stop {
            self.admission.stops_waiting.fetch_add(1, Ordering::AcqRel);
        }
        let taken = Taken {
            query,
            command,
            place: Place(self.admission.clone()),
            stop,
        };
        // Only with the robot's task gone (shutting down); the command is then dropped
        // with its place.
        let _ = self.queries.send(taken);
    }
}

impl Inbox {
    /// Whether a command may wait; the log says when a run of dropped ones begins.
    fn admit(&self, stop: bool) -> bool {
        let admitted = self.admission.admit(stop);
        if self.admission.begins_dropping(admitted) {
            warn!(
                robot = %self.robot_id,
                "commands are arriving faster than the robot answers them: past {} waiting, new ones are dropped unanswered ({} for a stop)",
                WAITING,
                WAITING + STOPS_BEYOND
            );
        }
        admitted
    }
}

impl Outlet {
    /// The next command query, once one is there; `None` once the inbox is gone.
    pub async fn next(&mut self) -> Option<Taken> {
        let taken = self.queries.recv().await?;
        if taken.stop {
            self.admission.stops_waiting.fetch_sub(1, Ordering::AcqRel);
        }
        Some(taken)
    }

    /// Whether a stop waits behind the command last taken: a drive that came before it
    /// is then not carried out (the stop is the later word, and it should not wait for
    /// the drives ahead of it).
    pub fn stop_waiting(&self) -> bool {
        self.admission.stops_waiting.load(Ordering::Acquire) > 0
    }
}

impl Drop for Place {
    fn drop(&mut self) {
        self.0.done();
    }
}

/// Counts one robot's waiting commands, and says when one must be dropped.
#[derive(Debug, Default)]
pub struct Admission {
    waiting: AtomicUsize,
    /// Stops taken in and not yet taken out.
    stops_waiting: AtomicUsize,
    /// Whether the last offer was dropped: the log says when dropping begins, not each.
    dropping: AtomicBool,
}

impl Admission {
    /// Whether a command may wait (and then it counts as waiting until [`Admission::done`]);
    /// `stop` for a command that only stops the robot.
    pub fn admit(&self, stop: bool) -> bool {
        let bound = if stop {
            WAITING + STOPS_BEYOND
        } else {
            WAITING
        };
        self.waiting
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < bound).then_some(n + 1)
            })
            .is_ok()
    }

    /// Whether an offer so answered begins a run of dropped ones: the log says so once
    /// a run.
    fn begins_dropping(&self, admitted: bool) -> bool {
        let was_dropping = self.dropping.swap(!admitted, Ordering::Relaxed);
        !admitted && !was_dropping
    }

    /// A command admitted earlier has been answered (or given up on).
    pub fn done(&self) {
        // Never below 0, even if called once too often.
        let _ = self
            .waiting
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
    }

    /// Commands waiting now.
    #[cfg(test)]
    fn waiting(&self) -> usize {
        self.waiting.load(Ordering::Acquire)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drives_wait_up_to_the_bound_and_stops_beyond_it() {
        let admission = Admission::default();
        for _ in 0..WAITING {
            assert!(admission.admit(false));
        }
        assert!(!admission.admit(false), "one drive too many");
        assert_eq!(admission.waiting(), WAITING);
        for _ in 0..STOPS_BEYOND {
            assert!(admission.admit(true));
        }
        assert!(!admission.admit(true), "one stop too many");
        assert!(!admission.admit(false));
        assert_eq!(admission.waiting(), WAITING + STOPS_BEYOND);
        // Answered stops make room for stops first; a drive waits for room below the bound.
        admission.done();
        assert!(!admission.admit(false));
        assert!(admission.admit(true));
        for _ in 0..=STOPS_BEYOND {
            admission.done();
        }
        assert_eq!(admission.waiting(), WAITING - 1);
        assert!(admission.admit(false));
        assert!(!admission.admit(false));
    }

    #[test]
    fn a_place_is_given_back_when_dropped() {
        let admission = Arc::new(Admission::default());
        assert!(admission.admit(false));
        let place = Place(admission.clone());
        assert_eq!(admission.waiting(), 1);
        drop(place);
        assert_eq!(admission.waiting(), 0);
    }

    #[test]
    fn done_never_counts_below_nothing() {
        let admission = Admission::default();
        admission.done();
        assert_eq!(admission.waiting(), 0);
        assert!(admission.admit(false));
        assert_eq!(admission.waiting(), 1);
        admission.done();
        admission.done();
        assert_eq!(admission.waiting(), 0);
    }

    #[test]
    fn a_run_of_drops_is_begun_once() {
        let admission = Admission::default();
        let runs: Vec<bool> = [true, false, false, true, false, true]
            .into_iter()
            .map(|admitted| admission.begins_dropping(admitted))
            .collect();
        assert_eq!(runs, [false, true, false, false, true, false]);
    }

    #[test]
    fn dropping_is_remembered_until_a_command_is_admitted() {
        let (inbox, _outlet) = inbox("r1", None);
        let dropping = || inbox.admission.dropping.load(Ordering::Relaxed);
        for _ in 0..WAITING {
            inbox.admit(false);
        }
        assert!(!dropping());
        assert!(!inbox.admit(false));
        assert!(dropping());
        assert!(inbox.admit(true));
        assert!(!dropping());
    }

    #[test]
    fn the_log_names_the_robot_whose_commands_are_dropped() {
        let (inbox, _outlet) = inbox("r5", None);
        let log = crate::log_capture::logged(|| {
            for _ in 0..=WAITING {
                inbox.admit(false);
            }
        });
        let line = log
            .lines()
            .find(|l| l.contains("commands are arriving faster"))
            .unwrap_or_else(|| panic!("not logged: {log}"));
        assert!(line.contains("robot=r5"), "{line}");
    }
}
