//! Each live robot's share of the ingest queue. The queue is bounded (65,536), and a
//! robot whose key the ACL vouches for may still publish its states as fast as its
//! link carries them (a bug, a compromised robot computer): past what the ingest thread
//! takes in, the queue fills and every other robot's states are dropped with its. No
//! agent publishes more than [`proto::MAX_TELEMETRY_HZ`] states a second, so a robot's
//! states past twice that (a second's worth at once, then that rate) are dropped here,
//! in the subscriber's callback, before the queue, and counted.

use crate::api::{BucketConfig, TokenBucket};
use compact_str::CompactString;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// States a second one robot may have taken in.
pub const MAX_STATES_PER_S: f64 = 2.0 * proto::MAX_TELEMETRY_HZ;
/// Robots whose rate is followed at once; past it the table starts afresh (every robot
/// then has its full second again), so it never grows with the ids an outsider makes.
const MAX_FOLLOWED: usize = 2 * crate::fleet::MAX_ROBOTS;

/// The per-robot caps, shared by the state subscriber's callbacks.
#[derive(Debug)]
pub struct StateRate {
    /// A robot's bucket: `per_robot_s` states a second, as many at once.
    per_robot: BucketConfig,
    robots: Mutex<HashMap<CompactString, TokenBucket, foldhash::fast::RandomState>>,
    dropped: AtomicU64,
}

impl Default for StateRate {
    fn default() -> StateRate {
        StateRate::new(MAX_STATES_PER_S)
    }
}

impl StateRate {
    /// A cap of `per_robot_s` states a second (a station's is [`MAX_STATES_PER_S`];
    /// tests that stand one robot in for a fleet's traffic raise it).
    pub fn new(per_robot_s: f64) -> StateRate {
        StateRate {
            per_robot: BucketConfig {
                per_second: per_robot_s,
                burst: per_robot_s,
            },
            robots: Mutex::default(),
            dropped: AtomicU64::new(0),
        }
    }

    /// Whether `robot`'s state arriving `now` is taken in; if not, it is counted.
    pub fn admit(&self, robot: &str, now: Instant) -> bool {
        let admitted = {
            let mut robots = self.robots.lock().unwrap_or_else(|p| p.into_inner());
            match robots.get_mut(robot) {
                Some(bucket) => bucket.take(now),
                // A robot's first state: a full bucket (the key is copied only here,
                // not for every state).
                None => {
                    if robots.len() >= MAX_FOLLOWED {
                        robots.clear();
                    }
                    let mut bucket = self.per_robot.full_bucket();
                    let taken = bucket.take(now);
                    robots.insert(robot.into(), bucket);
                    taken
                }
            }
        };
        if !admitted {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
        admitted
    }

    /// States dropped for coming faster than [`MAX_STATES_PER_S`], since start.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_robot_gets_a_seconds_worth_at_once_then_the_rate_and_others_are_untouched() {
        let rate = StateRate::default();
        let t0 = Instant::now();
        let burst = MAX_STATES_PER_S as usize;
        let taken = (0..burst + 500).filter(|_| rate.admit("flood", t0)).count();
        assert_eq!(taken, burst);
        assert_eq!(rate.dropped(), 500);
        // Another robot still has its own second.
        assert!(rate.admit("r1", t0));
        // 10 ms later the flood has earned 20 more, no more.
        let later = t0 + Duration::from_millis(10);
        let taken = (0..100).filter(|_| rate.admit("flood", later)).count();
        assert_eq!(taken, (MAX_STATES_PER_S / 100.0) as usize);
        // A robot at the agents' fastest rate is never refused.
        let steady = StateRate::default();
        let period = Duration::from_secs_f64(1.0 / proto::MAX_TELEMETRY_HZ);
        assert!((0..10_000).all(|i| steady.admit("r1", t0 + period * i)));
        assert_eq!(steady.dropped(), 0);
    }

    #[test]
    fn the_table_starts_afresh_rather_than_grow() {
        let rate = StateRate::default();
        let t0 = Instant::now();
        for i in 0..MAX_FOLLOWED + 10 {
            assert!(rate.admit(&format!("r{i}"), t0));
        }
        let robots = rate.robots.lock().unwrap();
        assert!(robots.len() <= MAX_FOLLOWED, "{}", robots.len());
    }
}
