//! What travels over Zenoh between robot agents and ground stations (interfaces §3).

use alloc::string::String;
use serde::{Deserialize, Serialize};

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Motor stopped (or stopping), waiting for a command.
    #[default]
    Idle,
    /// Driving while the resonance estimate settles (after a start or a change).
    Identifying,
    /// Driving at the commanded operating point.
    Tracking,
    /// Driving, held back by the back-slip guard or a motor limit.
    Limiting,
    /// Motor stopped because the commanding station went silent.
    Failsafe,
    /// Motor stopped because the backend failed.
    Fault,
}

impl Mode {
    /// Every mode, in declaration order.
    pub const ALL: [Mode; 6] = [
        Mode::Idle,
        Mode::Identifying,
        Mode::Tracking,
        Mode::Limiting,
        Mode::Failsafe,
        Mode::Fault,
    ];

    /// The mode's name on the wire (as serde writes it), for labels and messages.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Identifying => "identifying",
            Mode::Tracking => "tracking",
            Mode::Limiting => "limiting",
            Mode::Failsafe => "failsafe",
            Mode::Fault => "fault",
        }
    }
}

/// Direction of travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    Forward,
    Reverse,
    #[default]
    None,
}

/// Which backend drives the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    #[default]
    Sim,
    Serial,
}

impl BackendKind {
    /// The backend's name on the wire (as serde writes it), for labels and messages.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Serial => "serial",
        }
    }
}

/// The agent's periodic state, published at `--telemetry-hz`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct State {
    /// Robot time in nanoseconds since the agent started.
    pub t_ns: u64,
    /// Increments by one per published state.
    pub seq: u64,
    pub mode: Mode,
    pub direction: Direction,
    /// The operator's speed request, 0..1.
    pub speed_setpoint: f64,
    /// Rotor frequency commanded to the motor.
    pub drive_freq_hz: f64,
    /// Current estimate of the effective resonance.
    pub natural_freq_hz: f64,
    pub damping_ratio: f64,
    /// Measured lag of the stroke behind the excitation.
    pub phase_lag_rad: f64,
    pub stroke_amplitude_m: f64,
    /// Amplitude of the force the springs push into the chassis.
    pub transmitted_force_n: f64,
    pub chassis_velocity_m_s: f64,
    /// Ground distance travelled since start, signed (forward positive).
    pub odometry_m: f64,
    /// Backward slip per distance rolled, over the last second.
    pub backslip_ratio: f64,
    pub backend: BackendKind,
    /// Serial link: valid frames received from the board.
    pub link_frames: u64,
    /// Serial link: frames rejected by their CRC.
    pub link_crc_errors: u64,
    /// Serial link: times the decoder skipped to the next delimiter.
    pub link_resyncs: u64,
    // Appended in wave 2 (#15).
    /// Electrical power the motor draws, W (filtered; 0 at rest).
    pub electrical_power_w: f64,
    /// Ground distance per electrical energy at the moment, m/J (0 at rest: under 5 mW).
    pub metres_per_joule: f64,
    /// The goal of the drive under way, if it has one.
    pub goal: Option<Goal>,
    /// What is left of `goal`: metres or seconds (0 without one).
    pub goal_remaining: f64,
    /// Where the robot is along its track: idler odometry since the zero (the start,
    /// or the last `zero` command), m. Travel limits are in these terms.
    pub position_m: f64,
}

/// Where a drive ends by itself: the robot stops there, whatever the link does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    /// After this much ground travelled (measured by the idler, which sees slip), m.
    DistanceM(f64),
    /// After driving this long, s.
    DurationS(f64),
}

impl Goal {
    /// Longest distance goal, m, and duration goal, s: beyond any track, and bounded so
    /// a typo cannot ask for years. The station and the robot both hold goals to them.
    pub const MAX_DISTANCE_M: f64 = 10_000.0;
    pub const MAX_DURATION_S: f64 = 86_400.0;
}

/// What an event is about.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    ModeChanged,
    BackSlip,
    ClutchSwitched,
    ResonanceMoved,
    Failsafe,
    Fault,
    CommandAccepted,
    CommandRejected,
    /// The backend (motor board) is back after a fault.
    BackendRestored,
    // Appended in wave 2 (#15).
    /// A drive's goal was reached; the robot stopped by itself.
    GoalReached,
    /// The robot stopped at one of its travel limits.
    TravelLimit,
    /// Appended 2026-12-24: the drive is off but a load or a slope carries the robot
    /// on, the way its clutches roll freely (they switch only at a standstill).
    CarriedAway,
}

impl EventKind {
    /// Every kind, in wire order (a kind's index on the wire is its place here).
    pub const ALL: [EventKind; 12] = [
        EventKind::ModeChanged,
        EventKind::BackSlip,
        EventKind::ClutchSwitched,
        EventKind::ResonanceMoved,
        EventKind::Failsafe,
        EventKind::Fault,
        EventKind::CommandAccepted,
        EventKind::CommandRejected,
        EventKind::BackendRestored,
        EventKind::GoalReached,
        EventKind::TravelLimit,
        EventKind::CarriedAway,
    ];

    /// The kind's name in JSON (as serde writes it), for labels and messages.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::ModeChanged => "mode_changed",
            EventKind::BackSlip => "back_slip",
            EventKind::ClutchSwitched => "clutch_switched",
            EventKind::ResonanceMoved => "resonance_moved",
            EventKind::Failsafe => "failsafe",
            EventKind::Fault => "fault",
            EventKind::CommandAccepted => "command_accepted",
            EventKind::CommandRejected => "command_rejected",
            EventKind::BackendRestored => "backend_restored",
            EventKind::GoalReached => "goal_reached",
            EventKind::TravelLimit => "travel_limit",
            EventKind::CarriedAway => "carried_away",
        }
    }

    /// The kind's place in [`EventKind::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Severity, as foxglove.Log levels.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    Info,
    Warning,
    Error,
}

/// Something that happened, published when it happens.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub t_ns: u64,
    pub kind: EventKind,
    pub level: Level,
    /// The mode after the event.
    pub mode: Mode,
    pub message: String,
}

/// What an operator asks of a robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CommandKind {
    /// Drive in `direction` (forward or reverse) at `speed` in 0..1; 0 stops.
    Drive { direction: Direction, speed: f64 },
    /// Stop the motor; always accepted by a live robot.
    Stop,
    // Appended in wave 2 (#15): an agent that does not know them refuses to decode
    // them rather than drive without the goal.
    /// `Drive` that ends by itself at `until`.
    DriveUntil {
        direction: Direction,
        speed: f64,
        until: Goal,
    },
    /// Makes where the robot stands now position 0 (travel limits count from it).
    ZeroPosition,
}

impl CommandKind {
    /// Whether it only stops the robot (`Stop`, or a drive at speed 0): what is never
    /// rate-limited, refused for being one too many, or kept waiting behind drives.
    pub fn is_stop(&self) -> bool {
        match *self {
            CommandKind::Stop => true,
            CommandKind::Drive { speed, .. } | CommandKind::DriveUntil { speed, .. } => {
                speed == 0.0
            }
            CommandKind::ZeroPosition => false,
        }
    }

    /// Whether it sets the robot moving (a drive at a speed above 0).
    pub fn moves(&self) -> bool {
        !self.is_stop() && *self != CommandKind::ZeroPosition
    }
}

/// A command as sent in a query to `NS/robots/{id}/cmd`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Chosen by the station; echoed in the ack.
    pub command_id: u64,
    /// The sender: the robot then obeys this station and watches its heartbeat.
    pub station_id: String,
    pub kind: CommandKind,
    /// When the station sent it, station time in nanoseconds since the Unix epoch (as
    /// `Heartbeat::t_ns`); 0 when unknown. A robot compares it with the station's
    /// heartbeats to refuse a command that arrives after the station gave up on it.
    pub sent_unix_ns: u64,
}

/// Whether the robot took a command.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AckResult {
    Accepted,
    Rejected,
}

/// The reply to a command query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    pub command_id: u64,
    pub result: AckResult,
    /// Why a command was rejected, in words a person understands.
    pub reason: Option<String>,
    /// Why, for programs (appended in wave 2).
    pub refusal: Option<Refusal>,
}

impl Ack {
    pub fn accepted(command_id: u64) -> Ack {
        Ack {
            command_id,
            result: AckResult::Accepted,
            reason: None,
            refusal: None,
        }
    }

    pub fn rejected(command_id: u64, refusal: Option<Refusal>, reason: impl Into<String>) -> Ack {
        Ack {
            command_id,
            result: AckResult::Rejected,
            reason: Some(reason.into()),
            refusal,
        }
    }
}

/// A rejected command's reason as a code.
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// A value the robot does not take (speed, goal).
    OutOfRange,
    /// The drive would leave the travel limits.
    OutsideTravelLimits,
    /// The robot has a fault.
    Fault,
    /// Older than the station's last heartbeat, or from a station the robot does not obey.
    Stale,
}

/// A station's 10 Hz sign of life.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub station_id: String,
    pub seq: u64,
    /// Station time in nanoseconds since the Unix epoch.
    pub t_ns: u64,
}

#[cfg(test)]
mod mode_tests {
    use super::Mode;

    #[test]
    fn every_mode_is_listed_and_named_as_serde_writes_it() {
        for mode in Mode::ALL {
            let serde = serde_json::to_value(mode).unwrap();
            assert_eq!(serde.as_str(), Some(mode.name()));
        }
        let mut names: alloc::vec::Vec<&str> = Mode::ALL.iter().map(|m| m.name()).collect();
        names.dedup();
        assert_eq!(names.len(), 6);
    }

    #[test]
    fn every_backend_is_named_as_serde_writes_it() {
        for backend in [super::BackendKind::Sim, super::BackendKind::Serial] {
            let serde = serde_json::to_value(backend).unwrap();
            assert_eq!(serde.as_str(), Some(backend.name()));
        }
    }
}

#[cfg(test)]
mod command_kind_tests {
    use super::{CommandKind, Direction, Goal};

    #[test]
    fn a_stop_is_a_stop_or_a_drive_at_speed_0() {
        let drive = |speed| CommandKind::Drive {
            direction: Direction::Reverse,
            speed,
        };
        let until = |speed| CommandKind::DriveUntil {
            direction: Direction::Forward,
            speed,
            until: Goal::DurationS(1.0),
        };
        assert!(CommandKind::Stop.is_stop());
        assert!(drive(0.0).is_stop() && until(0.0).is_stop());
        assert!(!drive(0.1).is_stop() && !until(1.0).is_stop());
        assert!(!CommandKind::ZeroPosition.is_stop());
        assert!(drive(0.1).moves() && until(1.0).moves());
        assert!(!drive(0.0).moves() && !CommandKind::Stop.moves());
        assert!(!CommandKind::ZeroPosition.moves());
    }
}

#[cfg(test)]
mod event_kind_tests {
    use super::EventKind;

    #[test]
    fn every_kind_is_listed_in_wire_order_and_named_as_serde_writes_it() {
        for (i, kind) in EventKind::ALL.into_iter().enumerate() {
            assert_eq!(kind.index(), i);
            assert_eq!(crate::encode(&kind).unwrap(), [i as u8], "{kind:?}");
            let serde = serde_json::to_value(kind).unwrap();
            assert_eq!(serde.as_str(), Some(kind.name()));
        }
        // Nothing on the wire after the last one listed.
        let next = [EventKind::ALL.len() as u8];
        assert!(crate::decode::<EventKind>(&next).is_err());
    }
}
