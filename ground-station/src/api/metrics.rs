//! `GET /metrics` (interfaces §4): the station's Prometheus exposition; any token.

use super::error::ApiError;
use super::AppState;
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};

#[utoipa::path(
    get,
    path = "/metrics",
    operation_id = "metrics",
    tag = "station",
    responses(
        (status = 200, description = "OpenMetrics text (Prometheus scrapes it)", content_type = "application/openmetrics-text; version=1.0.0; charset=utf-8", body = String),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn scrape(State(app): State<AppState>) -> Result<Response, ApiError> {
    let network = app.link.network().await;
    let text = app
        .metrics
        .encode((network.routers.len(), network.peers.len()))
        .map_err(|e| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "metrics_error",
                format!("cannot encode the metrics: {e}"),
            )
        })?;
    Ok(([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response())
}
