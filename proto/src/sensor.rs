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

/// Bounds no healthy board reports: a reading outside them (or not finite) is a fault of
/// the board or its line, never something to control on.
const MAX_ROTOR_SPEED_HZ: f32 = 1000.0;
const MAX_STROKE_M: f32 = 1.0;
const MAX_ACCEL_M_S2: f32 = 2000.0;
const MAX_GROUND_SPEED_M_S: f32 = 50.0;
const MAX_CURRENT_A: f32 = 1000.0;
/// The angle is in [0, 2π); a little beyond allows for rounding.
const MAX_ANGLE_RAD: f32 = 7.0;

/// Why a sensor sample cannot be true: the field and its value.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("impossible sensor reading: {field} = {value}")]
pub struct ImplausibleSample {
    pub field: &'static str,
    pub value: f32,
}

impl SensorSample {
    /// Checks that every reading is finite and physically possible.
    pub fn check(&self) -> Result<(), ImplausibleSample> {
        let fields = [
            ("rotor_angle_rad", self.rotor_angle_rad, MAX_ANGLE_RAD),
            ("rotor_speed_hz", self.rotor_speed_hz, MAX_ROTOR_SPEED_HZ),
            ("stroke_m", self.stroke_m, MAX_STROKE_M),
            (
                "chassis_accel_m_s2",
                self.chassis_accel_m_s2,
                MAX_ACCEL_M_S2,
            ),
            (
                "idler_velocity_m_s",
                self.idler_velocity_m_s,
                MAX_GROUND_SPEED_M_S,
            ),
            ("motor_current_a", self.motor_current_a, MAX_CURRENT_A),
        ];
        for (field, value, limit) in fields {
            // `contains` is false for NaN, and the infinities are outside every range.
            if !(-limit..=limit).contains(&value) {
                return Err(ImplausibleSample { field, value });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_and_impossible_readings_are_refused() {
        assert!(SensorSample::default().check().is_ok());
        let nan = SensorSample {
            stroke_m: f32::NAN,
            ..SensorSample::default()
        };
        assert_eq!(nan.check().unwrap_err().field, "stroke_m");
        let inf = SensorSample {
            idler_velocity_m_s: f32::NEG_INFINITY,
            ..SensorSample::default()
        };
        assert_eq!(inf.check().unwrap_err().field, "idler_velocity_m_s");
        let fast = SensorSample {
            rotor_speed_hz: 1e6,
            ..SensorSample::default()
        };
        assert_eq!(fast.check().unwrap_err().field, "rotor_speed_hz");
    }
}
