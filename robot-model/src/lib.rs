//! `robot-model`: what the vibration-propelled robot of Loukanov's paper *is*, as data.
//!
//! The parameters of the robot, its motor, its sensors and the ground it stands on
//! ([`params`], [`sensors`], [`surface`]), read from a `robot.toml` ([`config`]), and the
//! paper's closed forms over them ([`closed_form`]). The real robot agent needs exactly
//! this (its controller's first guess of the resonance) and the simulator builds on it.
//!
//! Pure: no I/O beyond reading and parsing a `robot.toml`, no clock, no threads. Depends
//! on serde, toml and thiserror only; never on `proto`, the simulator, tokio or zenoh.

pub mod closed_form;
pub mod config;
pub mod params;
pub mod sensors;
pub mod surface;

pub use config::{ConfigError, RobotFile, SurfaceOverrides, SyntaxError};
pub use params::{MotorParams, ParamError, RobotParams, SurfaceParams, GRAVITY_M_S2};
pub use sensors::SensorConfig;
