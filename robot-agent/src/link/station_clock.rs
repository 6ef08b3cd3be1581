//! How late a command arrives, from the stations' own heartbeats.
//!
//! A command queued behind a stalled link reaches the robot after the station has given
//! up on it (504 to the operator); carried out then, it would drive a robot nobody is
//! driving. Station and robot clocks differ, so the robot learns each station's offset:
//! for every heartbeat, its local arrival time minus the station's `t_ns`. The smallest
//! of the recent ones is the clock offset plus the shortest transit; a command's age is
//! its local arrival minus (`sent_unix_ns` + that offset). During a stall the late
//! beats only raise recent offsets, so the minimum still holds the link's true delay.

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

/// Heartbeats per station the minimum is taken over (10 s at 10 Hz): short enough to
/// follow clock drift, long enough to outlast a stall.
const WINDOW: usize = 100;
/// Stations whose clocks are kept; the one heard from longest ago makes room.
const MAX_STATIONS: usize = 16;

#[derive(Debug, Default)]
struct Offsets {
    recent: VecDeque<i128>,
    last_heard: Duration,
}

#[derive(Debug, Default)]
pub struct StationClocks {
    stations: HashMap<String, Offsets>,
}

impl StationClocks {
    /// A heartbeat stamped `station_t_ns` by `station` arrived at local time `now`.
    pub fn heard(&mut self, station: &str, station_t_ns: u64, now: Duration) {
        make_room(&mut self.stations, station, MAX_STATIONS, |o| o.last_heard);
        let offsets = self.stations.entry(station.to_owned()).or_default();
        if offsets.recent.len() == WINDOW {
            offsets.recent.pop_front();
        }
        offsets
            .recent
            .push_back(now.as_nanos() as i128 - i128::from(station_t_ns));
        offsets.last_heard = now;
    }

    /// How long ago `station` sent a command stamped `sent_unix_ns`, if its clock is
    /// known (it has beaten) and the stamp is given.
    pub fn age(&self, station: &str, sent_unix_ns: u64, now: Duration) -> Option<Duration> {
        if sent_unix_ns == 0 {
            return None;
        }
        let offset = self.stations.get(station)?.recent.iter().min()?;
        let age = now.as_nanos() as i128 - (i128::from(sent_unix_ns) + offset);
        Some(Duration::from_nanos(
            u64::try_from(age.max(0)).unwrap_or(u64::MAX),
        ))
    }
}

/// Makes room for `station` in `table`, which holds at most `max`: if it is new and the
/// table full, the station heard from longest ago goes.
pub(super) fn make_room<V>(
    table: &mut HashMap<String, V>,
    station: &str,
    max: usize,
    last_heard: impl Fn(&V) -> Duration,
) {
    if table.contains_key(station) || table.len() < max {
        return;
    }
    let oldest = table
        .iter()
        .min_by_key(|(_, value)| last_heard(value))
        .map(|(id, _)| id.clone());
    if let Some(oldest) = oldest {
        table.remove(&oldest);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;
    /// The station's clock runs this far ahead of the robot's (1.7e9 s after the epoch).
    const STATION_EPOCH_NS: u64 = 1_700_000_000_000_000_000;

    fn station_ns(local: Duration) -> u64 {
        STATION_EPOCH_NS + local.as_nanos() as u64
    }

    #[test]
    fn a_command_late_by_a_stall_is_seen_as_late() {
        let mut clocks = StationClocks::default();
        // Beats every 100 ms, 2 ms in transit.
        for i in 0..50 {
            let sent = MS(i * 100);
            clocks.heard("gs", station_ns(sent), sent + MS(2));
        }
        let fresh = clocks.age("gs", station_ns(MS(5000)), MS(5003)).unwrap();
        assert!(fresh <= MS(2), "{fresh:?}");
        // A 2 s stall: beats and a command queue up and arrive together at 7.0 s.
        for i in 50..70 {
            clocks.heard("gs", station_ns(MS(i * 100)), MS(7000));
        }
        let stale = clocks.age("gs", station_ns(MS(5600)), MS(7001)).unwrap();
        assert!(stale >= MS(1390), "{stale:?}");
        assert_eq!(clocks.age("other", station_ns(MS(0)), MS(1)), None);
        assert_eq!(clocks.age("gs", 0, MS(1)), None);
    }

    #[test]
    fn the_table_of_stations_is_bounded() {
        let mut clocks = StationClocks::default();
        for i in 0..1000u64 {
            clocks.heard(&format!("s{i}"), 1, MS(i));
        }
        assert_eq!(clocks.stations.len(), MAX_STATIONS);
        assert!(clocks.stations.contains_key("s999"));
    }
}
