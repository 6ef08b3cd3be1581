//! Physical parameters of the robot, its motor and the ground, with their validation.
//! Defaults are the paper's prototype (section III).

use serde::{Deserialize, Serialize};

/// Standard gravity.
pub const GRAVITY_M_S2: f64 = 9.81;

/// The mechanism: eccentric masses, inner (oscillating) frame, springs and chassis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotParams {
    /// m: both eccentric masses together.
    pub eccentric_mass_kg: f64,
    /// e: their distance from the axes.
    pub eccentricity_m: f64,
    /// M: the inner frame including the eccentric masses.
    pub oscillating_mass_kg: f64,
    /// M_c: the outer frame including wheels and clutches.
    pub chassis_mass_kg: f64,
    /// J_w: Σ J_wheel / r², the wheels' rotational inertia as an equivalent translating mass.
    pub wheel_inertia_kg: f64,
    /// k: total spring stiffness between the frames.
    pub spring_stiffness_n_m: f64,
    /// ζ = c / (2 √(k M)).
    pub damping_ratio: f64,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            eccentric_mass_kg: 0.12,
            eccentricity_m: 0.0125,
            oscillating_mass_kg: 1.0,
            chassis_mass_kg: 1.5,
            wheel_inertia_kg: 0.1,
            spring_stiffness_n_m: 7195.0,
            damping_ratio: 0.1,
        }
    }
}

impl RobotParams {
    /// M_T = M + M_c.
    pub fn total_mass_kg(&self) -> f64 {
        self.oscillating_mass_kg + self.chassis_mass_kg
    }

    /// m·e, the unbalance: the excitation amplitude is F0 = m·e·ω².
    pub fn unbalance_kg_m(&self) -> f64 {
        self.eccentric_mass_kg * self.eccentricity_m
    }

    /// c = 2 ζ √(k M).
    pub fn damping_n_s_m(&self) -> f64 {
        2.0 * self.damping_ratio * (self.spring_stiffness_n_m * self.oscillating_mass_kg).sqrt()
    }

    /// ω_n = √(k/M): the resonance with the chassis held.
    pub fn natural_freq_rad_s(&self) -> f64 {
        (self.spring_stiffness_n_m / self.oscillating_mass_kg).sqrt()
    }

    /// f_n in Hz.
    pub fn natural_freq_hz(&self) -> f64 {
        self.natural_freq_rad_s() / std::f64::consts::TAU
    }

    /// The free-free mode when the chassis rolls freely:
    /// ω_n·√((M_T + J_w)/(M_c + J_w)).
    pub fn free_free_freq_hz(&self) -> f64 {
        let rolling_chassis = self.chassis_mass_kg + self.wheel_inertia_kg;
        self.natural_freq_hz()
            * ((self.total_mass_kg() + self.wheel_inertia_kg) / rolling_chassis).sqrt()
    }

    /// The spring stiffness that puts the held-chassis resonance at `freq_hz`.
    pub fn stiffness_for_natural_freq(&self, freq_hz: f64) -> f64 {
        self.oscillating_mass_kg * (std::f64::consts::TAU * freq_hz).powi(2)
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        // Ranges wide enough for any robot that shakes itself along, from a palm-sized
        // one to a heavy cart, and narrow enough that the simulation stays finite (a
        // chassis of 1e-300 kg made every figure NaN).
        within(
            "robot.eccentric_mass_kg",
            self.eccentric_mass_kg,
            1e-4,
            100.0,
        )?;
        within("robot.eccentricity_m", self.eccentricity_m, 1e-4, 1.0)?;
        within(
            "robot.oscillating_mass_kg",
            self.oscillating_mass_kg,
            1e-3,
            1000.0,
        )?;
        within("robot.chassis_mass_kg", self.chassis_mass_kg, 1e-3, 1000.0)?;
        within("robot.wheel_inertia_kg", self.wheel_inertia_kg, 0.0, 1000.0)?;
        within(
            "robot.spring_stiffness_n_m",
            self.spring_stiffness_n_m,
            1.0,
            1e7,
        )?;
        non_negative("robot.damping_ratio", self.damping_ratio)?;
        if self.eccentric_mass_kg >= self.oscillating_mass_kg {
            return Err(ParamError::Inconsistent(format!(
                "robot.eccentric_mass_kg ({:?}) must be less than robot.oscillating_mass_kg ({:?}), which includes it",
                self.eccentric_mass_kg, self.oscillating_mass_kg
            )));
        }
        if self.damping_ratio >= 1.0 {
            return Err(ParamError::Inconsistent(format!(
                "robot.damping_ratio {} makes the springs overdamped; a resonant drive needs it below 1",
                self.damping_ratio
            )));
        }
        Ok(())
    }
}

/// The DC motor spinning the eccentric masses, with its speed controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorParams {
    /// Mechanical power limit.
    pub max_power_w: f64,
    /// Rotor speed limit; set-points above it are clamped.
    pub max_speed_hz: f64,
    /// Stall torque limit.
    pub max_torque_nm: f64,
    /// First-order lag of the delivered torque behind the speed controller's demand.
    pub time_constant_s: f64,
    /// Rotor, gears and motor armature about the rotor axis, excluding m·e².
    pub rotor_inertia_kg_m2: f64,
    /// Proportional gain of the speed controller (torque per rad/s of error).
    pub speed_gain_nm_s_rad: f64,
    /// Bearing and gear friction (torque per rad/s).
    pub viscous_friction_nm_s_rad: f64,
    /// Torque per ampere, to report the motor current.
    pub torque_constant_nm_a: f64,
    /// Winding resistance: the copper loss R·I² on top of the mechanical power.
    pub winding_resistance_ohm: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            max_power_w: 6.0,
            max_speed_hz: 20.0,
            max_torque_nm: 0.08,
            time_constant_s: 0.005,
            rotor_inertia_kg_m2: 4.0e-5,
            speed_gain_nm_s_rad: 0.05,
            viscous_friction_nm_s_rad: 2.0e-5,
            torque_constant_nm_a: 0.02,
            winding_resistance_ohm: 1.2,
        }
    }
}

impl MotorParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        within("motor.max_power_w", self.max_power_w, 1e-3, 1e5)?;
        within("motor.max_speed_hz", self.max_speed_hz, 0.1, 500.0)?;
        within("motor.max_torque_nm", self.max_torque_nm, 1e-6, 1e4)?;
        within("motor.time_constant_s", self.time_constant_s, 1e-5, 10.0)?;
        within(
            "motor.rotor_inertia_kg_m2",
            self.rotor_inertia_kg_m2,
            1e-9,
            10.0,
        )?;
        within(
            "motor.speed_gain_nm_s_rad",
            self.speed_gain_nm_s_rad,
            1e-7,
            1e4,
        )?;
        within(
            "motor.viscous_friction_nm_s_rad",
            self.viscous_friction_nm_s_rad,
            0.0,
            100.0,
        )?;
        within(
            "motor.torque_constant_nm_a",
            self.torque_constant_nm_a,
            1e-5,
            100.0,
        )?;
        within(
            "motor.winding_resistance_ohm",
            self.winding_resistance_ohm,
            0.0,
            1e4,
        )?;
        Ok(())
    }
}

/// Friction between wheels and ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceParams {
    /// μs: holds a locked wheel up to μs·N.
    pub mu_static: f64,
    /// μk: a sliding wheel is braked by μk·N.
    pub mu_kinetic: f64,
    /// μr: a rolling wheel is braked by μr·N.
    pub mu_rolling: f64,
}

impl SurfaceParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        // Rubber on dry concrete is about 1; no ground holds ten times its load.
        within("surface.mu_static", self.mu_static, 0.0, 10.0)?;
        within("surface.mu_kinetic", self.mu_kinetic, 0.0, 10.0)?;
        within("surface.mu_rolling", self.mu_rolling, 0.0, 10.0)?;
        if self.mu_kinetic > self.mu_static {
            return Err(ParamError::Inconsistent(format!(
                "surface.mu_kinetic ({}) must not exceed surface.mu_static ({})",
                self.mu_kinetic, self.mu_static
            )));
        }
        if self.mu_rolling > self.mu_static {
            return Err(ParamError::Inconsistent(format!(
                "surface.mu_rolling ({}) must not exceed surface.mu_static ({})",
                self.mu_rolling, self.mu_static
            )));
        }
        Ok(())
    }
}

/// A parameter a person gave that cannot describe a real robot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("{name} must be a positive number, got {value:?}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("{name} must be zero or positive, got {value:?}")]
    Negative { name: &'static str, value: f64 },
    #[error("{name} must be between {min} and {max}, got {value:?}")]
    OutOfRange {
        name: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{0}")]
    Inconsistent(String),
}

pub fn positive(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::NotPositive { name, value })
    }
}

/// `value` in `[min, max]` (finite).
pub fn within(name: &'static str, value: f64, min: f64, max: f64) -> Result<(), ParamError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            name,
            value,
            min,
            max,
        })
    }
}

pub fn non_negative(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::Negative { name, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_prototype_and_valid() {
        let robot = RobotParams::default();
        robot.validate().unwrap();
        MotorParams::default().validate().unwrap();
        assert!((robot.total_mass_kg() - 2.5).abs() < 1e-12);
        // k = 7195 N/m on M = 1 kg resonates at 13.5 Hz.
        assert!((robot.natural_freq_hz() - 13.5).abs() < 0.01);
        // Free-free: 13.5 · √(2.6 / 1.6).
        assert!((robot.free_free_freq_hz() - 13.5 * (2.6f64 / 1.6).sqrt()).abs() < 0.01);
    }

    #[test]
    fn impossible_values_are_named_in_the_error() {
        let robot = RobotParams {
            oscillating_mass_kg: -1.0,
            ..RobotParams::default()
        };
        let err = robot.validate().unwrap_err().to_string();
        assert!(err.contains("robot.oscillating_mass_kg"), "{err}");
        let surface = SurfaceParams {
            mu_static: 0.4,
            mu_kinetic: 0.5,
            mu_rolling: 0.01,
        };
        let err = surface.validate().unwrap_err().to_string();
        assert!(err.contains("mu_kinetic"), "{err}");
        let nan = RobotParams {
            spring_stiffness_n_m: f64::NAN,
            ..RobotParams::default()
        };
        assert!(nan.validate().is_err());
    }

    #[test]
    fn values_no_real_robot_has_are_refused_with_the_number_short() {
        let feather = RobotParams {
            chassis_mass_kg: 1e-300,
            ..RobotParams::default()
        };
        let err = feather.validate().unwrap_err().to_string();
        assert_eq!(
            err,
            "robot.chassis_mass_kg must be between 0.001 and 1000, got 1e-300"
        );
        let planet = RobotParams {
            eccentric_mass_kg: 1e300,
            ..RobotParams::default()
        };
        let err = planet.validate().unwrap_err().to_string();
        assert!(err.ends_with("got 1e300"), "{err}");
        let glue = SurfaceParams {
            mu_static: 1e6,
            mu_kinetic: 0.5,
            mu_rolling: 0.01,
        };
        assert!(glue
            .validate()
            .unwrap_err()
            .to_string()
            .contains("mu_static"));
        let racing = MotorParams {
            max_speed_hz: 1e9,
            ..MotorParams::default()
        };
        assert!(racing
            .validate()
            .unwrap_err()
            .to_string()
            .contains("max_speed_hz"));
    }
}
