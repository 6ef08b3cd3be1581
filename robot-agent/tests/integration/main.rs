//! The robot agent's integration tests, in one test program so that zenoh is linked once
//! rather than once per file. `common` holds the loopback sessions and the minimal station
//! the Zenoh tests share.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

mod binary;
mod controller;
mod link;
#[cfg(unix)]
mod serial;
