//! The one error type of the REST API: `{"error":{"code","message"}}` with the status
//! the contract gives.

use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

/// The code of a command refused by the rate limits (HTTP 429, with `Retry-After`).
pub const RATE_LIMITED: &str = "rate_limited";

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }

    pub fn unauthorized(message: impl Into<String>) -> Self {
        Self::new(StatusCode::UNAUTHORIZED, "unauthorized", message)
    }

    pub fn forbidden_origin(origin: &str) -> Self {
        Self::new(
            StatusCode::FORBIDDEN,
            "forbidden_origin",
            format!(
                "WebSockets from web pages at {origin:?} are not allowed (the station's own origin and --allow-origin are)"
            ),
        )
    }

    pub fn viewer_only() -> Self {
        Self::new(
            StatusCode::FORBIDDEN,
            "viewer_token",
            "this token may watch the fleet but not command it",
        )
    }

    pub fn malformed(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "malformed_body", message)
    }

    /// A query string naming a parameter the route does not take, or one twice.
    pub fn malformed_query(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "malformed_query", message)
    }

    /// A body over [`super::BODY_LIMIT_BYTES`], whichever route it came to.
    pub fn body_too_large() -> Self {
        Self::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "body_too_large",
            format!(
                "the request body is over {} KiB",
                super::BODY_LIMIT_BYTES / 1024
            ),
        )
    }

    pub fn out_of_range(field: &str, message: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "value_out_of_range",
            format!("{field}: {}", message.into()),
        )
    }

    /// No robot `id` is known. An id that no robot can have says so, and is quoted
    /// only in part: a path can carry kilobytes of it.
    pub fn unknown_robot(id: &str) -> Self {
        let message = if proto::keys::is_valid_view_id(id) {
            format!("no robot {id:?} has been seen")
        } else {
            format!(
                "{} is not a robot id: {}",
                quoted_in_part(id),
                proto::keys::ID_RULE
            )
        };
        Self::new(StatusCode::NOT_FOUND, "unknown_robot", message)
    }

    pub fn robot_offline(id: &str) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "robot_offline",
            format!("robot {id:?} is offline"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({ "error": { "code": self.code, "message": self.message } });
        let mut response = (self.status, Json(body)).into_response();
        if self.status == StatusCode::UNAUTHORIZED {
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                header::HeaderValue::from_static("Bearer"),
            );
        }
        if self.code == RATE_LIMITED {
            // Whole seconds are all the header takes; a command's room comes back
            // within one at the slowest rate (20 a second a connection).
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
        }
        response
    }
}

/// Longest request target accepted, and most header bytes and headers: beyond them the
/// answer is 414 or 431 in this format (hyper's own limits are set higher, so they are
/// not what a client meets first).
pub const MAX_URI_BYTES: usize = 8 * 1024;
pub const MAX_HEADER_BYTES: usize = 16 * 1024;
pub const MAX_HEADERS: usize = 100;

/// Refuses oversized request targets and headers before any routing.
pub async fn enforce_request_limits(
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let uri_len = request.uri().to_string().len();
    if uri_len > MAX_URI_BYTES {
        return ApiError::new(
            StatusCode::URI_TOO_LONG,
            "uri_too_long",
            format!("the request target is {uri_len} bytes; at most {MAX_URI_BYTES}"),
        )
        .into_response();
    }
    let headers = request.headers();
    let header_bytes: usize = headers
        .iter()
        .map(|(name, value)| name.as_str().len() + value.len() + 4)
        .sum();
    if headers.len() > MAX_HEADERS || header_bytes > MAX_HEADER_BYTES {
        return ApiError::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "headers_too_large",
            format!(
                "{} headers of {header_bytes} bytes; at most {MAX_HEADERS} headers of {MAX_HEADER_BYTES} bytes",
                headers.len()
            ),
        )
        .into_response();
    }
    next.run(request).await
}

/// Every error answer in `{"error":{"code","message"}}`, also those axum makes itself
/// (405, a path that does not decode, a refused WebSocket upgrade): their text becomes
/// the message.
pub async fn json_errors(response: Response) -> Response {
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    // The body limit's refusal, from whichever extractor met it, as the API document
    // and a command's answer give it.
    if status == StatusCode::PAYLOAD_TOO_LARGE {
        return ApiError::body_too_large().into_response();
    }
    let (parts, body) = response.into_parts();
    let text = axum::body::to_bytes(body, 2048)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_owned())
        .unwrap_or_default();
    let reason = status.canonical_reason().unwrap_or("error");
    let message = if text.is_empty() {
        reason.to_owned()
    } else {
        text
    };
    let code = match status {
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed".to_owned(),
        StatusCode::BAD_REQUEST => "bad_request".to_owned(),
        _ => reason.to_ascii_lowercase().replace([' ', '-'], "_"),
    };
    let body = serde_json::json!({ "error": { "code": code, "message": message } });
    let mut json = (status, Json(body)).into_response();
    // Keep what the status needs to mean something (Allow on 405, and the like).
    for name in [
        header::ALLOW,
        header::WWW_AUTHENTICATE,
        header::SEC_WEBSOCKET_VERSION,
    ] {
        if let Some(value) = parts.headers.get(&name) {
            json.headers_mut().insert(name, value.clone());
        }
    }
    json
}

/// The query string of `uri` as parameter → value, each of `known` at most once: an
/// unknown parameter (`?robot=r1`) or one given twice would otherwise be dropped without
/// a word, and give the whole fleet, or the other value. `takes` names the route.
pub(crate) fn query_params(
    uri: &axum::http::Uri,
    known: &[&str],
    takes: &str,
) -> Result<std::collections::HashMap<String, String>, ApiError> {
    let Ok(axum::extract::Query(pairs)) =
        axum::extract::Query::<Vec<(String, String)>>::try_from_uri(uri)
    else {
        return Err(ApiError::malformed_query("the query string is not valid"));
    };
    let mut params = std::collections::HashMap::new();
    for (key, value) in pairs {
        if !known.contains(&key.as_str()) {
            return Err(ApiError::malformed_query(format!(
                "unknown query parameter {}; {takes} takes {}",
                quoted_in_part(&key),
                known.join(", ")
            )));
        }
        if params.insert(key.clone(), value).is_some() {
            return Err(ApiError::malformed_query(format!(
                "query parameter {key:?} is given twice"
            )));
        }
    }
    Ok(params)
}

/// `text` quoted, cut after [`proto::keys::MAX_ID_LEN`] characters.
pub(crate) fn quoted_in_part(text: &str) -> String {
    let mut chars = text.chars();
    let head: String = chars.by_ref().take(proto::keys::MAX_ID_LEN).collect();
    if chars.next().is_some() {
        format!("{head:?}…")
    } else {
        format!("{head:?}")
    }
}
