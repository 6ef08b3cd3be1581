//! The heartbeat watchdog: a robot obeys the station that sent its last accepted command
//! and stops when that station has been silent for the failsafe timeout.
//!
//! Only the commanding station's beats matter, so only its are kept: however many
//! stations (or forgers) beat, the watchdog holds one id and one time (and the bounded
//! table of station clocks that tells a late command, which every robot of the
//! process shares: they all hear the same beats).

use super::StationClocks;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

#[derive(Debug)]
pub struct Watchdog {
    timeout: Duration,
    /// The commanding station and when it was last heard from.
    commander: Option<(String, Duration)>,
    /// The stations' clocks, to tell a late command: one table for the process, which
    /// a heartbeat updates once, not once per robot.
    clocks: Arc<Mutex<StationClocks>>,
}

impl Watchdog {
    /// A watchdog with a clocks table of its own.
    pub fn new(timeout: Duration) -> Self {
        Watchdog::sharing(timeout, Arc::default())
    }

    /// A watchdog reading the process's `clocks`.
    pub fn sharing(timeout: Duration, clocks: Arc<Mutex<StationClocks>>) -> Self {
        Watchdog {
            timeout,
            commander: None,
            clocks,
        }
    }

    /// The stations' clocks (the process's, if shared).
    pub fn clocks(&self) -> MutexGuard<'_, StationClocks> {
        super::lock(&self.clocks)
    }

    /// A heartbeat from `station` arrived at `now`.
    pub fn heard(&mut self, station: &str, now: Duration) {
        if let Some((commander, last)) = &mut self.commander {
            if commander == station {
                *last = now;
            }
        }
    }

    /// `station` sent an accepted command: it commands from now on (a command counts
    /// as a sign of life).
    pub fn commanded_by(&mut self, station: &str, now: Duration) {
        match &mut self.commander {
            Some((commander, last)) if commander == station => *last = now,
            _ => self.commander = Some((station.to_owned(), now)),
        }
    }

    /// When the commanding station was last heard from (agent time).
    pub fn commander_heard(&self) -> Option<Duration> {
        self.commander.as_ref().map(|(_, last)| *last)
    }

    pub fn commander(&self) -> Option<&str> {
        self.commander.as_ref().map(|(station, _)| station.as_str())
    }

    /// The commanding station, if it has been silent longer than the timeout at `now`.
    pub fn silent_commander(&self, now: Duration) -> Option<(&str, Duration)> {
        let (station, last) = self.commander.as_ref()?;
        let silence = now.saturating_sub(*last);
        (silence > self.timeout).then_some((station.as_str(), silence))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    #[test]
    fn watchdogs_sharing_the_clocks_see_a_beat_recorded_once() {
        let clocks = Arc::new(Mutex::new(StationClocks::default()));
        let a = Watchdog::sharing(MS(500), clocks.clone());
        let b = Watchdog::sharing(MS(500), clocks.clone());
        let alone = Watchdog::new(MS(500));
        clocks.lock().unwrap().heard("gs", 1_000_000_000, MS(100));
        // A command the station stamped at its 1.0 s, arriving 300 ms later.
        assert_eq!(a.clocks().age("gs", 1_000_000_000, MS(400)), Some(MS(300)));
        assert_eq!(b.clocks().age("gs", 1_000_000_000, MS(400)), Some(MS(300)));
        assert_eq!(alone.clocks().age("gs", 1_000_000_000, MS(400)), None);
    }

    #[test]
    fn only_the_commanding_station_matters() {
        let mut w = Watchdog::new(MS(500));
        w.heard("a", MS(0));
        assert!(
            w.silent_commander(MS(10_000)).is_none(),
            "nobody commands yet"
        );
        w.commanded_by("a", MS(100));
        w.heard("b", MS(550));
        w.heard("a", MS(500));
        assert_eq!(w.commander_heard(), Some(MS(500)), "b's beat is not a's");
        assert!(w.silent_commander(MS(1000)).is_none());
        let (station, silence) = w.silent_commander(MS(1001)).unwrap();
        assert_eq!((station, silence), ("a", MS(501)));
        // Station b takes over and keeps beating.
        w.commanded_by("b", MS(1100));
        w.heard("b", MS(1500));
        assert!(w.silent_commander(MS(1900)).is_none());
        assert_eq!(w.commander(), Some("b"));
    }
}
