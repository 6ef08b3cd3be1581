//! `ground-station`: the operators' REST/WebSocket API, fleet view, MCAP archive, replay
//! and reports.
//!
//! Not built yet: this crate is filled by the ground-station issues. It will talk to robots
//! only over Zenoh with `proto` types, never by linking the agent's internals (except the
//! `demo` command, which runs simulated agents in process).
