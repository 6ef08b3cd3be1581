//! `GET /api/v1/ready`: whether the station can do its job now (interfaces §4). 503 with
//! the reasons while it cannot; `/health` stays liveness (the process answers).

use super::AppState;
use axum::extract::State;
use axum::http::StatusCode;
use axum::Json;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A drop of ingested messages keeps the station not ready this long.
pub const DROPPING_FOR: Duration = Duration::from_secs(5);

/// What readiness remembers between probes: the ingest drop count last seen.
#[derive(Debug, Default)]
pub struct Readiness {
    seen: Mutex<Seen>,
}

#[derive(Debug, Default)]
struct Seen {
    dropped: u64,
    last_drop: Option<Instant>,
}

impl Readiness {
    /// Whether the ingest dropped messages since the last probe or in the last
    /// [`DROPPING_FOR`].
    fn dropping(&self, dropped: u64, now: Instant) -> bool {
        let mut seen = self
            .seen
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if dropped > seen.dropped {
            seen.dropped = dropped;
            seen.last_drop = Some(now);
        }
        seen.last_drop
            .is_some_and(|at| now.duration_since(at) < DROPPING_FOR)
    }
}

/// `GET /ready`'s answer.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
#[schema(example = json!({"status": "not_ready", "reasons": ["the archive cannot write: No space left on device (os error 28)"]}))]
pub struct ReadyView {
    /// `ready` or `not_ready`.
    pub status: String,
    /// Why not, in words (absent when ready).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub reasons: Vec<String>,
}

#[utoipa::path(
    get,
    path = "/ready",
    operation_id = "ready",
    tag = "station",
    security(()),
    responses(
        (status = 200, description = "The station can do its job", body = ReadyView),
        (status = 503, description = "It cannot now, and why", body = ReadyView),
    )
)]
pub async fn ready(State(app): State<AppState>) -> (StatusCode, Json<ReadyView>) {
    let mut reasons = Vec::new();
    if app.link.session_closed() {
        reasons.push("the Zenoh session is closed".to_owned());
    }
    if let Some(archive) = &app.archive {
        if let Some(reason) = archive.stalled() {
            reasons.push(format!("the archive cannot write: {reason}"));
        } else if let Err(e) = archive.can_create_files() {
            reasons.push(format!("the archive cannot write: {e}"));
        }
    }
    if app
        .readiness
        .dropping(app.link.ingest_dropped(), Instant::now())
    {
        reasons.push(format!(
            "the ingest is dropping messages (it cannot keep up; {} in all)",
            app.link.ingest_dropped()
        ));
    }
    let status = if reasons.is_empty() {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    let word = if reasons.is_empty() {
        "ready"
    } else {
        "not_ready"
    };
    (
        status,
        Json(ReadyView {
            status: word.to_owned(),
            reasons,
        }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drop_keeps_the_station_not_ready_for_a_while() {
        let readiness = Readiness::default();
        let t0 = Instant::now();
        assert!(!readiness.dropping(0, t0));
        assert!(readiness.dropping(3, t0));
        assert!(readiness.dropping(3, t0 + Duration::from_secs(4)));
        assert!(!readiness.dropping(3, t0 + DROPPING_FOR));
        assert!(readiness.dropping(4, t0 + Duration::from_secs(6)));
    }
}
