//! External loads on the chassis.

use serde::{Deserialize, Serialize};

/// A force on the chassis from outside the robot (slope gravity is separate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub enum Load {
    #[default]
    None,
    /// A constant force, positive forward (negative: a drag the robot tows).
    Constant { force_n: f64 },
    /// The paper's towing measurement: a soft spring gauge in series with damping rubber,
    /// modelled as a linear spring-damper from the chassis to a wall at `anchor_m`. The
    /// towing force is the mean of its pull once the robot has crept to equilibrium.
    Dynamometer {
        stiffness_n_m: f64,
        damping_n_s_m: f64,
        anchor_m: f64,
    },
}

impl Load {
    /// The soft dynamometer used for every towing figure: 8.5 N stretches it 42 mm,
    /// and its rubber damps the gauge well below the drive frequencies.
    pub const fn towing_dynamometer() -> Load {
        Load::Dynamometer {
            stiffness_n_m: 200.0,
            damping_n_s_m: 20.0,
            anchor_m: 0.0,
        }
    }

    /// Force on a chassis at `x` moving at `v`.
    #[inline(always)]
    pub fn force(&self, x: f64, v: f64) -> f64 {
        match *self {
            Load::None => 0.0,
            Load::Constant { force_n } => force_n,
            Load::Dynamometer {
                stiffness_n_m,
                damping_n_s_m,
                anchor_m,
            } => -stiffness_n_m * (x - anchor_m) - damping_n_s_m * v,
        }
    }
}
