//! End to end through the ground station: stations and simulated robots in this process
//! (the testkit's `station::Rig`), and the `ground-station` program as users run it. One
//! test program so that zenoh, axum and rustls are linked once rather than once per file;
//! each module is one concern.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod api;
mod archive;
mod binary;
mod fleet_stop;
mod foxglove;
mod foxglove_npm;
mod goals;
mod hardening;
mod https;
mod metrics;
mod openapi;
mod replay;
mod router;
mod teleop;
mod views;
mod zenoh_security;
