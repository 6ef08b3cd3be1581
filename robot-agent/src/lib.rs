//! `robot-agent`: what runs on the robot computer. A [`control::Controller`] drives the
//! eccentric masses just left of resonance through a [`backend::Backend`] (the simulator
//! in process, or a serial motor board), and the link publishes its state over Zenoh.
//!
//! The controller and backends are plain synchronous code fed with `now`, so tests run
//! them on a virtual clock. Depends on `proto`, `robot-model` (what the robot is),
//! `sim-backend` without its tools (the simulated backend), `fleet-link` and
//! `cli-support`; never on the ground station.

pub mod backend;
pub mod cli;
pub mod control;
pub mod fleet_file;
pub mod link;
#[cfg(test)]
mod log_capture;
pub mod metrics;
pub mod sim_agent;
