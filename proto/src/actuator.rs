use serde::{Deserialize, Serialize};

/// Which way the wheels' selectable one-way clutches let the chassis roll.
///
/// Forward impulses roll a robot in `Forward`; `Reverse` mirrors it. `Free` lets the wheels
/// roll both ways (the robot only shakes in place), `Locked` blocks them both ways (the
/// chassis can only slide). Clutches may only be switched at standstill.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum ClutchMode {
    #[default]
    Forward,
    Reverse,
    Free,
    Locked,
}

/// What the controller asks of the actuators for the next control period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ActuatorCommand {
    /// Rotor (eccentric masses) speed set-point in revolutions per second; 0 stops the motor.
    pub rotor_speed_hz: f32,
    /// Clutch selection; a backend refuses to switch it while the chassis moves.
    pub clutch: ClutchMode,
}
