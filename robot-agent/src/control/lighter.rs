//! A load dropped, seen at once: at the same drive the chassis suddenly goes much
//! faster than it did while the ground held.
//!
//! The back-slip guard alone learns of a lighter load only by probing past its old
//! ceiling, and under a heavy load that probe is slow on purpose (the boundary there
//! is a knife-edge). But dropping a load doubles the speed at the same drive frequency
//! within a revolution, where better ground hardly changes it (PV → tarmac towing
//! 40 %: +5 %). Only buckets without back-slip count, on both sides: the speed coming
//! back after a slip ends is no lighter load.

use std::collections::VecDeque;

/// The recent buckets must each be this much faster than the ones before.
const JUMP: f64 = 1.5;
/// How many recent buckets (0.1 s each) must show it.
const RECENT: usize = 2;
/// How many buckets before them may set the speed they are held against, and how many
/// of those must have been without back-slip.
const BASELINE: usize = 8;
const BASELINE_CLEAN: usize = 2;
/// The recent buckets with the drive within this, the ones before at no lower a drive
/// than this under them: at a higher frequency the speed is higher anyway.
const SPAN_HZ: f64 = 0.3;
/// Slower than this the buckets are not compared: a bucket's noise is some 0.3 mm/s
/// (the idler's 2 mm/s over 50 samples), and a robot standing or creeping would read
/// its noise as a jump. Towing 80 % of its stall force a robot goes 21 mm/s.
const MIN_SPEED_M_S: f64 = 0.005;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Seen {
    speed_m_s: f64,
    clean: bool,
    drive_hz: f64,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct LighterLoad {
    seen: VecDeque<Seen>,
}

impl LighterLoad {
    /// One bucket's speed and back-slip `ratio`, clean under `clean_below`, with the
    /// drive at `drive_hz`: whether the load just got lighter.
    pub fn observe(&mut self, speed_m_s: f64, ratio: f64, clean_below: f64, drive_hz: f64) -> bool {
        if self.seen.len() == RECENT + BASELINE {
            self.seen.pop_front();
        }
        self.seen.push_back(Seen {
            speed_m_s,
            clean: ratio < clean_below,
            drive_hz,
        });
        if self.lighter() {
            // Each drop is told once.
            self.seen.clear();
            return true;
        }
        false
    }

    pub fn reset(&mut self) {
        self.seen.clear();
    }

    fn lighter(&self) -> bool {
        let Some(split) = self.seen.len().checked_sub(RECENT) else {
            return false;
        };
        let recent = self.seen.range(split..);
        let (low, high) = recent
            .clone()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| {
                (l.min(s.drive_hz), h.max(s.drive_hz))
            });
        if high - low > SPAN_HZ {
            return false;
        }
        // Below the boundary the speed rises with the drive: buckets at a higher drive
        // went faster than these would have under the same load, so they count too.
        let before: Vec<f64> = self
            .seen
            .range(..split)
            .filter(|s| s.clean && s.drive_hz >= low - SPAN_HZ)
            .map(|s| s.speed_m_s)
            .collect();
        if before.len() < BASELINE_CLEAN {
            return false;
        }
        let before = before.iter().sum::<f64>() / before.len() as f64;
        before > MIN_SPEED_M_S
            && recent
                .clone()
                .all(|s| s.clean && s.speed_m_s > JUMP * before)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLEAN: f64 = 0.005;

    fn feed(watch: &mut LighterLoad, buckets: &[(f64, f64, f64)]) -> Vec<bool> {
        buckets
            .iter()
            .map(|&(speed, ratio, hz)| watch.observe(speed, ratio, CLEAN, hz))
            .collect()
    }

    #[test]
    fn twice_the_speed_at_the_same_drive_is_a_lighter_load_told_once() {
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.021, 0.0, 10.0); 5];
        buckets.extend([(0.045, 0.0, 10.0); 4]);
        let told = feed(&mut watch, &buckets);
        assert_eq!(told.iter().filter(|t| **t).count(), 1, "{told:?}");
        assert!(told[6], "not told on the second fast bucket: {told:?}");
    }

    #[test]
    fn the_speed_coming_back_after_a_slip_is_not_a_lighter_load() {
        let mut watch = LighterLoad::default();
        // Slipping: slow, with back-slip; then the ground holds at the same drive.
        let mut buckets = vec![(0.021, 0.0, 10.2); 2];
        buckets.extend([(0.005, 0.08, 10.1); 4]);
        buckets.extend([(0.021, 0.0, 10.1); 4]);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
    }

    #[test]
    fn faster_at_a_higher_drive_or_a_little_faster_is_no_lighter_load() {
        let mut watch = LighterLoad::default();
        // The drive climbing a hertz: faster, but it is the drive.
        let climbing: Vec<_> = (0..10)
            .map(|i| (0.02 + 0.004 * f64::from(i), 0.0, 10.0 + 0.1 * f64::from(i)))
            .collect();
        assert!(feed(&mut watch, &climbing).iter().all(|t| !t));
        // Better ground at the same drive: a few per cent.
        let mut better = vec![(0.060, 0.0, 14.0); 5];
        better.extend([(0.066, 0.0, 14.0); 5]);
        assert!(feed(&mut watch, &better).iter().all(|t| !t));
    }

    #[test]
    fn the_drive_moving_under_the_fast_buckets_is_no_lighter_load() {
        let mut watch = LighterLoad::default();
        // The drive ramping 0.8 Hz a bucket: the speed doubles, but by the drive.
        let mut buckets = vec![(0.021, 0.0, 10.0); 5];
        buckets.extend([(0.045, 0.0, 10.0), (0.09, 0.0, 10.8)]);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
    }

    #[test]
    fn it_takes_two_clean_buckets_within_the_last_second_to_set_the_bar() {
        let jump = [(0.045, 0.0, 10.0); 2];
        // One clean bucket before: not enough.
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.021, 0.0, 10.0), (0.005, 0.08, 10.0)];
        buckets.extend(jump);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
        // Two: told.
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.021, 0.0, 10.0); 2];
        buckets.extend(jump);
        assert!(feed(&mut watch, &buckets)[3]);
        // Two, but more than a second before, eight slipping buckets since: not told.
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.021, 0.0, 10.0); 2];
        buckets.extend([(0.005, 0.08, 10.0); 8]);
        buckets.extend(jump);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
        // And none after a reset.
        let mut watch = LighterLoad::default();
        feed(&mut watch, &[(0.021, 0.0, 10.0); 4]);
        watch.reset();
        assert!(feed(&mut watch, &jump).iter().all(|t| !t));
    }

    #[test]
    fn a_robot_standing_or_creeping_reads_no_lighter_load_in_its_noise() {
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.0002, 0.0, 0.0); 5];
        buckets.extend([(0.0009, 0.0, 0.0); 3]);
        buckets.extend([(0.003, 0.0, 4.0); 5]);
        buckets.extend([(0.0049, 0.0, 4.0); 3]);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
    }

    #[test]
    fn fast_buckets_that_slip_back_are_no_lighter_load() {
        let mut watch = LighterLoad::default();
        let mut buckets = vec![(0.021, 0.0, 10.0); 5];
        buckets.extend([(0.045, 0.03, 10.0); 4]);
        assert!(feed(&mut watch, &buckets).iter().all(|t| !t));
    }
}
