//! The REST and WebSocket API (interfaces §4), base `/api/v1`.

mod archive_limits;
pub(crate) mod auth;
mod byte_range;
pub(crate) mod closing;
pub(crate) mod error;
pub(crate) mod fleet_stop;
mod info;
mod metrics;
mod missions;
pub mod openapi;
mod rate_limit;
mod ready;
mod replays;
pub(crate) mod robots;
pub mod starting;
pub(crate) mod stops;
pub(crate) mod strict_json;
mod unasked;
pub(crate) mod ws;

pub use auth::{constant_time_eq, read_token, station_token, Access, TokenError};
pub use error::ApiError;
pub use rate_limit::{BucketConfig, RateLimiter, TokenBucket};
pub use replays::{Replays, MAX_OFFSET_S as MAX_REPLAY_OFFSET_S, MAX_READ_AHEAD, MAX_REPLAYS};
pub use robots::AckView;
pub use ws::{write_limit, WRITE_STALL};

use crate::archive::Archive;
use crate::fleet::Fleet;
use crate::link::StationLink;
use axum::extract::DefaultBodyLimit;
use axum::{Json, Router};
use std::sync::Arc;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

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
    /// The rounds of `POST /fleet/stop`.
    pub fleet_stops: Arc<fleet_stop::FleetStops>,
    /// How fast markers and mission starts are taken.
    pub archive_limits: Arc<archive_limits::ArchiveLimits>,
    /// The station's stop, as its WebSocket sessions see it.
    pub closing: Arc<closing::Closing>,
}

/// `GET /health`.
#[derive(Debug, serde::Serialize, utoipa::ToSchema)]
#[schema(example = json!({"status": "ok", "version": "0.1.0"}))]
pub struct Health {
    /// Always `ok`: the process answers.
    pub status: String,
    pub version: String,
}

#[utoipa::path(
    get,
    path = "/health",
    operation_id = "health",
    tag = "station",
    security(()),
    responses((status = 200, description = "Liveness: the process answers", body = Health))
)]
pub(crate) async fn health() -> Json<Health> {
    Json(Health {
        status: "ok".to_owned(),
        version: env!("CARGO_PKG_VERSION").to_owned(),
    })
}

#[utoipa::path(
    get,
    path = "/network",
    operation_id = "network",
    tag = "station",
    responses(
        (status = 200, description = "Where the station is on the Zenoh network", body = crate::link::NetworkView),
        (status = 401, description = "No or a wrong token", body = openapi::ErrorBody),
    )
)]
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

/// Every route, each with its documentation; `guard` puts the token check on those
/// that need it (the document leaves it out: the security scheme says it).
fn routes(
    guard: impl Fn(OpenApiRouter<AppState>) -> OpenApiRouter<AppState>,
) -> OpenApiRouter<AppState> {
    let takes_no_query = |mut routes: OpenApiRouter<AppState>| {
        unasked::document(routes.get_openapi_mut());
        routes.route_layer(axum::middleware::from_fn(unasked::refuse_query))
    };
    let protected = takes_no_query(
        OpenApiRouter::new()
            .routes(routes!(network))
            .routes(routes!(robots::summary))
            .routes(routes!(robots::get))
            .routes(routes!(robots::events))
            .routes(routes!(info::info))
            .routes(routes!(robots::zero))
            .routes(routes!(missions::list, missions::start))
            .routes(routes!(missions::stop))
            .routes(routes!(missions::current))
            .routes(routes!(missions::mark))
            .routes(routes!(missions::summary))
            .routes(routes!(missions::download))
            .routes(routes!(replays::list, replays::start))
            .routes(routes!(replays::one))
            .routes(routes!(replays::act)),
    )
    // Filters and feeds check their own query; stops never refuse for one, and the
    // command route refuses one for anything but a stop.
    .routes(routes!(robots::list))
    .routes(routes!(ws::robot))
    .routes(routes!(ws::all))
    .routes(routes!(crate::foxglove::upgrade))
    .routes(routes!(fleet_stop::stop_fleet))
    .routes(routes!(robots::stop))
    .routes(routes!(robots::command));
    let public = takes_no_query(
        OpenApiRouter::new()
            .routes(routes!(health))
            .routes(routes!(ready::ready))
            .routes(routes!(openapi::document)),
    );
    // Prometheus' own path, beside the API: a scrape_config needs only the host.
    let scrape = OpenApiRouter::new().routes(routes!(metrics::scrape));
    let mut every = OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .nest("/api/v1", public.merge(guard(protected)))
        .merge(guard(scrape));
    // `router` puts `error::enforce_request_limits` in front of every route.
    let document = every.get_openapi_mut();
    openapi::add_refusal(
        document,
        "414",
        &format!(
            "a request target over {} KiB (`uri_too_long`)",
            error::MAX_URI_BYTES / 1024
        ),
    );
    openapi::add_refusal(
        document,
        "431",
        &format!(
            "over {} headers, or over {} KiB of them (`headers_too_large`)",
            error::MAX_HEADERS,
            error::MAX_HEADER_BYTES / 1024
        ),
    );
    every
}

/// The OpenAPI 3.1 document of every route [`router`] serves.
pub fn document() -> utoipa::openapi::OpenApi {
    routes(|unguarded| unguarded).into_openapi()
}

pub fn router(app: AppState) -> Router {
    let guard_state = app.clone();
    let guard = move |routes: OpenApiRouter<AppState>| {
        routes.route_layer(axum::middleware::from_fn_with_state(
            guard_state.clone(),
            auth::require_token,
        ))
    };
    let (router, _) = routes(guard).split_for_parts();
    router
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(BODY_LIMIT_BYTES))
        .layer(axum::middleware::map_response(error::json_errors))
        .layer(axum::middleware::from_fn(error::enforce_request_limits))
        .with_state(app)
}
