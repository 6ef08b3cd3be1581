//! `vibrobot-tests`: end-to-end tests that cross crate boundaries (simulator driven through
//! the `proto` step API today; agent, station and serial links as they land).
//!
//! Test-only: no product crate may depend on it.
