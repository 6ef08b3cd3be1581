//! `/missions`: the archive over REST.

use super::error::ApiError;
use super::AppState;
use crate::archive::{Archive, MissionSummary};
use axum::body::{Body, Bytes};
use axum::extract::rejection::BytesRejection;
use axum::extract::{MatchedPath, Path, State};
use axum::http::{header, Method, StatusCode};
use axum::response::Response;
use axum::Json;
use std::sync::Arc;

fn archive(app: &AppState) -> Result<&Arc<Archive>, ApiError> {
    app.archive.as_ref().ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_archive",
            "this station records no missions",
        )
    })
}

/// The 404 of a name that is no mission, quoted in part (names come from outside).
pub(crate) fn unknown(name: &str) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "unknown_mission",
        format!("no mission {}", super::error::quoted_in_part(name)),
    )
}

fn failed(e: impl std::fmt::Display) -> ApiError {
    ApiError::new(
        StatusCode::INTERNAL_SERVER_ERROR,
        "archive_error",
        e.to_string(),
    )
}

#[utoipa::path(
    get,
    path = "/missions",
    operation_id = "list_missions",
    tag = "missions",
    responses(
        (status = 200, description = "Every mission, newest first", body = Vec<MissionSummary>),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "This station records no missions (`no_archive`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn list(State(app): State<AppState>) -> Result<Json<Vec<MissionSummary>>, ApiError> {
    let archive = archive(&app)?.clone();
    let list = tokio::task::spawn_blocking(move || archive.list())
        .await
        .map_err(failed)?;
    Ok(Json(list))
}

/// What `POST /missions` may take: nothing, `{}`, or a label for the new mission.
#[derive(Debug, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"label": "gravel-run-3"}))]
pub(crate) struct StartBody {
    /// What to call the mission: 1 to 64 ASCII letters, digits, `-` and `_`. Its file
    /// names carry it (`mission-20261215T101500Z-042-gravel-run-3.mcap`), every file
    /// of a split mission alike.
    label: Option<String>,
}

/// The label a `POST /missions` body asks for, if any: an empty or blank body, and
/// `null`, are none.
fn label_asked(
    body: Result<Bytes, BytesRejection>,
) -> Result<Option<crate::archive::MissionLabel>, ApiError> {
    let body = body.map_err(super::robots::body_error)?;
    let text = body.trim_ascii();
    let asked: Option<StartBody> = if text.is_empty() {
        None
    } else {
        serde_json::from_slice(text).map_err(|e| {
            ApiError::malformed(format!(
                "expected nothing, {{}} or {{\"label\": text}}: {e}"
            ))
        })?
    };
    asked
        .and_then(|asked| asked.label)
        .map(|label| {
            crate::archive::MissionLabel::parse(&label)
                .map_err(|e| ApiError::out_of_range("label", e.to_string()))
        })
        .transpose()
}

/// Closes the current mission (if any) and starts a new file.
#[utoipa::path(
    post,
    path = "/missions",
    operation_id = "start_mission",
    tag = "missions",
    request_body(content = Option<StartBody>, description = "Optional: a label for the new mission"),
    responses(
        (status = 400, description = "Not nothing, `{}` or `{\"label\"}` (`malformed_body`)", body = crate::api::openapi::ErrorBody),
        (status = 201, description = "The new mission, recording", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "This station records no missions (`no_archive`)", body = crate::api::openapi::ErrorBody),
        (status = 413, description = "The body is over 4 KiB (`body_too_large`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "A label that is empty, over 64 characters, or holds other than ASCII letters, digits, `-` and `_` (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
        (status = 429, description = "Over 1 mission started a second, 10 at once, for the station (`rate_limited`)", body = crate::api::openapi::ErrorBody, headers(("Retry-After" = u32, description = "Seconds until a mission may be started again"))),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn start(
    State(app): State<AppState>,
    body: Result<Bytes, BytesRejection>,
) -> Result<(StatusCode, Json<MissionSummary>), ApiError> {
    let label = label_asked(body)?;
    let archive = archive(&app)?.clone();
    app.archive_limits.mission_starts.take()?;
    let summary = tokio::task::spawn_blocking(move || {
        let name = archive.start_mission(label).map_err(failed)?;
        archive
            .summary(&name)
            .ok_or_else(|| failed("the new mission vanished"))
    })
    .await
    .map_err(failed)??;
    Ok((StatusCode::CREATED, Json(summary)))
}

#[utoipa::path(
    post,
    path = "/missions/current/stop",
    operation_id = "stop_mission",
    tag = "missions",
    responses(
        (status = 400, description = "A body, which this route takes none of (`malformed_body`; an empty body or `{}` is none)", body = crate::api::openapi::ErrorBody),
        (status = 200, description = "The mission just closed (a fully indexed file)", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no mission is being recorded (`no_current_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn stop(
    State(app): State<AppState>,
    (method, route): (Method, MatchedPath),
    body: Result<Bytes, BytesRejection>,
) -> Result<Json<MissionSummary>, ApiError> {
    super::unasked::no_body(&method, &route, body)?;
    let archive = archive(&app)?.clone();
    let summary = tokio::task::spawn_blocking(move || {
        let name = archive.stop_mission()?;
        Ok::<_, crate::archive::ArchiveError>(name.and_then(|n| archive.summary(&n)))
    })
    .await
    .map_err(failed)?
    .map_err(failed)?;
    summary.map(Json).ok_or_else(no_current_mission)
}

fn no_current_mission() -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "no_current_mission",
        "no mission is being recorded",
    )
}

/// The mission being recorded: what `POST /missions/current/stop` would close and
/// `POST /missions/current/markers` marks.
#[utoipa::path(
    get,
    path = "/missions/current",
    operation_id = "current_mission",
    tag = "missions",
    responses(
        (status = 200, description = "The mission being recorded (`\"recording\": true`)", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no mission is being recorded (`no_current_mission`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn current(State(app): State<AppState>) -> Result<Json<MissionSummary>, ApiError> {
    let archive = archive(&app)?.clone();
    let found = tokio::task::spawn_blocking(move || {
        archive
            .current_name()
            .and_then(|name| archive.summary(&name))
    })
    .await
    .map_err(failed)?;
    found.map(Json).ok_or_else(no_current_mission)
}

#[utoipa::path(
    get,
    path = "/missions/{name}",
    operation_id = "mission_summary",
    tag = "missions",
    params(("name" = String, Path, description = "The mission file's name", example = "mission-20261215T101500Z-042.mcap")),
    responses(
        (status = 200, description = "The mission's summary", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no such mission (`unknown_mission`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn summary(
    State(app): State<AppState>,
    Path(name): Path<String>,
) -> Result<Json<MissionSummary>, ApiError> {
    let archive = archive(&app)?.clone();
    let found = {
        let name = name.clone();
        tokio::task::spawn_blocking(move || archive.summary(&name))
            .await
            .map_err(failed)?
    };
    found.map(Json).ok_or_else(|| unknown(&name))
}

/// Streams the file: four parallel downloads of a 1 GB mission must not hold 4 GB.
#[utoipa::path(
    get,
    path = "/missions/{name}/mcap",
    operation_id = "download_mission",
    tag = "missions",
    params(("name" = String, Path, description = "The mission file's name", example = "mission-20261215T101500Z-042.mcap")),
    responses(
        (status = 200, description = "The MCAP file (`Accept-Ranges: bytes`)", content_type = "application/octet-stream"),
        (status = 206, description = "The part a `Range: bytes=FIRST-LAST` (or `FIRST-`, `-SUFFIX`) header asked for, with `Content-Range`: a download resumed (`curl -C -`)", content_type = "application/octet-stream"),
        (status = 416, description = "The range begins past the file's end (`range_not_satisfiable`, `Content-Range: bytes */LENGTH`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no such mission (`unknown_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn download(
    State(app): State<AppState>,
    Path(name): Path<String>,
    headers: axum::http::HeaderMap,
) -> Result<Response, ApiError> {
    use super::byte_range::{wanted, Wanted};
    use axum::response::IntoResponse;
    use tokio::io::{AsyncReadExt, AsyncSeekExt};
    let path = archive(&app)?.path(&name).ok_or_else(|| unknown(&name))?;
    let mut file = tokio::fs::File::open(&path).await.map_err(failed)?;
    // A mission being recorded grows: this answer is of the file as long as it is now.
    let length = file.metadata().await.map_err(failed)?.len();
    let range = headers.get(header::RANGE).and_then(|v| v.to_str().ok());
    let (status, first, last) = match wanted(range, length) {
        Wanted::Whole => (StatusCode::OK, 0, length.checked_sub(1)),
        Wanted::Part { first, last } => (StatusCode::PARTIAL_CONTENT, first, Some(last)),
        Wanted::Unsatisfiable => {
            let mut refused = ApiError::new(
                StatusCode::RANGE_NOT_SATISFIABLE,
                "range_not_satisfiable",
                format!(
                    "the mission is {length} bytes; {} asks for none of them",
                    range.unwrap_or_default()
                ),
            )
            .into_response();
            if let Ok(value) = header::HeaderValue::from_str(&format!("bytes */{length}")) {
                refused.headers_mut().insert(header::CONTENT_RANGE, value);
            }
            return Ok(refused);
        }
    };
    let sent = last.map_or(0, |last| last - first + 1);
    file.seek(std::io::SeekFrom::Start(first))
        .await
        .map_err(failed)?;
    let part = file.take(sent);
    let body = Body::from_stream(tokio_util::io::ReaderStream::with_capacity(part, 64 * 1024));
    let mut answer = Response::builder()
        .status(status)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .header(header::CONTENT_LENGTH, sent)
        .header(header::ACCEPT_RANGES, "bytes")
        .header(
            header::CONTENT_DISPOSITION,
            format!("attachment; filename=\"{name}\""),
        );
    if let (StatusCode::PARTIAL_CONTENT, Some(last)) = (status, last) {
        answer = answer.header(
            header::CONTENT_RANGE,
            format!("bytes {first}-{last}/{length}"),
        );
    }
    answer.body(body).map_err(failed)
}

/// Longest marker label (bytes).
pub const MAX_MARKER_LABEL: usize = 256;

/// What `POST /missions/current/markers` takes.
#[derive(Debug, serde::Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"label": "entering the gravel"}))]
pub(crate) struct MarkerBody {
    /// 1 to 256 bytes of text, no control characters.
    label: String,
}

/// A marker as written.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
#[schema(example = json!({"mission": "mission-20261215T101500Z-042.mcap", "label": "entering the gravel", "time": "2026-12-15T10:17:03.120Z", "time_ns": 1_797_070_623_120_000_000_u64}))]
pub struct MarkerView {
    pub mission: String,
    pub label: String,
    /// When the station took it (RFC 3339, and ns since the Unix epoch).
    pub time: String,
    pub time_ns: u64,
}

/// Marks a moment of the mission being recorded.
#[utoipa::path(
    post,
    path = "/missions/current/markers",
    operation_id = "mark_mission",
    tag = "missions",
    request_body(content = MarkerBody),
    responses(
        (status = 201, description = "The marker, written into the mission file (`/markers`, `foxglove.Log`)", body = MarkerView),
        (status = 400, description = "Not `{\"label\"}` (`malformed_body`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not mark (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no mission is being recorded (`no_current_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 413, description = "The body is over 4 KiB (`body_too_large`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "An empty, too long or control-character label (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
        (status = 429, description = "Over 10 markers a second, 50 at once, for the station (`rate_limited`)", body = crate::api::openapi::ErrorBody, headers(("Retry-After" = u32, description = "Seconds until a marker may be posted again"))),
        (status = 503, description = "The mission's file cannot be written now, a full disk say (`archive_stalled`; `/ready` says why)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn mark(
    State(app): State<AppState>,
    body: axum::body::Bytes,
) -> Result<(StatusCode, Json<MarkerView>), ApiError> {
    let body: MarkerBody = serde_json::from_slice(&body)
        .map_err(|e| ApiError::malformed(format!("expected {{\"label\": text}}: {e}")))?;
    let label = body.label;
    if label.trim().is_empty() || label.len() > MAX_MARKER_LABEL {
        return Err(ApiError::out_of_range(
            "label",
            format!(
                "must be 1 to {MAX_MARKER_LABEL} bytes of text, got {}",
                label.len()
            ),
        ));
    }
    if label.chars().any(char::is_control) {
        return Err(ApiError::out_of_range(
            "label",
            "must not hold control characters",
        ));
    }
    let archive = archive(&app)?.clone();
    app.archive_limits.markers.take()?;
    if let Some(reason) = archive.stalled() {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "archive_stalled",
            format!(
                "the mission's file cannot be written now ({reason}): the marker would be lost"
            ),
        ));
    }
    let written = {
        let label = label.clone();
        // A split may follow the write: never on the async threads.
        tokio::task::spawn_blocking(move || archive.mark(&label))
            .await
            .map_err(failed)?
    };
    let (mission, time_ns) = written.ok_or_else(no_current_mission)?;
    Ok((
        StatusCode::CREATED,
        Json(MarkerView {
            mission,
            label,
            time: crate::archive::rfc3339(time_ns),
            time_ns,
        }),
    ))
}
