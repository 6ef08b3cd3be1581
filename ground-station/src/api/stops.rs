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
    /// Per robot with a stop in flight: the stops that came since it was sent.
    folded: Arc<Mutex<HashMap<String, usize>>>,
}

impl std::fmt::Debug for StopLane {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StopLane")
            .field("client", &self.client)
            .field("in_flight", &self.lock().len())
            .finish_non_exhaustive()
    }
}

impl StopLane {
    pub fn new(app: AppState, client: String, reply: StopReply) -> StopLane {
        StopLane {
            app,
            client,
            reply,
            folded: Arc::default(),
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
        {
            let mut folded = self.lock();
            if let Some(count) = folded.get_mut(robot) {
                *count = count.saturating_add(1);
                return;
            }
            folded.insert(robot.to_owned(), 0);
        }
        let lane = self.clone();
        let robot = robot.to_owned();
        tokio::spawn(async move {
            let mut in_flight = InFlight {
                folded: lane.folded.clone(),
                robot: Some(robot.clone()),
            };
            let mut answering = 1;
            loop {
                let outcome = send(&lane.app, &robot, kind, &lane.client).await;
                (lane.reply)(&robot, &outcome, answering);
                let mut folded = lane.lock();
                match folded.get_mut(&robot) {
                    Some(count) if *count > 0 => answering = std::mem::take(count),
                    _ => {
                        // In the same hold of the lock that saw no stop waiting: one
                        // coming now starts a task of its own.
                        folded.remove(&robot);
                        in_flight.robot = None;
                        return;
                    }
                }
            }
        });
    }

    fn lock(&self) -> MutexGuard<'_, HashMap<String, usize>> {
        // Counts stay consistent whatever a panicking holder did: take them.
        self.folded.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A robot's entry while its stop task runs; should the task end any other way than
/// through its loop (a panic), the entry goes with it, so that the next stop is sent
/// rather than folded into a task that no longer runs.
struct InFlight {
    folded: Arc<Mutex<HashMap<String, usize>>>,
    robot: Option<String>,
}

impl Drop for InFlight {
    fn drop(&mut self) {
        if let Some(robot) = self.robot.take() {
            let mut folded = self.folded.lock().unwrap_or_else(|p| p.into_inner());
            folded.remove(&robot);
        }
    }
}
