//! `/replays`: replay an archived mission into this station's fleet view, so WebSocket
//! clients see it as if live. Replayed robots appear as `replay.{robot}` (`replay.r1`);
//! they have no presence on Zenoh, so they are never commandable. A replay's thread runs
//! at nice 19, behind live work.
//!
//! A replay reads its file as it plays, on a thread of its own: a file may hold
//! millions of messages. A complete mission is read through its chunk index
//! (`archive::replay_indexed`), one being recorded from its start
//! (`archive::replay_stream`); either may wait for the disk, which must not hold up an
//! async worker.

use super::error::ApiError;
use super::AppState;
use crate::archive::replay::{self, Payload, ReplayControl, ReplayOptions, Timeline};
use crate::archive::replay_indexed::Seekable;
use crate::archive::ArchiveError;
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
    /// How long the mission is, when its file is complete (indexed); one being recorded
    /// grows, and a seek past what was read of it is not known to be past its end.
    whole_span: Option<Duration>,
}

/// The station's replays.
#[derive(Debug, Default)]
pub struct Replays {
    next_id: AtomicU64,
    running: Mutex<BTreeMap<u64, Running>>,
}

#[derive(Debug, Serialize, utoipa::ToSchema)]
#[schema(example = json!({"id": 1, "mission": "mission-20261215T101500Z-042.mcap", "rate": 1.0, "position_s": 2.5, "paused": false, "finished": false, "loading": false}))]
pub struct ReplayView {
    pub id: u64,
    pub mission: String,
    pub rate: f64,
    pub position_s: f64,
    pub paused: bool,
    pub finished: bool,
    /// Its place is taken and its file still being read: it has not started.
    pub loading: bool,
}

/// What `POST /replays` takes.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"mission": "mission-20261215T101500Z-042.mcap", "rate": 2.0}))]
pub(crate) struct StartBody {
    /// A mission file's name, as `GET /missions` lists it.
    mission: String,
    /// Playback speed, above 0 and at most 1000; 1 by default.
    #[serde(default)]
    #[schema(exclusive_minimum = 0.0, maximum = 1000.0)]
    rate: Option<f64>,
    /// Start again at the end.
    #[serde(default, rename = "loop")]
    looped: bool,
    /// Where to start, seconds into the mission.
    #[serde(default)]
    #[schema(minimum = 0.0)]
    start_offset_s: Option<f64>,
    /// Only this robot's messages.
    #[serde(default)]
    robot: Option<String>,
}

/// What `POST /replays/{id}/seek` takes.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SeekBody {
    /// Seconds into the mission.
    #[schema(minimum = 0.0)]
    offset_s: f64,
}

/// What `POST /replays/{id}/{action}` does.
#[derive(Debug, utoipa::ToSchema)]
#[schema(rename_all = "snake_case")]
#[allow(dead_code)] // Documents the path parameter; the handler matches its text.
pub(crate) enum ReplayAction {
    Pause,
    Resume,
    Stop,
    Seek,
}

/// Longest offset accepted (a year): `Duration` cannot hold every `f64`, and no mission
/// is longer.
pub const MAX_OFFSET_S: f64 = 366.0 * 86_400.0;
/// Replays kept at once; finished ones make room.
pub const MAX_REPLAYS: usize = 16;
/// States and events one replay reads ahead of the one it plays, at most (~290 bytes
/// each: ~17 MB; 16 replays ~280 MB): a second and more of a thousand robots.
pub const MAX_READ_AHEAD: usize = 60_000;

/// An offset in seconds from outside: finite, zero or more, at most `MAX_OFFSET_S`.
fn offset(field: &str, seconds: f64) -> Result<Duration, ApiError> {
    if seconds.is_finite() && (0.0..=MAX_OFFSET_S).contains(&seconds) {
        Ok(Duration::from_secs_f64(seconds))
    } else {
        Err(ApiError::out_of_range(
            field,
            format!("must be between 0 and {MAX_OFFSET_S} seconds, got {seconds:?}"),
        ))
    }
}

fn view(id: u64, r: &Running) -> ReplayView {
    ReplayView {
        id,
        mission: r.mission.clone(),
        rate: r.rate,
        position_s: r.control.position().as_secs_f64(),
        paused: r.control.is_paused(),
        finished: r.control.is_stopped(),
        loading: r.control.is_loading(),
    }
}

impl Replays {
    /// Stops every replay (the station is stopping): their threads end at once.
    pub fn stop_all(&self) {
        for replay in self.running().values() {
            replay.control.stop();
        }
    }

    fn running(&self) -> std::sync::MutexGuard<'_, BTreeMap<u64, Running>> {
        self.running.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A replay's place among the running ones, taken before its file is read.
struct Slot {
    replays: Arc<Replays>,
    id: Option<u64>,
}

impl Slot {
    /// The replay starts: the place is its own.
    fn keep(mut self) {
        self.id = None;
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        if let Some(id) = self.id {
            self.replays.running().remove(&id);
        }
    }
}

/// Why a mission file cannot be replayed, as the client is told.
fn not_replayable(e: ArchiveError) -> ApiError {
    ApiError::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "unreadable_mission",
        e.to_string(),
    )
}

fn internal(e: impl std::fmt::Display) -> ApiError {
    ApiError::new(
        StatusCode::INTERNAL_SERVER_ERROR,
        "replay_error",
        e.to_string(),
    )
}

/// Why a replay cannot start where it was asked to.
enum NotStarted {
    Unreadable(ArchiveError),
    /// Nothing at or after the start offset: how long the mission is.
    PastTheEnd(Duration),
}

/// Why an offset is refused in a mission `span` long.
fn past_the_end(offset: Duration, span: Duration) -> String {
    format!(
        "is past the end of the mission: {:.3} s, where it spans {:.3} s",
        offset.as_secs_f64(),
        span.as_secs_f64()
    )
}

/// No replay `id` (a number, or the text given where one should be).
fn unknown(id: impl std::fmt::Display) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "unknown_replay",
        format!("no replay {id}; GET /replays lists the replays by id"),
    )
}

#[utoipa::path(
    get,
    path = "/replays",
    operation_id = "list_replays",
    tag = "replays",
    responses(
        (status = 200, description = "The replays running or finished", body = Vec<ReplayView>),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn list(State(app): State<AppState>) -> Json<Vec<ReplayView>> {
    Json(
        app.replays
            .running()
            .iter()
            .map(|(id, r)| view(*id, r))
            .collect(),
    )
}

#[utoipa::path(
    get,
    path = "/replays/{id}",
    operation_id = "replay",
    tag = "replays",
    params(("id" = u64, Path, description = "The replay's id")),
    responses(
        (status = 200, description = "The replay, running or finished", body = ReplayView),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No such replay (`unknown_replay`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn one(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<ReplayView>, ApiError> {
    let id = replay_id(&id)?;
    let all = app.replays.running();
    let entry = all.get(&id).ok_or_else(|| unknown(id))?;
    Ok(Json(view(id, entry)))
}

/// A replay's id from a path: text, so that one that is no number is refused in the
/// API's words.
fn replay_id(text: &str) -> Result<u64, ApiError> {
    text.parse::<u64>()
        .map_err(|_| unknown(super::error::quoted_in_part(text)))
}

#[utoipa::path(
    post,
    path = "/replays",
    operation_id = "start_replay",
    tag = "replays",
    request_body(content = StartBody),
    responses(
        (status = 201, description = "The replay, started: its robots appear as replay.{robot} (replay.r1)", body = ReplayView),
        (status = 400, description = "Not the expected JSON (`malformed_body`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no such mission (`unknown_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 413, description = "The body is over 4 KiB (`body_too_large`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "A value out of range (`value_out_of_range`; a `start_offset_s` past the mission's end too), or the file cannot be read (`unreadable_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 429, description = "16 replays are running (`too_many_replays`)", body = crate::api::openapi::ErrorBody),
    )
)]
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
            format!("must be above 0 and at most 1000, got {rate:?}"),
        ));
    }
    let start_offset = offset("start_offset_s", body.start_offset_s.unwrap_or(0.0))?;
    if let Some(robot) = &body.robot {
        if !proto::keys::is_valid_id(robot) {
            return Err(ApiError::out_of_range(
                "robot",
                format!("must be a robot id: {}", proto::keys::ID_RULE),
            ));
        }
    }
    let archive = app.archive.clone().ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_archive",
            "this station records no missions",
        )
    })?;
    let path = archive
        .path(&body.mission)
        .ok_or_else(|| super::missions::unknown(&body.mission))?;
    let control = Arc::new(ReplayControl::default());
    let id = app.replays.next_id.fetch_add(1, Ordering::Relaxed) + 1;
    let entry = Running {
        mission: body.mission.clone(),
        rate,
        control: control.clone(),
        whole_span: None,
    };
    let shown = view(id, &entry);
    // The slot is taken before the file is read: a burst of starts reads it at most
    // MAX_REPLAYS times, not once per request.
    {
        let mut all = app.replays.running();
        all.retain(|_, r| !r.control.is_stopped());
        if all.len() >= MAX_REPLAYS {
            return Err(ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "too_many_replays",
                format!("{MAX_REPLAYS} replays are running; stop one first"),
            ));
        }
        all.insert(id, entry);
    }
    // Given back if the file cannot be replayed, or the client goes away meanwhile.
    let slot = Slot {
        replays: app.replays.clone(),
        id: Some(id),
    };
    let robot = body.robot.clone();
    // A mission still being recorded has no end yet: it replays what it holds so far.
    // Opened, and read up to its start, off the async threads: the place is taken.
    let start_ns = start_offset.as_nanos() as u64;
    let opened = tokio::task::spawn_blocking(move || {
        let mut timeline = Seekable::open(&path, robot.as_deref(), MAX_READ_AHEAD)
            .map_err(NotStarted::Unreadable)?;
        timeline.seek(start_ns);
        if timeline.current().is_none() {
            return Err(match timeline.take_error() {
                Some(e) => NotStarted::Unreadable(e),
                None => NotStarted::PastTheEnd(timeline.known_span()),
            });
        }
        Ok(timeline)
    })
    .await
    .map_err(internal)?;
    let mut timeline = match opened {
        Ok(timeline) => timeline,
        // The place is given back with `slot`.
        Err(NotStarted::Unreadable(e)) => return Err(not_replayable(e)),
        Err(NotStarted::PastTheEnd(span)) => {
            return Err(ApiError::out_of_range(
                "start_offset_s",
                past_the_end(start_offset, span),
            ))
        }
    };
    if let (Seekable::Indexed(indexed), Some(running)) =
        (&timeline, app.replays.running().get_mut(&id))
    {
        running.whole_span = Some(indexed.span());
    }
    let options = ReplayOptions {
        rate,
        looped: body.looped,
        start_offset,
    };
    let fleet = app.fleet.clone();
    let playing = control.clone();
    let play = move || {
        run_in_the_background(id);
        let runtime = match tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
        {
            Ok(runtime) => runtime,
            Err(e) => {
                tracing::warn!("cannot run replay {id}: {e}");
                playing.stop();
                return;
            }
        };
        runtime.block_on(replay::play(&mut timeline, options, &playing, |m| {
            let id = proto::keys::replayed_robot_id(&m.robot_id);
            // Taken in now, as a robot's message would be; the robot is admitted to the
            // fleet (if there is room) under the same lock.
            let now = crate::archive::unix_ns();
            match &m.payload {
                Payload::State(state) => {
                    fleet.update_replayed_state(&id, state.clone(), now);
                }
                Payload::Event(event) => {
                    fleet.push_replayed_event(&id, event.clone(), now);
                }
            }
        }));
        if let Some(e) = timeline.take_error() {
            tracing::warn!("replay {id} ended early: {e}");
        }
        playing.stop();
    };
    std::thread::Builder::new()
        .name(format!("replay-{id}"))
        .spawn(play)
        .map_err(internal)?;
    slot.keep();
    control.mark_loaded();
    let shown = ReplayView {
        loading: control.is_loading(),
        ..shown
    };
    Ok((StatusCode::CREATED, Json(shown)))
}

#[utoipa::path(
    post,
    path = "/replays/{id}/{action}",
    operation_id = "replay_action",
    tag = "replays",
    params(
        ("id" = u64, Path, description = "The replay's id"),
        ("action" = inline(ReplayAction), Path, description = "pause, resume, stop, or seek (with a body)"),
    ),
    request_body(content = Option<SeekBody>, description = "For seek only"),
    responses(
        (status = 200, description = "The replay after the action", body = ReplayView),
        (status = 400, description = "seek without `{\"offset_s\"}` (`malformed_body`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No such replay (`unknown_replay`) or action (`not_found`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "offset_s out of range (`value_out_of_range`), or past the end of a complete mission", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn act(
    State(app): State<AppState>,
    Path((id, action)): Path<(String, String)>,
    body: Bytes,
) -> Result<Json<ReplayView>, ApiError> {
    let id = replay_id(&id)?;
    let all = app.replays.running();
    let entry = all.get(&id).ok_or_else(|| unknown(id))?;
    match action.as_str() {
        "pause" => entry.control.pause(),
        "resume" => entry.control.resume(),
        "stop" => entry.control.stop(),
        "seek" => {
            let seek: SeekBody = serde_json::from_slice(&body).map_err(|e| {
                ApiError::malformed(format!("expected {{\"offset_s\": seconds}}: {e}"))
            })?;
            let to = offset("offset_s", seek.offset_s)?;
            if let Some(span) = entry.whole_span.filter(|span| to > *span) {
                return Err(ApiError::out_of_range("offset_s", past_the_end(to, span)));
            }
            entry.control.seek(to);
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

/// Puts the calling replay thread at the lowest priority of the normal scheduler (nice
/// 19): live robots, the API and a stop come first. Sixteen replays at a high rate
/// take every core they are given, and at the same priority a stop's answer waited
/// behind them (p50 11–13 ms, against 4–5 ms with them at nice 19, in a demo with
/// sixteen replays of a 200-robot mission at rate 1000). Lowering one's own priority
/// needs no privilege; if it fails all the same, the replay plays at the normal one.
fn run_in_the_background(id: u64) {
    use thread_priority::{set_current_thread_priority, ThreadPriority};
    if let Err(e) = set_current_thread_priority(ThreadPriority::Min) {
        tracing::warn!("replay {id} plays at the normal priority: {e:?}");
    }
}
