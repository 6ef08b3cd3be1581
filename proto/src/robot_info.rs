//! What a robot says about itself when asked (`NS/robots/{id}/info`, a queryable): the
//! agent's version and settings and the robot's description, as MAVLink's
//! `AUTOPILOT_VERSION` and parameters, or a ROS 2 node's, tell an operator what runs on
//! the vehicle without logging into it.

use alloc::string::String;
use serde::{Deserialize, Serialize};

use crate::BackendKind;

/// The longest `agent_version` a station takes from a robot.
pub const MAX_INFO_TEXT: usize = 64;

/// A robot's answer to an info query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotInfo {
    /// The `robot-agent` program's version (its Cargo package version).
    pub agent_version: String,
    /// The protocol version the agent speaks ([`crate::PROTOCOL_VERSION`]).
    pub protocol_version: u16,
    pub backend: BackendKind,
    /// The friction of the simulated ground; `None` on a motor board, which drives on
    /// whatever ground it is on.
    pub simulated_surface: Option<SurfaceFriction>,
    /// The control loop's period, in seconds.
    pub control_period_s: f64,
    /// States a second the agent publishes.
    pub telemetry_hz: f64,
    /// How long without its commanding station's heartbeat before the motor stops, in
    /// seconds.
    pub failsafe_timeout_s: f64,
    /// The back-slip, as a share of the distance rolled, above which the controller
    /// eases the drive.
    pub backslip_limit: f64,
    /// The fence along the track, metres from the position's zero.
    pub travel_limits: Option<TravelLimits>,
    /// The robot's description (robot.toml) the controller models it by.
    pub robot: RobotDescription,
}

/// The numbers of robot.toml a controller models its robot by (paper, Table 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotDescription {
    /// m: each eccentric mass.
    pub eccentric_mass_kg: f64,
    /// e: its eccentricity.
    pub eccentricity_m: f64,
    /// M: the inner frame the masses shake.
    pub oscillating_mass_kg: f64,
    pub chassis_mass_kg: f64,
    /// k: the springs between frame and chassis.
    pub spring_stiffness_n_m: f64,
    /// ζ.
    pub damping_ratio: f64,
    /// The motor's speed limit, in revolutions a second.
    pub motor_max_speed_hz: f64,
    pub motor_max_power_w: f64,
}

/// A fence along the track, metres from the position's zero (the start, or the last
/// zeroing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TravelLimits {
    pub min_m: f64,
    pub max_m: f64,
}

/// Friction between wheels and ground (robot.toml's `[surface]`, or its preset).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SurfaceFriction {
    /// μs: holds a locked wheel up to μs·N.
    pub mu_static: f64,
    /// μk: a sliding wheel is braked by μk·N.
    pub mu_kinetic: f64,
    /// μr: a rolling wheel is braked by μr·N.
    pub mu_rolling: f64,
}

impl RobotInfo {
    /// Every number finite and every text within [`MAX_INFO_TEXT`] and printable: a
    /// station shows what passes, and says a robot's answer is malformed otherwise.
    pub fn is_plausible(&self) -> bool {
        let r = &self.robot;
        let friction = self
            .simulated_surface
            .map_or([0.0; 3], |s| [s.mu_static, s.mu_kinetic, s.mu_rolling]);
        let numbers = [
            self.control_period_s,
            self.telemetry_hz,
            self.failsafe_timeout_s,
            self.backslip_limit,
            r.eccentric_mass_kg,
            r.eccentricity_m,
            r.oscillating_mass_kg,
            r.chassis_mass_kg,
            r.spring_stiffness_n_m,
            r.damping_ratio,
            r.motor_max_speed_hz,
            r.motor_max_power_w,
        ];
        let limits_ok = self
            .travel_limits
            .is_none_or(|l| l.min_m.is_finite() && l.max_m.is_finite() && l.min_m < l.max_m);
        let version = &self.agent_version;
        version.len() <= MAX_INFO_TEXT
            && !version.chars().any(char::is_control)
            && numbers.iter().chain(&friction).all(|n| n.is_finite())
            && limits_ok
    }
}
