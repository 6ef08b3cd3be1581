//! The API's OpenAPI 3.1 document, served at `GET /api/v1/openapi.json` (no token). It
//! is not written by hand: `utoipa` builds it from each handler's `#[utoipa::path]` and
//! the types it answers with, and the router serves exactly the handlers the document
//! was made from (`router` in the module above).

use axum::http::header;
use axum::response::IntoResponse;
use serde::Serialize;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi, ToSchema};

/// What the document says of the API as a whole; the paths come from the router.
#[derive(Debug, OpenApi)]
#[openapi(
    info(
        title = "vibrobot ground station",
        description = "Telemetry and teleoperation of a fleet of vibration-driven robots. \
            Every route but /health, /ready and /openapi.json needs a bearer token; a viewer \
            token may only read and watch. Stops are never rate-limited.",
        license(name = "Apache-2.0", identifier = "Apache-2.0"),
    ),
    modifiers(&BearerScheme),
    security(("bearer" = [])),
    tags(
        (name = "station", description = "Liveness, readiness, the network, metrics"),
        (name = "robots", description = "The fleet and commands"),
        (name = "feeds", description = "Live WebSocket feeds (vibrobot and Foxglove)"),
        (name = "missions", description = "The mission archive (MCAP)"),
        (name = "replays", description = "Archived missions played into the live view"),
    )
)]
pub struct ApiDoc;

struct BearerScheme;

impl Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "The station token (full access) or the viewer token (GET and feeds \
                         only). WebSocket handshakes may instead send the subprotocol \
                         vibrobot.bearer.TOKEN or ?access_token=TOKEN.",
                    ))
                    .build(),
            ),
        );
    }
}

/// Every error: `{"error":{"code","message"}}`.
#[derive(Debug, Serialize, ToSchema)]
#[schema(example = json!({"error": {"code": "unknown_robot", "message": "no robot \"r9\" has been seen"}}))]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable, for programs: `unknown_robot`, `value_out_of_range`, `rate_limited`, ...
    pub code: String,
    /// For people; a 422's starts with the field.
    pub message: String,
}

/// Says on every operation of `openapi` that it is answered `status` (an
/// [`ErrorBody`]) for what `said` says: added to the operation's own `status` if it has
/// one. For refusals that layers make, whichever route they come to.
pub(crate) fn add_refusal(openapi: &mut utoipa::openapi::OpenApi, status: &str, said: &str) {
    use utoipa::openapi::{Content, Ref, RefOr, Response};
    for item in openapi.paths.paths.values_mut() {
        let operations = [
            &mut item.get,
            &mut item.put,
            &mut item.post,
            &mut item.delete,
            &mut item.patch,
        ];
        for operation in operations.into_iter().flatten() {
            let responses = &mut operation.responses.responses;
            match responses.get_mut(status) {
                Some(RefOr::T(response)) => {
                    response.description = format!("{}; or {said}", response.description);
                }
                Some(RefOr::Ref(_)) => {}
                None => {
                    let mut response = Response::new(format!("Refused: {said}"));
                    let error = Ref::from_schema_name("ErrorBody");
                    response
                        .content
                        .insert("application/json".to_owned(), Content::new(Some(error)));
                    responses.insert(status.to_owned(), RefOr::T(response));
                }
            }
        }
    }
}

/// The document, built once per process (it is the same for every station).
pub fn document_json() -> &'static str {
    static DOCUMENT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    DOCUMENT.get_or_init(|| {
        serde_json::to_string_pretty(&super::document()).unwrap_or_else(|e| {
            serde_json::json!({"error": {"code": "openapi", "message": e.to_string()}}).to_string()
        })
    })
}

#[utoipa::path(
    get,
    path = "/openapi.json",
    operation_id = "openapi",
    tag = "station",
    security(()),
    responses((status = 200, description = "This document (OpenAPI 3.1)", content_type = "application/json", body = Object))
)]
pub async fn document() -> impl IntoResponse {
    (
        [(header::CONTENT_TYPE, "application/json")],
        document_json(),
    )
}
