//! `robot-agent`: runs on the robot computer — the resonance controller over a pluggable
//! backend (simulator or serial motor board) and the Zenoh link.
//!
//! Not built yet: the controller, backends and Zenoh link are the next issue's work. It
//! will depend on `proto` and `sim-backend`, never on the ground station.
