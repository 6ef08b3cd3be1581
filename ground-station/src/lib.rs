//! `ground-station`: what operators use. A REST and WebSocket API (axum) over the fleet
//! it follows on Zenoh: presence from liveliness tokens, state and events from the
//! robots' keys, commands as queries answered by acks, a 10 Hz heartbeat.
//!
//! Talks to robots only over Zenoh with `proto` types. It links `robot-agent` solely for
//! `demo` (its in-process simulated agents) and what every program shares (Zenoh flags,
//! flag parsing, logging, signals).

pub mod api;
pub mod archive;
mod batch_queue;
pub mod cli;
mod declared_keys;
pub mod feed;
pub mod fleet;
pub mod foxglove;
pub mod http_server;
pub mod ingest;
pub mod link;
pub mod metrics;
pub mod robot_info;
pub mod server;
mod state_json;
pub mod state_rate;
pub mod teleop;
pub mod tls;
