//! What the controller knows of its robot, and its tuning.

use robot_model::{MotorParams, RobotParams, SensorConfig};

#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// m·e of the rotor (hardware, known).
    pub unbalance_kg_m: f64,
    /// Inner-frame mass as built; the identification refines it.
    pub oscillating_mass_kg: f64,
    /// Spring stiffness and damping, for the transmitted force k·x_r + c·ẋ_r.
    pub spring_stiffness_n_m: f64,
    pub spring_damping_n_s_m: f64,
    pub max_speed_hz: f64,
    pub max_power_w: f64,
    pub torque_constant_nm_a: f64,
    /// The idler's noise per sample: how much of a bin's balance the slip monitor
    /// takes for noise.
    pub idler_noise_m_s: f64,
    /// Stroke lag at speed 1.0: just left of the effective resonance (π/2).
    pub full_speed_phase_rad: f64,
    /// Speed at which the operating point switches from frequency to phase.
    pub knee_speed: f64,
    /// Stroke lag at `knee_speed`.
    pub knee_phase_rad: f64,
    /// Knee frequency assumed before anything is identified.
    pub default_knee_hz: f64,
    /// Lowest rotor frequency the drive runs at while moving.
    pub min_drive_hz: f64,
    /// Fastest change of the rotor set-point.
    pub ramp_hz_per_s: f64,
    /// Phase loop bandwidth (1/s).
    pub phase_gain_per_s: f64,
    /// Back-slip above this makes the guard back off.
    pub backslip_limit: f64,
    /// Motor winding resistance, for the electrical power (copper loss R·I²).
    pub winding_resistance_ohm: f64,
    /// The fence along the track, in position (odometry since the zero); none: no fence.
    pub travel_limits: Option<super::TravelLimits>,
}

impl ControllerConfig {
    pub fn for_robot(robot: &RobotParams, motor: &MotorParams, sensors: &SensorConfig) -> Self {
        ControllerConfig {
            unbalance_kg_m: robot.unbalance_kg_m(),
            oscillating_mass_kg: robot.oscillating_mass_kg,
            spring_stiffness_n_m: robot.spring_stiffness_n_m,
            spring_damping_n_s_m: robot.damping_n_s_m(),
            max_speed_hz: motor.max_speed_hz,
            max_power_w: motor.max_power_w,
            torque_constant_nm_a: motor.torque_constant_nm_a,
            idler_noise_m_s: sensors.idler_velocity_noise_m_s,
            full_speed_phase_rad: 1.40,
            knee_speed: 0.3,
            knee_phase_rad: 0.5,
            default_knee_hz: 10.0,
            min_drive_hz: 3.0,
            ramp_hz_per_s: 8.0,
            phase_gain_per_s: 1.5,
            backslip_limit: 0.02,
            winding_resistance_ohm: motor.winding_resistance_ohm,
            travel_limits: None,
        }
    }
}
