//! End to end through the robot agent: the controller on the simulator, the Zenoh link
//! against the testkit's minimal station (`agent::Station`), the serial backend against
//! the emulated board on a pseudo-terminal, and the `robot-agent` program. One test
//! program so that zenoh is linked once rather than once per file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod binary;
mod controller;
mod goals;
mod link;
mod quality;
#[cfg(unix)]
mod serial;
mod testkit;
