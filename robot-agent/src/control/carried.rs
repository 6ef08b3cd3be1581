//! A robot that rolls on with its drive off: carried by a load or a slope the way its
//! clutches roll freely. The clutches switch only at a standstill and the vibration
//! drive pushes only the way they roll, so nothing on board can stop it; the operator
//! must be told, once, loudly.

/// Slower than this, the robot is not going anywhere that matters.
const CARRIED_SPEED_M_S: f64 = 0.05;
/// A coast only slows (rolling resistance): speeding up by this with the drive off and
/// the rotor still is being pulled.
const SPEEDING_UP_M_S: f64 = 0.02;
/// And no coast lasts this long above `CARRIED_SPEED_M_S` (from full speed, 0.23 m/s,
/// it takes 1.2 s to stop on the paper's grounds).
const LONGEST_COAST_S: f64 = 5.0;

/// What is known when a robot is found to be carried away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarriedAway {
    /// Signed, m/s.
    pub speed_m_s: f64,
    /// How far it went since the drive went off (or it came to rest), m.
    pub distance_m: f64,
    pub seconds: f64,
}

/// Since the drive went off (or the robot came to rest with it off).
#[derive(Debug, Clone, Copy)]
struct Episode {
    since_s: f64,
    from_m: f64,
    slowest_m_s: f64,
    told: bool,
    told_outside: bool,
}

/// Watches for it; each episode is told once.
#[derive(Debug, Clone, Copy, Default)]
pub struct CarriedWatch {
    episode: Option<Episode>,
}

impl CarriedWatch {
    /// One control period. `idle`: the drive is off and the rotor has stopped;
    /// `speed_m_s`: the measured chassis speed. Returns the episode the moment it is
    /// to be told.
    pub fn update(
        &mut self,
        now_s: f64,
        idle: bool,
        speed_m_s: f64,
        position_m: f64,
    ) -> Option<CarriedAway> {
        let v = speed_m_s.abs();
        // At rest (under half the threshold, so that noise near it does not count) a
        // new episode may begin.
        if !idle || v < CARRIED_SPEED_M_S / 2.0 {
            self.episode = None;
            return None;
        }
        let episode = self.episode.get_or_insert(Episode {
            since_s: now_s,
            from_m: position_m,
            slowest_m_s: v,
            told: false,
            told_outside: false,
        });
        episode.slowest_m_s = episode.slowest_m_s.min(v);
        let seconds = now_s - episode.since_s;
        let pulled = v > episode.slowest_m_s + SPEEDING_UP_M_S || seconds > LONGEST_COAST_S;
        if episode.told || v < CARRIED_SPEED_M_S || !pulled {
            return None;
        }
        episode.told = true;
        Some(CarriedAway {
            speed_m_s,
            distance_m: (position_m - episode.from_m).abs(),
            seconds,
        })
    }

    /// For a robot outside its travel limits: whether to tell that it was carried past
    /// one; true once an episode, and only once it has been told to be carried away.
    pub fn first_outside(&mut self) -> bool {
        match &mut self.episode {
            Some(episode) if episode.told && !episode.told_outside => {
                episode.told_outside = true;
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds `speed(t - from_s)` every 10 ms for `seconds` from `from_s`, integrating
    /// position; the reports, at their times since `from_s`.
    fn feed(
        watch: &mut CarriedWatch,
        from_s: f64,
        seconds: f64,
        idle: bool,
        speed: impl Fn(f64) -> f64,
    ) -> Vec<(f64, CarriedAway)> {
        let mut reports = Vec::new();
        let mut x = 0.0;
        for i in 0..(seconds * 100.0).round() as usize {
            let t = i as f64 * 0.01;
            x += speed(t) * 0.01;
            if let Some(report) = watch.update(from_s + t, idle, speed(t), x) {
                reports.push((t, report));
            }
        }
        reports
    }

    #[test]
    fn speeding_up_with_the_drive_off_is_told_once() {
        let mut watch = CarriedWatch::default();
        // Left at 0.19 m/s, pulled on at 0.3 m/s²: 0.02 m/s faster after 67 ms.
        let reports = feed(&mut watch, 0.0, 3.0, true, |t| -0.19 - 0.3 * t);
        assert_eq!(reports.len(), 1, "{reports:?}");
        let (at, report) = reports[0];
        assert!((0.065..=0.075).contains(&at), "told at {at} s");
        assert!(report.speed_m_s < -0.2, "{report:?}");
        assert!(report.distance_m > 0.005, "{report:?}");
    }

    #[test]
    fn rolling_on_at_a_steady_speed_is_told_after_the_longest_coast() {
        let mut watch = CarriedWatch::default();
        // Some way along the track, off the clock's whole seconds, ticks of 7 ms.
        let (t0, x0, v) = (12.3456, 1.25, 0.1);
        let reports: Vec<_> = (0..1200)
            .filter_map(|i| {
                let t = f64::from(i) * 0.007;
                watch.update(t0 + t, true, v, x0 + v * t).map(|r| (t, r))
            })
            .collect();
        assert_eq!(reports.len(), 1, "{reports:?}");
        let (at, report) = reports[0];
        assert!(
            at > LONGEST_COAST_S && at < LONGEST_COAST_S + 0.008,
            "told at {at} s"
        );
        assert!((report.seconds - at).abs() < 1e-9, "{report:?}");
        assert!((report.distance_m - v * at).abs() < 1e-9, "{report:?}");
    }

    #[test]
    fn a_coast_a_drive_and_a_slow_creep_are_not_carried() {
        let mut watch = CarriedWatch::default();
        // A coast from full speed: rolling resistance takes 0.19 m/s² off.
        let coast = feed(&mut watch, 0.0, 3.0, true, |t| (0.23 - 0.19 * t).max(0.0));
        assert!(coast.is_empty(), "{coast:?}");
        assert!(feed(&mut watch, 3.0, 8.0, false, |t| 0.1 + 0.01 * t).is_empty());
        assert!(feed(&mut watch, 11.0, 8.0, true, |_| 0.04).is_empty());
    }

    #[test]
    fn passing_a_limit_is_told_once_and_only_while_carried() {
        let mut watch = CarriedWatch::default();
        assert!(!watch.first_outside(), "at rest: the fence's own business");
        feed(&mut watch, 0.0, 0.5, true, |_| 0.1);
        assert!(!watch.first_outside(), "not yet told to be carried");
        feed(&mut watch, 0.5, 5.0, true, |_| 0.1);
        assert!(watch.first_outside());
        assert!(!watch.first_outside());
    }

    #[test]
    fn an_episode_ends_at_rest_and_a_new_one_is_told_again() {
        let mut watch = CarriedWatch::default();
        assert_eq!(feed(&mut watch, 0.0, 6.0, true, |_| 0.1).len(), 1);
        // Dipping just under the threshold is the same episode: not told again.
        assert!(feed(&mut watch, 6.0, 0.5, true, |_| 0.04).is_empty());
        assert!(feed(&mut watch, 6.5, 6.0, true, |_| 0.1).is_empty());
        // At rest, then carried again: a new episode.
        assert!(feed(&mut watch, 12.5, 0.5, true, |_| 0.0).is_empty());
        assert_eq!(feed(&mut watch, 13.0, 6.0, true, |_| 0.1).len(), 1);
    }
}
