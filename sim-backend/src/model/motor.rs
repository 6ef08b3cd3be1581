//! The rotor drive: either an ideal speed source or a DC motor with its speed controller.

use robot_model::params::MotorParams;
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

    /// `torque` cut to what the power limit allows at `speed` (≥ 0): |τ|·ω ≤ P. Divides
    /// only when the limit binds, which it rarely does: the division would otherwise be
    /// the slowest instruction of every derivative evaluation.
    #[inline(always)]
    fn power_cut(&self, torque: f64, speed: f64) -> f64 {
        if torque.abs() * speed <= self.max_power {
            torque
        } else {
            (self.max_power / speed.max(1e-9)).copysign(torque)
        }
    }

    /// The torque the speed controller asks for, within the torque and power limits.
    #[inline(always)]
    pub fn torque_demand(&self, setpoint: f64, omega: f64) -> f64 {
        let wanted = (self.gain * (setpoint - omega)).clamp(-self.max_torque, self.max_torque);
        self.power_cut(wanted, omega.abs())
    }

    /// The torque reaching the shaft: the lagged drive torque, cut to the power limit at
    /// the present speed (the lag must not let the motor exceed its power).
    #[inline(always)]
    pub fn shaft_torque(&self, drive_torque: f64, omega: f64) -> f64 {
        self.power_cut(drive_torque, omega.abs())
    }

    /// Set-points beyond the motor's speed range are clamped to it.
    pub fn clamp_setpoint(&self, setpoint: f64) -> f64 {
        setpoint.clamp(0.0, self.max_speed_rad_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torque_is_cut_to_the_power_limit_and_kept_below_it() {
        let dc = DcDrive::new(&MotorParams::default(), 1e-5);
        for omega in [-200.0, -40.0, -1.0, 0.0, 1e-12, 0.5, 10.0, 60.0, 125.0] {
            for torque in [-1.0, -0.2, -0.05, 0.0, 0.01, 0.08, 0.3, 2.0] {
                let cut = dc.shaft_torque(torque, omega);
                let allowed = dc.max_power / f64::abs(omega).max(1e-9);
                if torque.abs() <= allowed {
                    assert_eq!(cut, torque, "τ {torque} at ω {omega}");
                } else {
                    assert!((cut - allowed.copysign(torque)).abs() <= 1e-12 * allowed);
                }
            }
        }
        // The controller's demand obeys both the torque and the power limit.
        let demand = dc.torque_demand(1000.0, 100.0);
        assert!((demand - dc.max_power / 100.0).abs() < 1e-12);
        assert_eq!(dc.torque_demand(1000.0, 1.0), dc.max_torque);
        assert_eq!(dc.torque_demand(-1000.0, 0.0), -dc.max_torque);
    }
}
