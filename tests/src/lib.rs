//! `vibrobot-tests`: end-to-end tests that cross crate boundaries (the simulator driven
//! through the `proto` step API; agent and station over a faulty link), and the testkit
//! they share.
//!
//! Test-only: no product crate may depend on it.

pub mod relay;
