//! `fleet-link`: what both network programs (`robot-agent`, `ground-station`) need of
//! the fleet's Zenoh network, set up the same way in each.
//!
//! - [`zenoh_args`]: the Zenoh flags (interfaces §2) and the session config they make,
//!   with Zenoh's errors made readable;
//! - [`loopback`]: loopback-only, scouting-free sessions for `demo`, tests and benches;
//! - [`router`]: the configuration of a site router;
//! - [`acl`]: the fleet access-control file and the Zenoh policy it stands for;
//! - [`link_watch`]: the log lines that say when a session's links come and go.
//!
//! Depends on `proto` (key expressions, ids) and `cli-support`; never on the agent, the
//! station or the simulator.

pub mod acl;
pub mod link_watch;
pub mod loopback;
pub mod router;
pub mod zenoh_args;

pub use acl::{AclError, FleetAcl};
pub use router::{router_config, DEFAULT_ROUTER_LISTEN};
pub use zenoh_args::{
    describe_endpoints, plain_zenoh_error, ZenohArgs, ZenohConfigError, ZenohMode,
    RECONNECT_PERIOD_MAX_MS,
};
