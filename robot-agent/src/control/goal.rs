//! Goals the robot enforces by itself: drive so far, or so long, then stop, whatever
//! the link does. Distance is ground travelled by the idler (it sees back-slip; the
//! wheel encoder would count the wheels' turns and overshoot), signed in the direction
//! of the drive, so a robot pulled back by its load has that much further to go.

use proto::{Direction, Goal};

/// A goal from outside that is out of range; it names the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} must be above 0 and at most {max}, got {value:?}")]
pub struct GoalOutOfRange {
    pub field: &'static str,
    pub value: f64,
    pub max: f64,
}

/// Checks a goal from outside.
pub fn check(goal: Goal) -> Result<(), GoalOutOfRange> {
    let (field, value, max) = match goal {
        Goal::DistanceM(d) => ("until.distance_m", d, Goal::MAX_DISTANCE_M),
        Goal::DurationS(t) => ("until.duration_s", t, Goal::MAX_DURATION_S),
    };
    if value.is_finite() && value > 0.0 && value <= max {
        Ok(())
    } else {
        Err(GoalOutOfRange { field, value, max })
    }
}

/// +1 forward, -1 reverse.
pub fn sign_of(direction: Direction) -> f64 {
    match direction {
        Direction::Reverse => -1.0,
        _ => 1.0,
    }
}

/// A goal being driven to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveGoal {
    pub goal: Goal,
    start_position_m: f64,
    start_s: f64,
    sign: f64,
}

impl ActiveGoal {
    pub fn new(goal: Goal, position_m: f64, now_s: f64, direction: Direction) -> ActiveGoal {
        ActiveGoal {
            goal,
            start_position_m: position_m,
            start_s: now_s,
            sign: sign_of(direction),
        }
    }

    /// What is left: metres or seconds (negative once past).
    pub fn remaining(&self, position_m: f64, now_s: f64) -> f64 {
        match self.goal {
            Goal::DistanceM(d) => d - self.sign * (position_m - self.start_position_m),
            Goal::DurationS(t) => t - (now_s - self.start_s),
        }
    }

    /// Whether to cut the drive now: for a distance, when the robot moving at
    /// `speed_m_s` would coast (for `coast_s`) to the end or past it.
    pub fn reached(&self, position_m: f64, now_s: f64, speed_m_s: f64, coast_s: f64) -> bool {
        let remaining = self.remaining(position_m, now_s);
        match self.goal {
            Goal::DistanceM(_) => remaining <= (self.sign * speed_m_s).max(0.0) * coast_s,
            Goal::DurationS(_) => remaining <= 0.0,
        }
    }

    /// Metres left to the goal in the drive direction; `None` for a duration.
    pub fn room_m(&self, position_m: f64) -> Option<f64> {
        match self.goal {
            Goal::DistanceM(_) => Some(self.remaining(position_m, 0.0)),
            Goal::DurationS(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_outside_their_range_are_refused_naming_the_field() {
        assert!(check(Goal::DistanceM(1.5)).is_ok());
        assert!(check(Goal::DurationS(Goal::MAX_DURATION_S)).is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e9] {
            let e = check(Goal::DistanceM(bad)).unwrap_err();
            assert!(e.to_string().starts_with("until.distance_m must be"), "{e}");
            let e = check(Goal::DurationS(bad)).unwrap_err();
            assert!(e.to_string().starts_with("until.duration_s must be"), "{e}");
        }
    }

    #[test]
    fn distance_counts_in_the_drive_direction_and_back_slip_adds_to_what_is_left() {
        let goal = ActiveGoal::new(Goal::DistanceM(1.0), 2.0, 0.0, Direction::Reverse);
        assert!((goal.remaining(1.7, 5.0) - 0.7).abs() < 1e-12);
        // Pulled forward (backwards for this drive): further to go.
        assert!((goal.remaining(2.1, 5.0) - 1.1).abs() < 1e-12);
        // At 0.05 m/s backwards, coasting 0.2 s is 1 cm: cut at 1 cm before the end.
        assert!(!goal.reached(1.02, 0.0, -0.05, 0.2));
        assert!(goal.reached(1.009, 0.0, -0.05, 0.2));
        // Moving the wrong way never counts as coasting to the goal.
        assert!(!goal.reached(1.005, 0.0, 0.05, 0.2));
    }

    #[test]
    fn durations_end_on_time_and_only_distances_have_room() {
        let timed = ActiveGoal::new(Goal::DurationS(3.0), 0.0, 10.0, Direction::Forward);
        assert!(!timed.reached(0.0, 12.99, 0.1, 1.0));
        assert!(timed.reached(0.0, 13.0, 0.1, 1.0));
        assert_eq!(timed.room_m(100.0), None);
        let far = ActiveGoal::new(Goal::DistanceM(1.0), 0.0, 0.0, Direction::Forward);
        assert_eq!(far.room_m(0.25), Some(0.75));
    }
}
