//! `/missions`: the archive over REST.

use super::error::ApiError;
use super::AppState;
use crate::archive::{Archive, MissionSummary};
use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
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

fn unknown(name: &str) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "unknown_mission",
        format!("no mission {name:?}"),
    )
}

fn failed(e: String) -> ApiError {
    ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "archive_error", e)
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
        .map_err(|e| failed(e.to_string()))?;
    Ok(Json(list))
}

/// Closes the current mission (if any) and starts a new file.
#[utoipa::path(
    post,
    path = "/missions",
    operation_id = "start_mission",
    tag = "missions",
    responses(
        (status = 201, description = "The new mission, recording", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "This station records no missions (`no_archive`)", body = crate::api::openapi::ErrorBody),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn start(
    State(app): State<AppState>,
) -> Result<(StatusCode, Json<MissionSummary>), ApiError> {
    let archive = archive(&app)?.clone();
    let summary = tokio::task::spawn_blocking(move || {
        let name = archive.start_mission()?;
        archive
            .summary(&name)
            .ok_or_else(|| "the new mission vanished".to_owned())
    })
    .await
    .map_err(|e| failed(e.to_string()))?
    .map_err(failed)?;
    Ok((StatusCode::CREATED, Json(summary)))
}

#[utoipa::path(
    post,
    path = "/missions/current/stop",
    operation_id = "stop_mission",
    tag = "missions",
    responses(
        (status = 200, description = "The mission just closed (a fully indexed file)", body = MissionSummary),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A viewer token may not command (`viewer_token`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no mission is being recorded (`no_current_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn stop(State(app): State<AppState>) -> Result<Json<MissionSummary>, ApiError> {
    let archive = archive(&app)?.clone();
    let summary = tokio::task::spawn_blocking(move || {
        let name = archive.stop_mission()?;
        Ok::<_, String>(name.and_then(|n| archive.summary(&n)))
    })
    .await
    .map_err(|e| failed(e.to_string()))?
    .map_err(failed)?;
    summary.map(Json).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_current_mission",
            "no mission is being recorded",
        )
    })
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
            .map_err(|e| failed(e.to_string()))?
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
        (status = 200, description = "The MCAP file", content_type = "application/octet-stream"),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No archive (`no_archive`), or no such mission (`unknown_mission`)", body = crate::api::openapi::ErrorBody),
        (status = 500, description = "The archive failed (`archive_error`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn download(
    State(app): State<AppState>,
    Path(name): Path<String>,
) -> Result<Response, ApiError> {
    let path = archive(&app)?.path(&name).ok_or_else(|| unknown(&name))?;
    let file = tokio::fs::File::open(&path)
        .await
        .map_err(|e| failed(e.to_string()))?;
    let length = file
        .metadata()
        .await
        .map_err(|e| failed(e.to_string()))?
        .len();
    let body = Body::from_stream(tokio_util::io::ReaderStream::with_capacity(file, 64 * 1024));
    Response::builder()
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .header(header::CONTENT_LENGTH, length)
        .header(
            header::CONTENT_DISPOSITION,
            format!("attachment; filename=\"{name}\""),
        )
        .body(body)
        .map_err(|e| failed(e.to_string()))
}
