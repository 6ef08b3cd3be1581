//! The heartbeat watchdog: a robot obeys the station that sent its last accepted command
//! and stops when that station has been silent for the failsafe timeout.

use std::collections::HashMap;
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct Watchdog {
    timeout: Duration,
    commander: Option<String>,
    last_heard: HashMap<String, Duration>,
}

impl Watchdog {
    pub fn new(timeout: Duration) -> Self {
        Watchdog {
            timeout,
            commander: None,
            last_heard: HashMap::new(),
        }
    }

    /// A heartbeat from `station` arrived at `now`.
    pub fn heard(&mut self, station: &str, now: Duration) {
        match self.last_heard.get_mut(station) {
            Some(last) => *last = now,
            None => {
                self.last_heard.insert(station.to_owned(), now);
            }
        }
    }

    /// `station` sent an accepted command: it commands from now on (a command counts
    /// as a sign of life).
    pub fn commanded_by(&mut self, station: &str, now: Duration) {
        self.commander = Some(station.to_owned());
        self.heard(station, now);
    }

    pub fn commander(&self) -> Option<&str> {
        self.commander.as_deref()
    }

    /// The commanding station, if it has been silent longer than the timeout at `now`.
    pub fn silent_commander(&self, now: Duration) -> Option<(&str, Duration)> {
        let station = self.commander.as_deref()?;
        let last = self.last_heard.get(station).copied().unwrap_or_default();
        let silence = now.saturating_sub(last);
        (silence > self.timeout).then_some((station, silence))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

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
