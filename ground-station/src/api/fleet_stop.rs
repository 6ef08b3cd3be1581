//! `POST /fleet/stop`: a stop to every online robot at once, never rate-limited; the
//! button a fleet's operator reaches for. Requests that come while a round of stops is
//! under way are answered by the next round, which starts when that one ends and stops
//! every robot again (a drive sent in between cannot outlive it): however many come,
//! one round (a stop per robot, at most the fleet's 2048) is out at a time, and at most
//! one more waits.

use super::error::ApiError;
use super::robots::send;
use super::AppState;
use axum::extract::{ConnectInfo, State};
use axum::Json;
use proto::{AckResult, CommandKind};
use serde::Serialize;
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::sync::watch;

/// What a round of stops came to.
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema)]
#[schema(example = json!({"robots": 3, "stopped": ["r1", "r2"], "failed": {"r3": {"code": "no_ack", "message": "robot \"r3\" did not acknowledge within 1000 ms"}}}))]
pub struct FleetStopped {
    /// The online robots a stop was sent to.
    pub robots: usize,
    /// Those that acked it, sorted.
    pub stopped: Vec<String>,
    /// Those that did not, with why, as `POST /robots/{id}/stop` would have answered.
    pub failed: BTreeMap<String, StopFailure>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StopFailure {
    pub code: String,
    pub message: String,
}

/// The station's rounds of fleet stops.
#[derive(Debug, Default)]
pub struct FleetStops {
    rounds: Mutex<Rounds>,
    /// The last round finished, and its outcome.
    finished: watch::Sender<Option<Arc<(u64, FleetStopped)>>>,
}

#[derive(Debug, Default)]
struct Rounds {
    /// The number of the last round started (the first is 1).
    started: u64,
    running: bool,
    /// Asked for while one runs: the next round, and who asked first.
    again: Option<String>,
}

impl FleetStops {
    /// A round of stops that starts after this call: the one it starts, or the next.
    pub(crate) async fn request(app: &AppState, client: String) -> FleetStopped {
        let stops = &app.fleet_stops;
        let mut finished = stops.finished.subscribe();
        let round = {
            let mut rounds = stops.lock();
            if rounds.running {
                rounds.again.get_or_insert(client);
                rounds.started + 1
            } else {
                rounds.running = true;
                rounds.started += 1;
                tokio::spawn(run_rounds(app.clone(), rounds.started, client));
                rounds.started
            }
        };
        loop {
            if let Some(done) = finished.borrow_and_update().as_ref() {
                if done.0 >= round {
                    return done.1.clone();
                }
            }
            if finished.changed().await.is_err() {
                // The station is going away with its state: nothing was answered.
                return FleetStopped::default();
            }
        }
    }

    fn lock(&self) -> MutexGuard<'_, Rounds> {
        self.rounds.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Runs round `round` for `client`, then the next while one was asked for.
async fn run_rounds(app: AppState, mut round: u64, mut client: String) {
    loop {
        let outcome = stop_every_online_robot(&app, &client).await;
        let stops = &app.fleet_stops;
        stops
            .finished
            .send_replace(Some(Arc::new((round, outcome))));
        let mut rounds = stops.lock();
        match rounds.again.take() {
            Some(next) => {
                rounds.started += 1;
                round = rounds.started;
                client = next;
            }
            None => {
                rounds.running = false;
                return;
            }
        }
    }
}

async fn stop_every_online_robot(app: &AppState, client: &str) -> FleetStopped {
    let robots: Vec<String> = app
        .fleet
        .list()
        .into_iter()
        // Online is a presence token on Zenoh, which a replayed robot (a recording:
        // nothing to stop) never has; its id's prefix says nothing, for a live robot
        // may carry it too (an agent from before `replay.` ids were refused).
        .filter(|r| r.online)
        .map(|r| r.id)
        .collect();
    let client = format!("fleet stop {client}");
    let sends = robots
        .iter()
        .map(|id| send(app, id, CommandKind::Stop, &client));
    let outcomes = futures_util::future::join_all(sends).await;
    let mut stopped = FleetStopped {
        robots: robots.len(),
        ..FleetStopped::default()
    };
    for (id, outcome) in robots.into_iter().zip(outcomes) {
        let failure = match outcome {
            Ok(ack) if ack.result == AckResult::Accepted => {
                stopped.stopped.push(id);
                continue;
            }
            Ok(ack) => StopFailure {
                code: "rejected".to_owned(),
                message: ack.reason.unwrap_or_else(|| "refused".to_owned()),
            },
            Err(ApiError { code, message, .. }) => StopFailure {
                code: code.to_owned(),
                message,
            },
        };
        stopped.failed.insert(id, failure);
    }
    stopped
}

/// Never rate-limited: every online robot at once, each as `POST /robots/{id}/stop`.
#[utoipa::path(
    post,
    path = "/fleet/stop",
    operation_id = "stop_fleet",
    tag = "robots",
    responses(
        (status = 200, description = "A stop went to every online robot; which acked it and which did not (a round that began after this request)", body = FleetStopped),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn stop_fleet(
    State(app): State<AppState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
) -> Json<FleetStopped> {
    Json(FleetStops::request(&app, client.to_string()).await)
}
