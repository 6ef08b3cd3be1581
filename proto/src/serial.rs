//! Messages between the host (robot agent) and the motor board, carried in frames
//! (`frame`). See `docs/serial-protocol.md` for rates, the watchdog and examples.

use crate::{ActuatorCommand, SensorSample};
use serde::{Deserialize, Serialize};

/// Version of this message set; host and board exchange it in `Hello`/`HelloAck`.
pub const SERIAL_PROTOCOL_VERSION: u16 = 1;

/// Host → board.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum HostMessage {
    /// Opens a session; the board answers `HelloAck`.
    Hello { protocol_version: u16 },
    /// Run the motor as `command` says for at most `ttl_ms` unless renewed. `seq`
    /// increases by one per command; the board echoes the last one it applied.
    Drive {
        seq: u32,
        ttl_ms: u16,
        command: ActuatorCommand,
    },
    /// Stop the motor now.
    Stop { seq: u32 },
}

/// Board → host.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum BoardMessage {
    HelloAck {
        protocol_version: u16,
        sample_rate_hz: u16,
    },
    /// One sensor sample; `seq` counts samples, `command_seq` is the last command applied.
    Sample {
        seq: u32,
        command_seq: u32,
        sample: SensorSample,
    },
    Fault {
        code: FaultCode,
    },
}

/// Why the board stopped or refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FaultCode {
    /// No valid `Drive` within its time-to-live: motor stopped.
    WatchdogExpired,
    /// `Hello` carried a protocol version the board does not speak.
    VersionMismatch,
    /// The motor driver reported a fault (overcurrent, overtemperature).
    MotorDriver,
}
