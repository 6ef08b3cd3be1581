//! `cli-support`: what every vibrobot program (`robot-agent`, `ground-station`,
//! `vibrosim`) does the same way.
//!
//! - [`layered`]: one configuration, layered defaults < `--config FILE.toml` <
//!   `VIBROBOT_*` environment < flags, all parsed by the program's own clap definition;
//! - [`exit`]: `--help` exits 0, a mistake prints one line and exits 2;
//! - [`init_tracing`] (feature `logging`): logs through a writer thread
//!   ([`log_writer`]), so that no thread waits for a stderr nobody reads;
//!   [`run_async`] and [`shutdown_signal`] (feature `runtime`);
//! - [`origins`]: where each setting's value came from, for [`blamed`] messages;
//! - [`secret_file`]: warnings for secrets other users can read;
//! - [`output_file`]: a file to write (`--plot`, `--csv`, `recover -o`), checked before the work;
//! - [`stdout`]: [`outln!`], the programs' output, quiet when its reader has gone;
//! - [`audit`]: for tests, proof that every flag is a config key and a variable.
//!
//! A leaf crate: it must not depend on any other vibrobot crate.

pub mod audit;
pub mod exit;
pub mod layered;
#[cfg(feature = "logging")]
pub mod log_writer;
#[cfg(feature = "logging")]
mod logging;
pub mod origins;
pub mod output_file;
#[cfg(feature = "runtime")]
mod runtime;
pub mod secret_file;
pub mod stdout;

pub use exit::parse_or_exit;
#[cfg(feature = "logging")]
pub use logging::{eprint_after_logs, init_tracing, log_lines_dropped};
pub use origins::blamed;
#[cfg(feature = "runtime")]
pub use runtime::{run_async, shutdown_signal};
