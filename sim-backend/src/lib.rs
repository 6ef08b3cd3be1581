//! `sim-backend`: the vibration-propelled robot of Loukanov's paper, simulated.
//!
//! Two counter-rotating eccentric masses shake an inner frame on springs inside a chassis
//! whose wheels have selectable one-way clutches. [`Simulator`] integrates the full model
//! (inner frame, rotor with an ideal or DC drive, chassis with exact roll / stick / slide
//! switching) over the robot described by `robot-model`, and offers the step API the
//! robot agent and the serial-board emulator drive: an [`proto::ActuatorCommand`] in, a
//! [`proto::SensorSample`] out. [`analysis`] holds the steady-state measurements.
//!
//! Plain synchronous, deterministic code: time advances only by the `dt` the caller
//! passes, noise comes from a seeded source. Depends on `proto` and `robot-model`, never
//! on tokio or zenoh. The tools live behind features (default on, off for the agent):
//! `board` the serial-board emulator on a pseudo-terminal (nix), `plot` PNG plots
//! (plotters), `tools` both plus Table 1 and the `vibrosim` program (clap, indicatif).

pub mod analysis;
#[cfg(all(unix, feature = "board"))]
pub mod board;
pub mod model;
#[cfg(feature = "plot")]
pub mod plot;
pub mod sensors;
pub mod sim;
#[cfg(feature = "tools")]
pub mod table1;

pub use model::{ContactMode, Load, MotorKind, State};
pub use sim::{ClutchRequest, SimConfig, Simulator};
