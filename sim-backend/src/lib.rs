//! `sim-backend`: the vibration-propelled robot of Loukanov's paper, simulated.
//!
//! Two counter-rotating eccentric masses shake an inner frame on springs inside a chassis
//! whose wheels have selectable one-way clutches. [`Simulator`] integrates the full model
//! (inner frame, rotor with an ideal or DC drive, chassis with exact roll / stick / slide
//! switching) and offers the step API the robot agent and the serial-board emulator drive:
//! an [`proto::ActuatorCommand`] in, a [`proto::SensorSample`] out. [`analysis`] holds the
//! paper's closed forms and the steady-state measurements that `vibrosim` reports.
//!
//! Plain synchronous, deterministic code: time advances only by the `dt` the caller
//! passes, noise comes from a seeded source. Depends on `proto` and never on tokio or
//! zenoh. The only I/O is reading a `robot.toml`, the serial-board emulator ([`board`],
//! a pseudo-terminal in real time) and PNG plots ([`plot`]).

pub mod analysis;
#[cfg(unix)]
pub mod board;
pub mod config;
pub mod model;
pub mod params;
pub mod plot;
pub mod sensors;
pub mod sim;
pub mod surface;
pub mod table1;

pub use config::{ConfigError, RobotFile};
pub use model::{ContactMode, Load, MotorKind, State};
pub use params::{MotorParams, ParamError, RobotParams, SurfaceParams};
pub use sensors::SensorConfig;
pub use sim::{ClutchRequest, SimConfig, Simulator};
