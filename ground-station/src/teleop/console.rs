//! What the console knows and shows: the robots the station advertises, each one's
//! latest state, its last 30 s of speed and drive frequency, its last events; the link;
//! what this console is doing. Fed by the link and the keys; pure, so the view can be
//! tested on a known state.

use super::keys::Heading;
use proto::{Event, State};
use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

/// How far back the sparklines reach.
pub const HISTORY: Duration = Duration::from_secs(30);
/// Events kept per robot for the panel.
pub const EVENTS_KEPT: usize = 20;
/// Robots the console follows at most (the station's own cap).
pub const MAX_ROBOTS: usize = crate::fleet::MAX_ROBOTS;

/// The speed steps of `q`/`z`.
pub const SPEED_STEP: f64 = 0.1;

/// One robot as the console sees it.
#[derive(Debug, Clone, Default)]
pub struct Robot {
    pub state: Option<State>,
    /// Console time of the last state.
    pub state_at: Option<Duration>,
    /// (console time, chassis speed m/s, drive frequency Hz), oldest first.
    pub history: VecDeque<(Duration, f64, f64)>,
    pub events: VecDeque<Event>,
    /// Its agent in one line, as it told the station.
    pub about: Option<String>,
}

/// The station link as the console shows it.
#[derive(Debug, Clone, PartialEq)]
pub enum Link {
    Connecting,
    Up,
    /// Lost: why, and when the next attempt is (console time).
    Down {
        error: String,
        retry_at: Duration,
    },
}

/// Everything on screen.
#[derive(Debug, Clone)]
pub struct Console {
    pub station: String,
    pub robots: BTreeMap<String, Robot>,
    pub selected: Option<String>,
    /// The speed a drive key asks for, 0.1 to 1.
    pub speed: f64,
    /// Where this console drives the selected robot now.
    pub heading: Option<Heading>,
    pub latch: bool,
    pub link: Link,
    /// `Some(false)` for a viewer token: watching only.
    pub may_drive: Option<bool>,
    pub help: bool,
    /// The last thing worth saying (a refusal, an error from the station).
    pub notice: Option<String>,
}

impl Console {
    pub fn new(station: &str, wanted: Option<&str>, latch: bool) -> Console {
        Console {
            station: station.to_owned(),
            robots: BTreeMap::new(),
            selected: wanted.map(str::to_owned),
            speed: 0.5,
            heading: None,
            latch,
            link: Link::Connecting,
            may_drive: None,
            help: false,
            notice: None,
        }
    }

    /// The station advertised `robot`.
    pub fn appeared(&mut self, robot: &str) {
        if self.robots.len() < MAX_ROBOTS || self.robots.contains_key(robot) {
            self.robots.entry(robot.to_owned()).or_default();
        }
        if self.selected.is_none() {
            self.selected = Some(robot.to_owned());
        }
    }

    /// The station no longer advertises `robot` (offline): kept, shown as gone.
    pub fn left(&mut self, robot: &str) {
        if let Some(r) = self.robots.get_mut(robot) {
            r.state_at = None;
        }
    }

    pub fn state(&mut self, robot: &str, state: State, now: Duration) {
        let Some(r) = self.robots.get_mut(robot) else {
            return;
        };
        r.history
            .push_back((now, state.chassis_velocity_m_s, state.drive_freq_hz));
        while r
            .history
            .front()
            .is_some_and(|(t, _, _)| now.saturating_sub(*t) > HISTORY)
        {
            r.history.pop_front();
        }
        r.state = Some(state);
        r.state_at = Some(now);
    }

    /// What `robot`'s agent is, in one line.
    pub fn about(&mut self, robot: &str, line: String) {
        if let Some(r) = self.robots.get_mut(robot) {
            r.about = Some(line);
        }
    }

    pub fn event(&mut self, robot: &str, event: Event) {
        let Some(r) = self.robots.get_mut(robot) else {
            return;
        };
        if r.events.len() == EVENTS_KEPT {
            r.events.pop_front();
        }
        r.events.push_back(event);
    }

    pub fn selected_robot(&self) -> Option<(&str, &Robot)> {
        let id = self.selected.as_deref()?;
        self.robots.get(id).map(|r| (id, r))
    }

    /// The next (`step` 1) or previous (-1) robot after the selected one, wrapping.
    pub fn cycle(&mut self, step: isize) {
        let ids: Vec<&String> = self.robots.keys().collect();
        if ids.is_empty() {
            return;
        }
        let at = self
            .selected
            .as_ref()
            .and_then(|s| ids.iter().position(|id| *id == s));
        let n = ids.len() as isize;
        let next = match at {
            Some(i) => (i as isize + step).rem_euclid(n),
            None => 0,
        };
        self.selected = Some(ids[next as usize].clone());
    }

    /// `q` (+1) or `z` (-1): the speed by 10 %, within 0.1 and 1.
    pub fn step_speed(&mut self, sign: f64) {
        let stepped = ((self.speed + sign * SPEED_STEP) * 10.0).round() / 10.0;
        self.speed = stepped.clamp(SPEED_STEP, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_keeps_30_s_and_robots_cycle_both_ways() {
        let mut console = Console::new("gs", None, false);
        for id in ["r2", "r1", "r3"] {
            console.appeared(id);
        }
        assert_eq!(
            console.selected.as_deref(),
            Some("r2"),
            "the first to appear"
        );
        console.cycle(1);
        assert_eq!(console.selected.as_deref(), Some("r3"));
        console.cycle(1);
        assert_eq!(console.selected.as_deref(), Some("r1"), "wraps");
        console.cycle(-1);
        assert_eq!(console.selected.as_deref(), Some("r3"));
        for s in 0..=40 {
            console.state("r3", State::default(), Duration::from_secs(s));
        }
        let history = &console.robots["r3"].history;
        assert_eq!(history.front().unwrap().0, Duration::from_secs(10));
        assert_eq!(history.len(), 31);
    }

    #[test]
    fn speed_steps_by_a_tenth_within_bounds() {
        let mut console = Console::new("gs", None, false);
        for _ in 0..20 {
            console.step_speed(1.0);
        }
        assert_eq!(console.speed, 1.0);
        for _ in 0..20 {
            console.step_speed(-1.0);
        }
        assert_eq!(console.speed, 0.1);
        console.step_speed(1.0);
        assert_eq!(console.speed, 0.2);
    }
}
