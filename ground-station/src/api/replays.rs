//! `/replays`: replay an archived mission into this station's fleet view, so WebSocket
//! clients see it as if live. Replayed robots appear as `replay.{id}`; they have no
//! presence on Zenoh, so they are never commandable.

use super::error::ApiError;
use super::AppState;
use crate::archive::replay::{self, Payload, ReplayControl, ReplayOptions};
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::Json;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

#[derive(Debug)]
struct Running {
    mission: String,
    rate: f64,
    control: Arc<ReplayControl>,
}

/// The station's replays.
#[derive(Debug, Default)]
pub struct Replays {
    next_id: AtomicU64,
    running: Mutex<BTreeMap<u64, Running>>,
}

#[derive(Debug, Serialize)]
pub struct ReplayView {
    pub id: u64,
    pub mission: String,
    pub rate: f64,
    pub position_s: f64,
    pub paused: bool,
    pub finished: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StartBody {
    mission: String,
    #[serde(default)]
    rate: Option<f64>,
    #[serde(default, rename = "loop")]
    looped: bool,
    #[serde(default)]
    start_offset_s: Option<f64>,
    #[serde(default)]
    robot: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SeekBody {
    offset_s: f64,
}

fn view(id: u64, r: &Running) -> ReplayView {
    ReplayView {
        id,
        mission: r.mission.clone(),
        rate: r.rate,
        position_s: r.control.position().as_secs_f64(),
        paused: r.control.is_paused(),
        finished: r.control.is_stopped(),
    }
}

fn running(app: &AppState) -> std::sync::MutexGuard<'_, BTreeMap<u64, Running>> {
    app.replays
        .running
        .lock()
        .unwrap_or_else(|p| p.into_inner())
}

fn unknown(id: u64) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "unknown_replay",
        format!("no replay {id}"),
    )
}

pub async fn list(State(app): State<AppState>) -> Json<Vec<ReplayView>> {
    Json(running(&app).iter().map(|(id, r)| view(*id, r)).collect())
}

pub async fn start(
    State(app): State<AppState>,
    body: Bytes,
) -> Result<(StatusCode, Json<ReplayView>), ApiError> {
    let body: StartBody = serde_json::from_slice(&body).map_err(|e| {
        ApiError::malformed(format!(
            "expected {{\"mission\",\"rate\"?,\"loop\"?,\"start_offset_s\"?,\"robot\"?}}: {e}"
        ))
    })?;
    let rate = body.rate.unwrap_or(1.0);
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(ApiError::out_of_range(
            "rate",
            format!("must be above 0 and at most 1000, got {rate}"),
        ));
    }
    let offset = body.start_offset_s.unwrap_or(0.0);
    if !(offset.is_finite() && offset >= 0.0) {
        return Err(ApiError::out_of_range(
            "start_offset_s",
            format!("must be zero or positive, got {offset}"),
        ));
    }
    let archive = app.archive.clone().ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_archive",
            "this station records no missions",
        )
    })?;
    let path = archive.path(&body.mission).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "unknown_mission",
            format!("no mission {:?}", body.mission),
        )
    })?;
    let robot = body.robot.clone();
    let messages = tokio::task::spawn_blocking(move || replay::load(&path, robot.as_deref()))
        .await
        .map_err(|e| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "replay_error",
                e.to_string(),
            )
        })?
        .map_err(|e| ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "unreadable_mission", e))?;
    let control = Arc::new(ReplayControl::default());
    let id = app.replays.next_id.fetch_add(1, Ordering::Relaxed) + 1;
    let entry = Running {
        mission: body.mission.clone(),
        rate,
        control: control.clone(),
    };
    let shown = view(id, &entry);
    running(&app).insert(id, entry);
    let options = ReplayOptions {
        rate,
        looped: body.looped,
        start_offset: Duration::from_secs_f64(offset),
    };
    let fleet = app.fleet.clone();
    tokio::spawn(async move {
        replay::play(&messages, options, &control, |m| {
            let id = format!("replay.{}", m.robot_id);
            match &m.payload {
                Payload::State(state) => fleet.update_state(&id, state.clone()),
                Payload::Event(event) => fleet.push_event(&id, event.clone()),
            }
        })
        .await;
        control.stop();
    });
    Ok((StatusCode::CREATED, Json(shown)))
}

pub async fn act(
    State(app): State<AppState>,
    Path((id, action)): Path<(u64, String)>,
    body: Bytes,
) -> Result<Json<ReplayView>, ApiError> {
    let all = running(&app);
    let entry = all.get(&id).ok_or_else(|| unknown(id))?;
    match action.as_str() {
        "pause" => entry.control.pause(),
        "resume" => entry.control.resume(),
        "stop" => entry.control.stop(),
        "seek" => {
            let seek: SeekBody = serde_json::from_slice(&body).map_err(|e| {
                ApiError::malformed(format!("expected {{\"offset_s\": seconds}}: {e}"))
            })?;
            if !(seek.offset_s.is_finite() && seek.offset_s >= 0.0) {
                return Err(ApiError::out_of_range(
                    "offset_s",
                    format!("must be zero or positive, got {}", seek.offset_s),
                ));
            }
            entry.control.seek(Duration::from_secs_f64(seek.offset_s));
        }
        other => {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "not_found",
                format!("no replay action {other:?}: pause, resume, seek or stop"),
            ))
        }
    }
    Ok(Json(view(id, entry)))
}
