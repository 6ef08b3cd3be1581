//! The measurements taken on the simulator: periodic steady states, towing force, sweeps
//! and free decay.

pub mod decay;
pub mod optimum;
pub mod steady;
pub mod sweep;

pub use decay::{fit_log_decrement, free_decay, DecayFit};
pub use optimum::{best_of, optimum, Optimum};
pub use steady::{response, tow, MeasureOptions, Response, Tow};
pub use sweep::{sweep, Quantity, SweepPoint};
