//! The rotor drive: either an ideal speed source or a DC motor with its speed controller.

use crate::params::MotorParams;
use serde::{Deserialize, Serialize};

/// Which motor spins the eccentric masses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MotorKind {
    /// The rotor turns at exactly the set-point, whatever torque it takes (no limits):
    /// what `vibrosim response/tow/sweep` use to map the mechanics.
    Ideal,
    /// A DC motor under a proportional speed controller, with torque, power and speed
    /// limits and a torque lag, loaded by the eccentric masses' reaction torque.
    #[default]
    Dc,
}

/// The DC drive's constants, derived once from `MotorParams`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DcDrive {
    /// Rotor inertia about its axis including m·e².
    pub inertia: f64,
    pub gain: f64,
    pub max_torque: f64,
    pub max_power: f64,
    pub friction: f64,
    pub inv_time_constant: f64,
    pub max_speed_rad_s: f64,
}

impl DcDrive {
    pub fn new(motor: &MotorParams, eccentric_inertia: f64) -> Self {
        DcDrive {
            inertia: motor.rotor_inertia_kg_m2 + eccentric_inertia,
            gain: motor.speed_gain_nm_s_rad,
            max_torque: motor.max_torque_nm,
            max_power: motor.max_power_w,
            friction: motor.viscous_friction_nm_s_rad,
            inv_time_constant: 1.0 / motor.time_constant_s,
            max_speed_rad_s: motor.max_speed_hz * std::f64::consts::TAU,
        }
    }

    /// The largest torque the power limit allows at `omega`.
    #[inline(always)]
    pub fn power_limited_torque(&self, omega: f64) -> f64 {
        self.max_power / omega.abs().max(1e-9)
    }

    /// The torque the speed controller asks for, within the torque and power limits.
    #[inline(always)]
    pub fn torque_demand(&self, setpoint: f64, omega: f64, power_limited: f64) -> f64 {
        let limit = self.max_torque.min(power_limited);
        (self.gain * (setpoint - omega)).clamp(-limit, limit)
    }

    /// The torque reaching the shaft: the lagged drive torque, cut to the power limit at
    /// the present speed (the lag must not let the motor exceed its power).
    #[inline(always)]
    pub fn shaft_torque(&self, drive_torque: f64, power_limited: f64) -> f64 {
        drive_torque.clamp(-power_limited, power_limited)
    }

    /// Set-points beyond the motor's speed range are clamped to it.
    pub fn clamp_setpoint(&self, setpoint: f64) -> f64 {
        setpoint.clamp(0.0, self.max_speed_rad_s)
    }
}
