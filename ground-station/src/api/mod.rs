//! The REST and WebSocket API (interfaces §4), base `/api/v1`.

pub(crate) mod auth;
pub(crate) mod error;
mod metrics;
mod missions;
mod rate_limit;
mod ready;
mod replays;
pub(crate) mod robots;
pub(crate) mod ws;

pub use auth::{constant_time_eq, read_token, station_token, Access, TokenError};
pub use error::ApiError;
pub use rate_limit::{BucketConfig, RateLimiter, TokenBucket};
pub use replays::{Replays, MAX_OFFSET_S as MAX_REPLAY_OFFSET_S};
pub use robots::AckView;

use crate::archive::Archive;
use crate::fleet::Fleet;
use crate::link::StationLink;
use axum::extract::DefaultBodyLimit;
use axum::routing::{get, post};
use axum::{Json, Router};
use std::sync::Arc;

/// Largest request body accepted (commands are a few dozen bytes).
pub const BODY_LIMIT_BYTES: usize = 4096;

/// What every handler shares.
#[derive(Clone, Debug)]
pub struct AppState {
    pub fleet: Arc<Fleet>,
    pub link: Arc<StationLink>,
    pub token: Arc<str>,
    /// A second token that may only watch: GET routes and WebSocket feeds.
    pub viewer_token: Option<Arc<str>>,
    pub limiter: Arc<RateLimiter>,
    pub archive: Option<Arc<Archive>>,
    pub replays: Arc<Replays>,
    /// Browser origins allowed to open WebSockets besides the station's own.
    pub allowed_origins: Arc<[String]>,
    /// What the Foxglove clients share (channel ids, the session id).
    pub foxglove: Arc<crate::foxglove::Hub>,
    /// What `/ready` remembers between probes.
    pub readiness: Arc<ready::Readiness>,
    /// This station's Prometheus registry.
    pub metrics: Arc<crate::metrics::StationMetrics>,
}

async fn health() -> Json<serde_json::Value> {
    Json(serde_json::json!({ "status": "ok", "version": env!("CARGO_PKG_VERSION") }))
}

async fn network(
    axum::extract::State(app): axum::extract::State<AppState>,
) -> Json<crate::link::NetworkView> {
    Json(app.link.network().await)
}

async fn not_found() -> ApiError {
    ApiError::new(
        axum::http::StatusCode::NOT_FOUND,
        "not_found",
        "no such route",
    )
}

pub fn router(app: AppState) -> Router {
    let protected = Router::new()
        .route("/network", get(network))
        .route("/robots", get(robots::list))
        .route("/robots/{id}", get(robots::get))
        .route("/robots/{id}/events", get(robots::events))
        .route("/robots/{id}/command", post(robots::command))
        .route("/robots/{id}/stop", post(robots::stop))
        .route("/robots/{id}/ws", get(ws::robot))
        .route("/ws", get(ws::all))
        .route("/foxglove", get(crate::foxglove::upgrade))
        .route("/missions", get(missions::list).post(missions::start))
        .route("/missions/current/stop", post(missions::stop))
        .route("/missions/{name}", get(missions::summary))
        .route("/missions/{name}/mcap", get(missions::download))
        .route("/replays", get(replays::list).post(replays::start))
        .route("/replays/{id}/{action}", post(replays::act))
        .route_layer(axum::middleware::from_fn_with_state(
            app.clone(),
            auth::require_token,
        ));
    let api = Router::new()
        .route("/health", get(health))
        .route("/ready", get(ready::ready))
        .merge(protected);
    // Prometheus' own path, beside the API: a scrape_config needs only the host.
    let scrape = Router::new()
        .route("/metrics", get(metrics::scrape))
        .route_layer(axum::middleware::from_fn_with_state(
            app.clone(),
            auth::require_token,
        ));
    Router::new()
        .nest("/api/v1", api)
        .merge(scrape)
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(axum::middleware::map_response(error::json_errors))
        .layer(axum::middleware::from_fn(error::enforce_request_limits))
        .with_state(app)
}
