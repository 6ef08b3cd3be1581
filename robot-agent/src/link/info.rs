//! The robot's answer about itself (`NS/robots/{id}/info`, interfaces §3): its agent's
//! version, backend and settings and the robot's description, so that a station can say
//! what runs on each robot without anyone logging into it. The answer is made once, at
//! start: nothing in it changes while the agent runs.

use super::{zenoh_error, AgentOptions, LinkError};
use crate::control::Controller;
use proto::{keys, RobotDescription, RobotInfo, SurfaceFriction};
use robot_model::{MotorParams, RobotParams, SurfaceParams};
use tracing::debug;

/// What the agent is told about its robot, beyond what its controller knows: the
/// description it was configured from.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotAbout {
    pub robot: RobotDescription,
    /// The simulated ground, for a simulated robot.
    pub simulated_surface: Option<SurfaceFriction>,
}

impl RobotAbout {
    /// The robot.toml numbers `robot` and `motor` (and, simulated, `surface`) hold.
    pub fn of(robot: &RobotParams, motor: &MotorParams, surface: Option<&SurfaceParams>) -> Self {
        RobotAbout {
            robot: RobotDescription {
                eccentric_mass_kg: robot.eccentric_mass_kg,
                eccentricity_m: robot.eccentricity_m,
                oscillating_mass_kg: robot.oscillating_mass_kg,
                chassis_mass_kg: robot.chassis_mass_kg,
                spring_stiffness_n_m: robot.spring_stiffness_n_m,
                damping_ratio: robot.damping_ratio,
                motor_max_speed_hz: motor.max_speed_hz,
                motor_max_power_w: motor.max_power_w,
            },
            simulated_surface: surface.map(|s| SurfaceFriction {
                mu_static: s.mu_static,
                mu_kinetic: s.mu_kinetic,
                mu_rolling: s.mu_rolling,
            }),
        }
    }
}

/// The answer of the robot `options` and `controller` run, told `about`.
pub fn describe(about: &RobotAbout, controller: &Controller, options: &AgentOptions) -> RobotInfo {
    let period = options.control_period.as_secs_f64();
    let config = controller.config();
    RobotInfo {
        agent_version: env!("CARGO_PKG_VERSION").to_owned(),
        protocol_version: proto::PROTOCOL_VERSION,
        backend: controller.backend_kind(),
        simulated_surface: about.simulated_surface,
        control_period_s: period,
        // What the loop keeps: a state each control period at most.
        telemetry_hz: options.telemetry_hz.min(1.0 / period),
        failsafe_timeout_s: options.failsafe_timeout.as_secs_f64(),
        backslip_limit: config.backslip_limit,
        travel_limits: config.travel_limits.map(|l| proto::TravelLimits {
            min_m: l.min_m,
            max_m: l.max_m,
        }),
        robot: about.robot.clone(),
    }
}

/// Queries waiting for their answer; past this, the oldest is dropped (a station asks
/// once, when an operator looks).
const WAITING_QUERIES: usize = 8;

/// Declares robot `id`'s info queryable, answering `info` to every query on a task of its
/// own: Zenoh's callback only puts the query in a ring, never waiting.
pub async fn declare(
    session: &zenoh::Session,
    ns: &str,
    id: &str,
    info: &RobotInfo,
) -> Result<tokio::task::JoinHandle<()>, LinkError> {
    let answer = proto::encode(info).map_err(zenoh_error)?;
    let queryable = session
        .declare_queryable(keys::robot_info(ns, id))
        .with(zenoh::handlers::RingChannel::new(WAITING_QUERIES))
        .await
        .map_err(zenoh_error)?;
    // Its own key, whatever the query's: a station may ask `NS/robots/*/info`.
    let key = keys::robot_info(ns, id);
    let id = id.to_owned();
    Ok(tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            if let Err(e) = query.reply(&key, answer.clone()).await {
                debug!(robot = %id, "an info query went unanswered: {e}");
            }
        }
    }))
}
