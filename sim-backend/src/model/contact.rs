//! How the chassis meets the ground: which way the clutches let the wheels roll, and the
//! exact roll / stick / slide state the chassis is in.

use proto::ClutchMode;

/// The chassis' contact state. Switching between them is located in time by the
/// integrator; nothing is smoothed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContactMode {
    /// At rest: static friction (or the clutch-free wheels' rolling resistance) holds.
    Stuck,
    /// Wheels rolling forward against μr·N, with their inertia.
    RollForward,
    /// Wheels rolling backward against μr·N.
    RollBackward,
    /// Wheels locked by the clutch, chassis skidding forward against μk·N.
    SlideForward,
    /// Wheels locked by the clutch, chassis skidding backward against μk·N.
    SlideBackward,
}

impl ContactMode {
    /// +1 moving forward, −1 backward, 0 at rest.
    pub fn direction(self) -> f64 {
        match self {
            ContactMode::Stuck => 0.0,
            ContactMode::RollForward | ContactMode::SlideForward => 1.0,
            ContactMode::RollBackward | ContactMode::SlideBackward => -1.0,
        }
    }

    pub fn is_rolling(self) -> bool {
        matches!(self, ContactMode::RollForward | ContactMode::RollBackward)
    }

    pub fn is_sliding(self) -> bool {
        matches!(self, ContactMode::SlideForward | ContactMode::SlideBackward)
    }
}

/// Friction limits for one clutch setting and normal force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ContactLimits {
    /// The forward force at which a resting chassis starts to move forward.
    pub breakaway_forward: f64,
    /// The backward force (a positive number) at which it starts to move backward.
    pub breakaway_backward: f64,
    pub forward_mode: ContactMode,
    pub backward_mode: ContactMode,
}

impl ContactLimits {
    pub fn new(clutch: ClutchMode, normal_force: f64, mu_static: f64, mu_rolling: f64) -> Self {
        let (rolls_forward, rolls_backward) = match clutch {
            ClutchMode::Forward => (true, false),
            ClutchMode::Reverse => (false, true),
            ClutchMode::Free => (true, true),
            ClutchMode::Locked => (false, false),
        };
        let limit = |rolls: bool| {
            if rolls {
                mu_rolling * normal_force
            } else {
                mu_static * normal_force
            }
        };
        let mode = |rolls: bool, roll, slide| if rolls { roll } else { slide };
        ContactLimits {
            breakaway_forward: limit(rolls_forward),
            breakaway_backward: limit(rolls_backward),
            forward_mode: mode(
                rolls_forward,
                ContactMode::RollForward,
                ContactMode::SlideForward,
            ),
            backward_mode: mode(
                rolls_backward,
                ContactMode::RollBackward,
                ContactMode::SlideBackward,
            ),
        }
    }

    /// The mode a chassis at rest enters under the net force `force` that the ground
    /// would have to cancel.
    pub fn mode_at_rest(&self, force: f64) -> ContactMode {
        if force > self.breakaway_forward {
            self.forward_mode
        } else if force < -self.breakaway_backward {
            self.backward_mode
        } else {
            ContactMode::Stuck
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_clutch_rolls_forward_and_holds_backward() {
        let limits = ContactLimits::new(ClutchMode::Forward, 10.0, 0.5, 0.02);
        assert_eq!(limits.mode_at_rest(0.3), ContactMode::RollForward);
        assert_eq!(limits.mode_at_rest(0.1), ContactMode::Stuck);
        assert_eq!(limits.mode_at_rest(-4.9), ContactMode::Stuck);
        assert_eq!(limits.mode_at_rest(-5.1), ContactMode::SlideBackward);
    }

    #[test]
    fn reverse_clutch_mirrors_forward() {
        let limits = ContactLimits::new(ClutchMode::Reverse, 10.0, 0.5, 0.02);
        assert_eq!(limits.mode_at_rest(-0.3), ContactMode::RollBackward);
        assert_eq!(limits.mode_at_rest(4.9), ContactMode::Stuck);
        assert_eq!(limits.mode_at_rest(5.1), ContactMode::SlideForward);
    }

    #[test]
    fn free_rolls_both_ways_locked_slides_both_ways() {
        let free = ContactLimits::new(ClutchMode::Free, 10.0, 0.5, 0.02);
        assert_eq!(free.mode_at_rest(0.3), ContactMode::RollForward);
        assert_eq!(free.mode_at_rest(-0.3), ContactMode::RollBackward);
        let locked = ContactLimits::new(ClutchMode::Locked, 10.0, 0.5, 0.02);
        assert_eq!(locked.mode_at_rest(4.0), ContactMode::Stuck);
        assert_eq!(locked.mode_at_rest(5.1), ContactMode::SlideForward);
        assert_eq!(locked.mode_at_rest(-5.1), ContactMode::SlideBackward);
    }
}
