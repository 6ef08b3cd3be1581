//! Stops from one client socket (`/ws`, Foxglove): never refused, and never a task more
//! than the robots it stops. A stop for a robot with none of this socket's stops in
//! flight is sent at once; stops for a robot whose stop still waits for its ack fold
//! into one more stop, sent when that ack comes, and each is answered with it. A socket
//! so holds at most one stop task per robot the fleet knows (the fleet's table is
//! bounded). A cap on stops in flight, as before, refused a fleet's "stop all" past it.

use super::error::ApiError;
use super::robots::{send, unknown_robot, AckView};
use super::AppState;
use proto::CommandKind;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, MutexGuard};

/// Tells the socket's client how its stops to `robot` went: `count` stops, all answered
/// by this one outcome.
pub type StopReply = Arc<dyn Fn(&str, &Result<AckView, ApiError>, usize) + Send + Sync>;

/// One socket's stops.
#[derive(Clone)]
pub struct StopLane {
    app: AppState,
    /// Who sends, as the archive's command records name it.
    client: String,
    reply: StopReply,
    folds: Folds,
}

impl std::fmt::Debug for StopLane {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StopLane")
            .field("client", &self.client)
            .field("in_flight", &self.folds.lock().len())
            .finish_non_exhaustive()
    }
}

impl StopLane {
    pub fn new(app: AppState, client: String, reply: StopReply) -> StopLane {
        StopLane {
            app,
            client,
            reply,
            folds: Folds::default(),
        }
    }

    /// Sends the stop `kind` (a stop, or a drive at speed 0) to `robot`, or folds it into
    /// the next one; the outcome goes to the reply, never back to the caller, which
    /// does not wait.
    pub fn stop(&self, robot: &str, kind: CommandKind) {
        // A robot the fleet never saw takes no task and no entry: answered now.
        if let Some(unknown) = unknown_robot(&self.app, robot) {
            (self.reply)(robot, &Err(unknown), 1);
            return;
        }
        let Some(mut in_flight) = self.folds.begin(robot) else {
            return;
        };
        let lane = self.clone();
        let robot = robot.to_owned();
        tokio::spawn(async move {
            let mut answering = 1;
            loop {
                let outcome = send(&lane.app, &robot, kind, &lane.client).await;
                (lane.reply)(&robot, &outcome, answering);
                match in_flight.next() {
                    Some(folded) => answering = folded,
                    None => return,
                }
            }
        });
    }
}

/// Per robot with a stop in flight: the stops that came since it was sent.
#[derive(Clone, Default)]
struct Folds(Arc<Mutex<HashMap<String, usize>>>);

impl Folds {
    /// A stop for `robot`: the entry to send it under if none is in flight, or `None`
    /// when it folds into the one in flight.
    fn begin(&self, robot: &str) -> Option<InFlight> {
        let mut folded = self.lock();
        if let Some(count) = folded.get_mut(robot) {
            *count = count.saturating_add(1);
            return None;
        }
        folded.insert(robot.to_owned(), 0);
        Some(InFlight {
            folds: self.clone(),
            robot: Some(robot.to_owned()),
        })
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<String, usize>> {
        // Counts stay consistent whatever a panicking holder did: take them.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A robot's entry while its stop task runs; should the task end any other way than
/// through its loop (a panic, or a runtime that drops it unstarted), the entry goes with
/// it, so that the next stop is sent rather than folded into a task that no longer runs.
struct InFlight {
    folds: Folds,
    robot: Option<String>,
}

impl InFlight {
    /// After an answer: the stops that came meanwhile, to send one more for; `None`
    /// when none did, and the entry is gone, in the same hold of the lock that saw none
    /// waiting, so that one coming now starts a task of its own.
    fn next(&mut self) -> Option<usize> {
        let robot = self.robot.as_ref()?;
        let mut folded = self.folds.lock();
        match folded.get_mut(robot) {
            Some(count) if *count > 0 => Some(std::mem::take(count)),
            _ => {
                folded.remove(robot);
                drop(folded);
                self.robot = None;
                None
            }
        }
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if let Some(robot) = self.robot.take() {
            self.folds.lock().remove(&robot);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn stops_that_come_while_one_is_in_flight_are_answered_by_one_more() {
        let folds = Folds::default();
        let mut first = folds.begin("r1").expect("none in flight");
        assert!(folds.begin("r1").is_none());
        assert!(folds.begin("r1").is_none());
        assert!(
            folds.begin("r2").is_some(),
            "another robot's stop is its own"
        );
        assert_eq!(first.next(), Some(2));
        assert_eq!(first.next(), None);
        assert!(
            folds.begin("r1").is_some(),
            "after the last answer, a new task"
        );
    }

    #[test]
    fn a_stop_task_that_dies_leaves_no_entry_behind() {
        let folds = Folds::default();
        let first = folds.begin("r1").expect("none in flight");
        assert!(folds.begin("r1").is_none());
        let died = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
            let _in_flight = first;
            panic!("a stop task dies between its send and its answer");
        }));
        assert!(died.is_err());
        assert!(
            folds.begin("r1").is_some(),
            "the next stop is sent, not folded into a task that no longer runs"
        );
    }
}
