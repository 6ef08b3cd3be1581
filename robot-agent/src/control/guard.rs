//! The back-slip guard: how much of the asked drive the ground allows now.
//!
//! The wheel encoder counts only what the wheels roll; the idler sees where the chassis
//! goes. When rolled minus travelled exceeds the limit, the guard cuts the drive below
//! the level where the ground gave way, keeps backing off while it still slips, returns
//! to just under that level, and then probes slowly above it.

/// How fast the guard probes above the last slip level (drive scale per second).
const PROBE_RATE_PER_S: f64 = 0.03;
/// How fast it backs off while slipping, and returns below the slip level.
const RECOVER_RATE_PER_S: f64 = 0.3;
/// The cut on a new slip, and the floor it never goes below.
const CUT: f64 = 0.8;
const FLOOR: f64 = 0.2;

/// What the guard decided this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuardStep {
    /// A new slip: the drive was cut; `ratio` is the back-slip that caused it.
    Slipped {
        ratio: f64,
    },
    Steady,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BackslipGuard {
    /// Share of the asked drive allowed now, in [FLOOR, 1].
    scale: f64,
    /// Drive scale at which the ground last gave way.
    level: f64,
    slipping: bool,
}

impl Default for BackslipGuard {
    fn default() -> Self {
        BackslipGuard {
            scale: 1.0,
            level: 1.0,
            slipping: false,
        }
    }
}

impl BackslipGuard {
    /// The share of the asked drive to apply.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// One tick of `dt` seconds with the back-slip `ratio` over the last second and the
    /// `recent` one, against `limit`.
    pub fn step(&mut self, ratio: f64, recent: f64, limit: f64, dt: f64) -> GuardStep {
        if !self.slipping && ratio > limit {
            self.slipping = true;
            self.level = self.scale.min(self.level);
            self.scale = CUT * self.level;
            return GuardStep::Slipped { ratio };
        }
        if self.slipping {
            if recent > limit {
                // Still giving way after the cut: keep backing off.
                self.scale = (self.scale - RECOVER_RATE_PER_S * dt).max(FLOOR);
                self.level = self.level.min(self.scale / CUT);
                return GuardStep::Steady;
            }
            if ratio > 0.5 * limit {
                return GuardStep::Steady;
            }
            self.slipping = false;
        }
        let below = 0.95 * self.level;
        if self.scale < below {
            self.scale = (self.scale + RECOVER_RATE_PER_S * dt).min(below);
        } else {
            self.level = (self.level + PROBE_RATE_PER_S * dt).min(1.0);
            self.scale = (self.scale + PROBE_RATE_PER_S * dt).min(1.0);
        }
        GuardStep::Steady
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slip_cuts_the_drive_then_it_returns_below_and_probes_above() {
        let mut guard = BackslipGuard::default();
        let dt = 0.01;
        assert_eq!(guard.step(0.0, 0.0, 0.02, dt), GuardStep::Steady);
        assert_eq!(guard.scale(), 1.0);
        assert_eq!(
            guard.step(0.05, 0.05, 0.02, dt),
            GuardStep::Slipped { ratio: 0.05 }
        );
        assert!((guard.scale() - 0.8).abs() < 1e-12);
        // Still slipping: it backs off further, never below the floor.
        for _ in 0..1000 {
            guard.step(0.05, 0.05, 0.02, dt);
        }
        assert_eq!(guard.scale(), FLOOR);
        // The ground holds again: back to just under the slip level, then probing.
        for _ in 0..10 {
            guard.step(0.0, 0.0, 0.02, dt);
        }
        let returned = guard.scale();
        assert!(
            returned > FLOOR && returned <= 0.95 * 0.25 + 1e-9,
            "{returned}"
        );
        for _ in 0..1000 {
            guard.step(0.0, 0.0, 0.02, dt);
        }
        assert!(guard.scale() > returned, "it probes upwards");
    }
}
