//! `GET /robots/{id}/info`: what a robot says about itself, asked of it there and then
//! (its agent's version, backend and settings, and its robot.toml description).

use super::error::ApiError;
use super::AppState;
use crate::robot_info::InfoError;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::Json;
use proto::RobotInfo;

#[utoipa::path(
    get,
    path = "/robots/{id}/info",
    operation_id = "robot_info",
    tag = "robots",
    params(("id" = String, Path, description = "The robot's id", example = "r1")),
    responses(
        (status = 200, description = "What the robot answered about itself", body = RobotInfo),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`), or it is a replay, with no robot to ask (`replayed_robot`)", body = crate::api::openapi::ErrorBody),
        (status = 502, description = "The robot's answer could not be read or held a value no robot has (`bad_answer`), or the network failed (`link_error`)", body = crate::api::openapi::ErrorBody),
        (status = 503, description = "The robot is offline (`robot_offline`)", body = crate::api::openapi::ErrorBody),
        (status = 504, description = "The robot did not answer within the ack timeout (`no_answer`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn info(
    State(app): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<RobotInfo>, ApiError> {
    match app.fleet.online(&id) {
        None => return Err(ApiError::unknown_robot(&id)),
        Some(_) if id.starts_with(proto::keys::REPLAY_PREFIX) => {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "replayed_robot",
                format!("robot {id:?} is a replay of a mission: there is no robot to ask"),
            ))
        }
        Some(false) => return Err(ApiError::robot_offline(&id)),
        Some(true) => {}
    }
    app.link.robot_info(&id).await.map(Json).map_err(|e| {
        let (status, code) = match e {
            InfoError::NoAnswer(..) => (StatusCode::GATEWAY_TIMEOUT, "no_answer"),
            InfoError::Malformed(..) => (StatusCode::BAD_GATEWAY, "bad_answer"),
            InfoError::Zenoh(..) => (StatusCode::BAD_GATEWAY, "link_error"),
        };
        ApiError::new(status, code, e.to_string())
    })
}
