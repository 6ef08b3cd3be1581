//! What a route was not asked to take, it refuses: dropped without a word, a query
//! (`?limit=2`, `?robot=r1`) would read as a filter applied, and a body (`{"name":…}`
//! to a mission's start) as a wish granted. Routes that take a query check their own
//! (`error::query_params`); a stop is never refused for its query or its body.

use super::error::{quoted_in_part, ApiError};
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{MatchedPath, Request};
use axum::http::{Method, Uri};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Middleware for the routes that take no query parameter.
pub(crate) async fn refuse_query(request: Request, next: Next) -> Response {
    let route = request.extensions().get::<MatchedPath>();
    match refusal(request.method(), request.uri(), route) {
        Some(error) => error.into_response(),
        None => next.run(request).await,
    }
}

/// The 400 for a query on `method` `route` (the path matched, else the request's), if
/// `uri` has one.
pub(crate) fn refusal(method: &Method, uri: &Uri, route: Option<&MatchedPath>) -> Option<ApiError> {
    let query = uri.query().filter(|q| !q.is_empty())?;
    let first = query.split('&').next().unwrap_or(query);
    let name = first.split('=').next().unwrap_or(first);
    let route = route.map_or(uri.path(), MatchedPath::as_str);
    Some(ApiError::malformed_query(format!(
        "{method} {route} takes no query parameters, got {}",
        quoted_in_part(name)
    )))
}

/// Says in the OpenAPI document, on every operation of `openapi`, that a query
/// parameter is a 400 `malformed_query`: added to the operation's 400 if it has one.
pub(crate) fn document(openapi: &mut utoipa::openapi::OpenApi) {
    super::openapi::add_refusal(
        openapi,
        "400",
        "a query parameter, which this route takes none of (`malformed_query`)",
    );
}

/// Nothing, or the 400 for a body on `method` `route`, which takes none: an empty or
/// blank body, or `{}`, is none.
pub(crate) fn no_body(
    method: &Method,
    route: &MatchedPath,
    body: Result<Bytes, BytesRejection>,
) -> Result<(), ApiError> {
    let body = body.map_err(super::robots::body_error)?;
    let text = body.trim_ascii();
    let empty_object = || {
        serde_json::from_slice::<serde_json::Map<String, serde_json::Value>>(text)
            .is_ok_and(|object| object.is_empty())
    };
    if text.is_empty() || empty_object() {
        return Ok(());
    }
    Err(ApiError::malformed(format!(
        "{method} {} takes no body, got {} bytes",
        route.as_str(),
        body.len()
    )))
}
