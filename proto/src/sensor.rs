use crate::ClutchMode;
use serde::{Deserialize, Serialize};

/// One sample of every sensor on the motor board, as measured (noise and quantisation
/// included). Sent at 500 Hz or more.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct SensorSample {
    /// Board time of the sample in nanoseconds since the board started.
    pub t_ns: u64,
    /// Rotor angle θ in [0, 2π): the eccentric force is m·e·ω²·sin θ along +x.
    pub rotor_angle_rad: f32,
    /// Rotor speed in revolutions per second.
    pub rotor_speed_hz: f32,
    /// Inner-frame stroke x_r relative to the chassis, positive forward.
    pub stroke_m: f32,
    /// Chassis acceleration along x (accelerometer on the outer frame).
    pub chassis_accel_m_s2: f32,
    /// Wheel encoder count: moves only while the wheels roll, not while the chassis slides.
    pub wheel_encoder_count: i32,
    /// Ground speed from an unpowered idler wheel (or IMU): sees backward slip that the
    /// wheel encoder cannot.
    pub idler_velocity_m_s: f32,
    /// Motor current in amperes.
    pub motor_current_a: f32,
    /// The clutch setting actually engaged (a requested switch waits for standstill).
    pub clutch: ClutchMode,
}
