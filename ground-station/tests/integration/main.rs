//! The ground station's integration tests, in one test program so that zenoh, axum and
//! rustls are linked once rather than once per file. Each module is one concern; `rig`
//! starts stations and simulated robots in this process on loopback.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod rig;

mod api;
mod archive;
mod binary;
mod hardening;
mod https;
mod replay;
mod router;
mod zenoh_security;
