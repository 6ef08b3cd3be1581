//! `proto`: the wire types every vibrobot component shares — the actuator command and
//! sensor sample that flow between the controller and a backend (simulator or serial
//! board), the state, events, commands, acks and heartbeats that flow over Zenoh, the key
//! expressions, and the one `encode`/`decode` pair.
//!
//! This crate is pure data: it depends only on serde, postcard and thiserror, never on
//! tokio, zenoh or anything that does I/O, so firmware and tests can use it as is.
//!
//! Field order is wire format: new fields and enum variants are only ever appended.
//!
//! `no_std` (with `alloc`), so motor-board firmware can share the serial framing. The
//! optional `schemars` feature derives JSON Schemas of the telemetry types (for archives),
//! `openapi` their OpenAPI schemas (for the station's API document; it needs std).

// utoipa's derives need std's prelude; the ground station that asks for them has std.
#![cfg_attr(not(feature = "openapi"), no_std)]

extern crate alloc;

mod actuator;
mod codec;
pub mod frame;
pub mod keys;
mod robot_info;
mod sensor;
pub mod serial;
mod telemetry;

pub use actuator::{ActuatorCommand, ClutchMode};
pub use codec::{decode, encode, DecodeError, EncodeError};
pub use robot_info::{RobotDescription, RobotInfo, SurfaceFriction, TravelLimits, MAX_INFO_TEXT};
pub use sensor::{ImplausibleSample, SensorSample};
pub use telemetry::{
    Ack, AckResult, BackendKind, Command, CommandKind, Direction, Event, EventKind, Goal,
    Heartbeat, Level, Mode, Refusal, State,
};

/// The most states a second a robot may publish (the `robot-agent` program, a state
/// each 10 ms control period, sends at most 100); a station takes no more than twice
/// it from one robot (interfaces §3).
pub const MAX_TELEMETRY_HZ: f64 = 1000.0;

/// Version of the message layouts in this crate. Bumped whenever a change is not
/// append-only compatible; peers compare it during their handshake.
pub const PROTOCOL_VERSION: u16 = 1;
