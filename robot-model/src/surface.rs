//! Surface presets: the three grounds of the paper's Table 1, for the prototype's hard,
//! machined rubber wheels. μs and μk are calibrated against Table 1 (see `table1`);
//! μs − μk = 0.06 and μr = 0.02 (hard rubber on hard ground) are assumed, since the
//! table cannot separate them.

use crate::params::SurfaceParams;

/// The named grounds `--surface` accepts.
pub const SURFACE_NAMES: [&str; 3] = ["pv", "tarmac", "cement"];

/// Polyvinyl tiles (smooth, low grip).
pub const PV: SurfaceParams = SurfaceParams {
    mu_static: 0.47,
    mu_kinetic: 0.41,
    mu_rolling: 0.02,
};

/// Tarmac (asphalt).
pub const TARMAC: SurfaceParams = SurfaceParams {
    mu_static: 0.59,
    mu_kinetic: 0.53,
    mu_rolling: 0.02,
};

/// Paved, cemented ground.
pub const CEMENT: SurfaceParams = SurfaceParams {
    mu_static: 0.64,
    mu_kinetic: 0.58,
    mu_rolling: 0.02,
};

/// The preset called `name`, if there is one.
pub fn preset(name: &str) -> Option<SurfaceParams> {
    match name {
        "pv" => Some(PV),
        "tarmac" => Some(TARMAC),
        "cement" => Some(CEMENT),
        _ => None,
    }
}
