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

/// Robots waiting to be asked; one that comes online past this is not asked until it
/// comes online again (its states are archived all the same).
const WAITING: usize = 4096;
/// Questions out at once: a fleet of a thousand coming online is asked 32 at a time.
const ASKING: usize = 32;
/// A robot that did not answer is asked again after these (its answer may have been
/// lost on a link coming up; an agent from before the info never answers).
const ASK_AGAIN_AFTER: [Duration; 2] = [Duration::from_secs(5), Duration::from_secs(30)];

/// A robot to ask, and how many times it was asked before.
type Asking = (String, usize);

/// Asks each robot that comes online about itself, for `/metrics`, Foxglove's
/// parameters and the archive (each mission file then says which robots made it, as
/// PX4's logs start with the vehicle's parameters).
/// The presence callback hands robots over without waiting; one task asks them.
#[derive(Debug, Clone)]
pub struct InfoCollector {
    tx: tokio::sync::mpsc::Sender<Asking>,
}

impl InfoCollector {
    /// Starts the asking task on the current runtime; the answers go to `ingest`. It
    /// ends when every [`InfoCollector`] is dropped.
    pub fn start(
        session: zenoh::Session,
        namespace: &str,
        timeout: Duration,
        ingest: crate::ingest::IngestSender,
    ) -> InfoCollector {
        let (tx, rx) = tokio::sync::mpsc::channel(WAITING);
        let asker = Asker {
            session,
            namespace: namespace.to_owned(),
            timeout,
            ingest,
            // Weak: the task ends once every collector is gone, retries or not.
            again: tx.downgrade(),
        };
        tokio::spawn(asker.ask_each(rx));
        InfoCollector { tx }
    }

    /// Offers a robot that has come online; never waits.
    pub fn offer(&self, robot_id: &str) {
        if self.tx.try_send((robot_id.to_owned(), 0)).is_err() {
            tracing::debug!(robot = %robot_id, "too many robots wait to be asked about themselves: this one is not");
        }
    }
}

#[derive(Clone)]
struct Asker {
    session: zenoh::Session,
    namespace: String,
    timeout: Duration,
    ingest: crate::ingest::IngestSender,
    again: tokio::sync::mpsc::WeakSender<Asking>,
}

impl Asker {
    async fn ask_each(self, mut robots: tokio::sync::mpsc::Receiver<Asking>) {
        let asking = std::sync::Arc::new(tokio::sync::Semaphore::new(ASKING));
        while let Some(robot) = robots.recv().await {
            let Ok(permit) = asking.clone().acquire_owned().await else {
                return;
            };
            let asker = self.clone();
            tokio::spawn(async move {
                let _asking = permit;
                asker.ask_one(robot).await;
            });
        }
    }

    async fn ask_one(&self, (robot, asked_before): Asking) {
        match ask(&self.session, &self.namespace, &robot, self.timeout).await {
            Ok(info) => self.ingest.offer(crate::ingest::Inbound::Info {
                robot: robot.as_str().into(),
                received_ns: crate::archive::unix_ns(),
                info: Box::new(info),
            }),
            Err(e @ InfoError::NoAnswer(..)) => {
                tracing::debug!("{e}");
                self.ask_again_later(robot, asked_before);
            }
            Err(e) => warn!("{e}"),
        }
    }

    /// Offers `robot` again after its wait, if it has one left; the wait holds no place
    /// among those asking.
    fn ask_again_later(&self, robot: String, asked_before: usize) {
        let Some(&wait) = ASK_AGAIN_AFTER.get(asked_before) else {
            return;
        };
        let again = self.again.clone();
        tokio::spawn(async move {
            tokio::time::sleep(wait).await;
            if let Some(again) = again.upgrade() {
                let _ = again.try_send((robot, asked_before + 1));
            }
        });
    }
}

/// A robot's answer as a test might get it: Table 1's robot A on a motor board.
#[cfg(test)]
pub(crate) fn example() -> RobotInfo {
    RobotInfo {
        agent_version: "0.1.0".into(),
        protocol_version: 1,
        backend: proto::BackendKind::Serial,
        simulated_surface: None,
        control_period_s: 0.01,
        telemetry_hz: 50.0,
        failsafe_timeout_s: 0.5,
        backslip_limit: 0.02,
        travel_limits: None,
        robot: proto::RobotDescription {
            eccentric_mass_kg: 0.12,
            eccentricity_m: 0.0125,
            oscillating_mass_kg: 1.0,
            chassis_mass_kg: 1.5,
            spring_stiffness_n_m: 7195.0,
            damping_ratio: 0.1,
            motor_max_speed_hz: 60.0,
            motor_max_power_w: 40.0,
        },
    }
}
