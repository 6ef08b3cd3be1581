//! Travel limits: a fence along the track, in position (idler odometry since the zero).
//! The robot stops at a limit by itself, refuses a drive that would go beyond one, and
//! may always drive back inside.

/// Within this of a limit counts as at it: a drive towards it is refused (a robot
/// stops within about this of where it was told).
const AT_LIMIT_M: f64 = 0.02;
/// The coast is planned to end this short of the limit.
const STOP_SHORT_M: f64 = 0.005;

/// Limits that cannot fence a track.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BadTravelLimits {
    #[error("travel limits must be finite numbers of metres, got {0:?},{1:?}")]
    NotFinite(f64, f64),
    #[error("the lower travel limit ({0:?} m) must be below the upper one ({1:?} m)")]
    Inverted(f64, f64),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TravelLimits {
    pub min_m: f64,
    pub max_m: f64,
}

impl TravelLimits {
    /// `MIN_M,MAX_M`, both finite, the minimum below the maximum.
    pub fn new(min_m: f64, max_m: f64) -> Result<TravelLimits, BadTravelLimits> {
        if !(min_m.is_finite() && max_m.is_finite()) {
            return Err(BadTravelLimits::NotFinite(min_m, max_m));
        }
        if min_m >= max_m {
            return Err(BadTravelLimits::Inverted(min_m, max_m));
        }
        Ok(TravelLimits { min_m, max_m })
    }

    /// Why a drive in direction `sign` (+1 forward, -1 reverse) from `position_m`, for
    /// `distance_m` if it has a distance goal, is refused; `None` if it may go.
    pub fn refusal(&self, position_m: f64, sign: f64, distance_m: Option<f64>) -> Option<String> {
        let (limit, name, at) = if sign > 0.0 {
            (self.max_m, "upper", position_m >= self.max_m - AT_LIMIT_M)
        } else {
            (self.min_m, "lower", position_m <= self.min_m + AT_LIMIT_M)
        };
        let direction = if sign > 0.0 { "forward" } else { "in reverse" };
        if at {
            return Some(format!(
                "at {position_m:.3} m the robot is at its {name} travel limit ({limit} m): it cannot drive {direction}"
            ));
        }
        let end = distance_m.map(|d| position_m + sign * d)?;
        let beyond = if sign > 0.0 { end > limit } else { end < limit };
        beyond.then(|| {
            format!("driving to {end:.3} m would pass the {name} travel limit ({limit:?} m)")
        })
    }

    /// Metres from `position_m` to the limit ahead when driving in direction `sign`.
    pub fn room_m(&self, position_m: f64, sign: f64) -> f64 {
        if sign > 0.0 {
            self.max_m - position_m
        } else {
            position_m - self.min_m
        }
    }

    /// Whether a robot at `position_m` moving at `speed_m_s` (signed) in drive
    /// direction `sign` must cut the drive now so that its coast (`coast_s`) ends at
    /// the limit.
    pub fn must_stop(&self, position_m: f64, sign: f64, speed_m_s: f64, coast_s: f64) -> bool {
        let coast = (sign * speed_m_s).max(0.0) * coast_s;
        if sign > 0.0 {
            position_m + coast >= self.max_m - STOP_SHORT_M
        } else {
            position_m - coast <= self.min_m + STOP_SHORT_M
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_must_be_finite_and_ordered() {
        assert!(TravelLimits::new(-0.5, 2.0).is_ok());
        let inverted = TravelLimits::new(1.0, 1.0).unwrap_err();
        assert_eq!(inverted, BadTravelLimits::Inverted(1.0, 1.0));
        assert!(inverted.to_string().contains("below"));
        let not_finite = TravelLimits::new(f64::NAN, 1.0).unwrap_err();
        assert!(not_finite.to_string().contains("finite"));
    }

    #[test]
    fn at_a_limit_only_the_way_back_is_open() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        assert!(fence.refusal(2.0, 1.0, None).unwrap().contains("upper"));
        assert_eq!(fence.refusal(2.0, -1.0, None), None);
        assert!(fence.refusal(-0.5, -1.0, None).unwrap().contains("lower"));
        assert_eq!(fence.refusal(-0.5, 1.0, None), None);
        // Outside (pushed past by a load) it may still come back.
        assert_eq!(fence.refusal(2.3, -1.0, Some(0.5)), None);
    }

    #[test]
    fn a_distance_goal_past_a_limit_is_refused_and_one_inside_is_not() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        assert!(fence
            .refusal(1.0, 1.0, Some(1.5))
            .unwrap()
            .contains("2.500"));
        assert_eq!(fence.refusal(1.0, 1.0, Some(0.9)), None);
        assert!(fence.refusal(0.0, -1.0, Some(0.6)).is_some());
    }

    #[test]
    fn within_2_cm_of_a_limit_is_at_it_and_further_inside_is_free() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        assert!(fence.refusal(1.985, 1.0, None).is_some());
        assert_eq!(fence.refusal(1.97, 1.0, None), None);
        assert!(fence.refusal(-0.485, -1.0, None).is_some());
        assert_eq!(fence.refusal(-0.47, -1.0, None), None);
        // Far from the lower limit, reverse is open whatever the limit's sign.
        assert_eq!(fence.refusal(-0.1, -1.0, None), None);
    }

    #[test]
    fn a_refusal_names_the_way_that_is_closed() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        let forward = fence.refusal(2.0, 1.0, None).unwrap();
        assert!(forward.ends_with("cannot drive forward"), "{forward}");
        let reverse = fence.refusal(-0.5, -1.0, None).unwrap();
        assert!(reverse.ends_with("cannot drive in reverse"), "{reverse}");
    }

    #[test]
    fn a_goal_that_ends_on_a_limit_may_go() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        assert_eq!(fence.refusal(1.0, 1.0, Some(1.0)), None);
        assert_eq!(fence.refusal(0.5, -1.0, Some(1.0)), None);
        assert!(fence.refusal(0.5, -1.0, Some(1.25)).is_some());
    }

    #[test]
    fn the_room_ahead_is_the_distance_to_the_limit_in_the_drive_direction() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        assert!((fence.room_m(1.5, 1.0) - 0.5).abs() < 1e-12);
        assert!((fence.room_m(1.5, -1.0) - 2.0).abs() < 1e-12);
        // Pushed past a limit: no room, and a negative figure says how far past.
        assert!((fence.room_m(2.25, 1.0) + 0.25).abs() < 1e-12);
        assert!((fence.room_m(-0.75, -1.0) + 0.25).abs() < 1e-12);
    }

    #[test]
    fn the_drive_is_cut_a_coast_before_the_limit() {
        let fence = TravelLimits::new(-0.5, 2.0).unwrap();
        // 0.05 m/s coasting 0.2 s: 1 cm.
        assert!(!fence.must_stop(1.98, 1.0, 0.05, 0.2));
        assert!(fence.must_stop(1.986, 1.0, 0.05, 0.2));
        assert!(fence.must_stop(-0.49, -1.0, -0.05, 0.2));
        assert!(!fence.must_stop(-0.48, -1.0, -0.05, 0.2));
        assert!(!fence.must_stop(1.5, -1.0, -0.05, 0.2));
        assert!(!fence.must_stop(-0.49, 1.0, 0.05, 0.2));
    }
}
