//! Backends: where actuator commands go and sensor samples come from.

mod serial;
mod serial_device;
mod sim;

pub use proto::BackendKind;
pub use serial::{LineLost, SerialBackend};
pub use serial_device::{check_device as check_serial_device, NotASerialPort};
pub use sim::{SimBackend, SimHandle};

use proto::{ActuatorCommand, SensorSample};
use std::time::Duration;

/// What a backend knows about its own condition.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Health {
    /// Samples are arriving and commands are accepted.
    pub connected: bool,
    /// A fault that stops the robot, in words a person understands.
    pub fault: Option<String>,
    pub frames_received: u64,
    pub frames_sent: u64,
    pub crc_errors: u64,
    pub resyncs: u64,
}

/// A backend that cannot serve the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BackendError {
    #[error("motor board disconnected: {0}")]
    Disconnected(LineLost),
    #[error("motor board fault: {0}")]
    Fault(String),
}

/// The actuators and sensors of one robot. Object safe: the controller holds a
/// `Box<dyn Backend>`.
pub trait Backend: Send {
    fn kind(&self) -> BackendKind;

    /// Sends the command for the coming control period.
    fn apply(&mut self, command: &ActuatorCommand) -> Result<(), BackendError>;

    /// Appends the samples measured up to `now` (time since the agent started) to `out`.
    fn read(&mut self, now: Duration, out: &mut Vec<SensorSample>) -> Result<(), BackendError>;

    fn health(&self) -> Health;
}
