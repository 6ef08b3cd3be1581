//! What the API answers while the station starts (the duplicate-id probe, the archive's
//! repair of truncated missions, joining Zenoh): `/health` 200, `/ready` 503 saying
//! what it is doing, everything else 503 `starting`.

use super::error::ApiError;
use super::ready::ReadyView;
use axum::http::StatusCode;
use axum::routing::get;
use axum::{Json, Router};
use std::sync::{Arc, Mutex};

/// What the starting station is doing now, in words.
pub type Phase = Arc<Mutex<String>>;

fn current(phase: &Phase) -> String {
    phase.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

pub fn router(phase: Phase) -> Router {
    let ready_phase = phase.clone();
    Router::new()
        .route("/api/v1/health", get(super::health))
        .route(
            "/api/v1/ready",
            get(move || async move {
                (
                    StatusCode::SERVICE_UNAVAILABLE,
                    Json(ReadyView {
                        status: "not_ready".to_owned(),
                        reasons: vec![format!(
                            "the station is starting: {}",
                            current(&ready_phase)
                        )],
                    }),
                )
            }),
        )
        .fallback(move || async move {
            ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "starting",
                format!(
                    "the station is starting ({}); try again shortly",
                    current(&phase)
                ),
            )
        })
}
