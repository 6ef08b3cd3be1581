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

    pub fn out_of_range(field: &str, message: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "value_out_of_range",
            format!("{field}: {}", message.into()),
        )
    }

    pub fn unknown_robot(id: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "unknown_robot",
            format!("no robot {id:?} has been seen"),
        )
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
        response
    }
}
