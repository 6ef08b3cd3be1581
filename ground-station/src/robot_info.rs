//! Asking a robot about itself (`NS/robots/{id}/info`, interfaces §3) for `GET
//! /robots/{id}/info`: one Zenoh query, answered from the robot's own key only, its
//! answer checked before anyone is shown it.

use proto::{keys, RobotInfo};
use std::time::Duration;
use tracing::warn;

/// Why a robot's info could not be had.
#[derive(Debug, thiserror::Error)]
pub enum InfoError {
    #[error("robot {0} did not answer within {1} ms (an agent from before 2026-12-25 has no info to give)")]
    NoAnswer(String, u128),
    #[error("robot {0} answered with info it cannot hold: {1}")]
    Malformed(String, String),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Robot `robot_id`'s answer, within `timeout`.
pub async fn ask(
    session: &zenoh::Session,
    ns: &str,
    robot_id: &str,
    timeout: Duration,
) -> Result<RobotInfo, InfoError> {
    let key = keys::robot_info(ns, robot_id);
    let replies = session
        .get(&key)
        .timeout(timeout)
        .await
        .map_err(|e| InfoError::Zenoh(e.to_string()))?;
    let mut malformed = None;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        // Only the robot's own key is the robot: the ACL lets no one else answer there.
        if sample.key_expr().as_str() != key {
            warn!(robot = %robot_id, "ignoring an info answer from another key");
            continue;
        }
        match proto::decode::<RobotInfo>(&sample.payload().to_bytes()) {
            Ok(info) if info.is_plausible() => return Ok(info),
            Ok(_) => {
                malformed = Some(format!(
                    "a number that is not finite, travel limits the wrong way round, or a version over {} bytes or with control characters",
                    proto::MAX_INFO_TEXT
                ));
            }
            Err(e) => malformed = Some(e.to_string()),
        }
    }
    Err(match malformed {
        Some(why) => InfoError::Malformed(robot_id.to_owned(), why),
        None => InfoError::NoAnswer(robot_id.to_owned(), timeout.as_millis()),
    })
}
