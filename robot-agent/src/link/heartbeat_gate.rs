//! Which heartbeats reach the watchdogs.
//!
//! Every beat that gets through is handed to every robot of the process: in a fleet of
//! a thousand, a thousand locks and clock updates on Zenoh's receiving thread, the
//! thread that also carries the robots' commands. A station that beats far faster than
//! its 10 Hz (a script gone wrong), or a flood of beats under made-up station ids (on a
//! network without access control), would keep that thread busy and a stop would wait
//! behind it. So a station's beat is taken at most every [`MIN_INTERVAL`], and all
//! stations' together at most [`BUDGET_PER_S`] a second; the rest are dropped before
//! they are decoded. Dropping beats can only make a robot fail safe, never keep one
//! driving: the watchdog stops a robot whose commanding station it has not heard.

use std::collections::HashMap;
use std::time::Duration;

/// A station's beats closer together than this are dropped: five times its rate.
pub const MIN_INTERVAL: Duration = Duration::from_millis(20);
/// Beats taken a second over all stations: fifty stations at 10 Hz, twice over.
pub const BUDGET_PER_S: u32 = 1000;
/// Stations whose last beat is remembered; the one heard longest ago makes room.
const MAX_STATIONS: usize = 64;

#[derive(Debug, Default)]
pub struct HeartbeatGate {
    last_taken: HashMap<String, Duration>,
    /// The second the budget is counted in, and what of it was taken.
    second: u64,
    taken_this_second: u32,
    dropped: u64,
}

impl HeartbeatGate {
    /// Whether a beat of `station` arriving at `now` (agent time) goes on to the
    /// watchdogs.
    pub fn admit(&mut self, station: &str, now: Duration) -> bool {
        let second = now.as_secs();
        if second != self.second {
            self.second = second;
            self.taken_this_second = 0;
        }
        let too_soon = self
            .last_taken
            .get(station)
            .is_some_and(|last| now.saturating_sub(*last) < MIN_INTERVAL);
        if too_soon || self.taken_this_second >= BUDGET_PER_S {
            self.dropped += 1;
            return false;
        }
        super::station_clock::make_room(&mut self.last_taken, station, MAX_STATIONS, |last| *last);
        self.last_taken.insert(station.to_owned(), now);
        self.taken_this_second += 1;
        true
    }

    /// Beats dropped since start.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    #[test]
    fn a_station_beating_at_its_rate_is_never_dropped() {
        let mut gate = HeartbeatGate::default();
        for i in 0..600 {
            assert!(gate.admit("gs-1", MS(100 * i)), "beat {i}");
            assert!(
                gate.admit("gs-2", MS(100 * i + 3)),
                "beat {i} of the second"
            );
        }
        assert_eq!(gate.dropped(), 0);
    }

    #[test]
    fn a_station_beating_too_fast_is_taken_every_interval() {
        let mut gate = HeartbeatGate::default();
        // 1 kHz for a second: one beat in twenty is taken.
        let taken = (0..1000).filter(|i| gate.admit("gs-1", MS(*i))).count();
        assert_eq!(taken, 50);
        assert_eq!(gate.dropped(), 950);
        // Another station beating meanwhile is not held back by it.
        assert!(gate.admit("gs-2", MS(1000)));
    }

    #[test]
    fn beats_under_ever_new_ids_stop_at_the_budget_and_its_second_renews_it() {
        let mut gate = HeartbeatGate::default();
        let taken = (0..5000)
            .filter(|i| gate.admit(&format!("forged-{i}"), MS(0) + Duration::from_micros(*i)))
            .count();
        assert_eq!(taken, BUDGET_PER_S as usize);
        // The table stays bounded however many ids it saw.
        assert!(gate.last_taken.len() <= MAX_STATIONS);
        // The next second, a real station's beat is taken again.
        assert!(gate.admit("gs-1", MS(1000)));
    }

    #[test]
    fn a_station_evicted_by_others_is_taken_again() {
        let mut gate = HeartbeatGate::default();
        assert!(gate.admit("gs-1", MS(0)));
        for i in 0..MAX_STATIONS {
            let at = Duration::from_micros(1 + i as u64);
            assert!(gate.admit(&format!("other-{i}"), at));
        }
        // gs-1 was heard longest ago and made room: its next beat, however soon, is
        // taken (an evicted station is never shut out), where another's is not.
        assert!(gate.admit("gs-1", MS(10)));
        assert!(!gate.admit("other-5", MS(10)));
    }
}
