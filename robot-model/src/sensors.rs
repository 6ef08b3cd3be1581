//! What the motor board's sensors are: noise and resolution of each (the `[sensors]`
//! table of `robot.toml`).

use serde::{Deserialize, Serialize};

/// Noise (standard deviations) and resolutions of each sensor. A resolution of 0 means
/// unquantised; a noise of 0 means exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub seed: u64,
    pub rotor_angle_noise_rad: f64,
    /// An absolute encoder on the rotor: 2π / 4096 by default.
    pub rotor_angle_resolution_rad: f64,
    pub rotor_speed_noise_hz: f64,
    pub stroke_noise_m: f64,
    pub stroke_resolution_m: f64,
    pub chassis_accel_noise_m_s2: f64,
    pub chassis_accel_resolution_m_s2: f64,
    /// Wheel encoder counts per metre rolled.
    pub wheel_encoder_counts_per_m: f64,
    pub idler_velocity_noise_m_s: f64,
    pub motor_current_noise_a: f64,
    pub motor_current_resolution_a: f64,
}

impl Default for SensorConfig {
    /// Typical hobby-grade sensors: a 12-bit rotor encoder, a 10 µm stroke sensor, a
    /// ±16 g accelerometer and a 2000 count/m wheel encoder.
    fn default() -> Self {
        SensorConfig {
            seed: 0,
            rotor_angle_noise_rad: 0.0,
            rotor_angle_resolution_rad: std::f64::consts::TAU / 4096.0,
            rotor_speed_noise_hz: 0.02,
            stroke_noise_m: 2e-5,
            stroke_resolution_m: 1e-5,
            chassis_accel_noise_m_s2: 0.05,
            chassis_accel_resolution_m_s2: 16.0 * 9.81 / 32768.0,
            wheel_encoder_counts_per_m: 2000.0,
            idler_velocity_noise_m_s: 0.002,
            motor_current_noise_a: 0.01,
            motor_current_resolution_a: 0.001,
        }
    }
}

impl SensorConfig {
    /// Noise-free and unquantised (encoder counts stay integral).
    pub fn exact() -> Self {
        SensorConfig {
            seed: 0,
            rotor_angle_noise_rad: 0.0,
            rotor_angle_resolution_rad: 0.0,
            rotor_speed_noise_hz: 0.0,
            stroke_noise_m: 0.0,
            stroke_resolution_m: 0.0,
            chassis_accel_noise_m_s2: 0.0,
            chassis_accel_resolution_m_s2: 0.0,
            wheel_encoder_counts_per_m: 2000.0,
            idler_velocity_noise_m_s: 0.0,
            motor_current_noise_a: 0.0,
            motor_current_resolution_a: 0.0,
        }
    }
}
