//! Keys (after ROS's teleop_twist_keyboard) and the deadman: a drive key holds the robot
//! moving while the terminal repeats it; no key for the deadman time stops it, unless
//! latched. Time is passed in (`now`), so tests drive it with a made-up clock.

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use std::time::Duration;

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Forward,
    Reverse,
    Stop,
    /// Every online robot, through the station's `/fleet/stop`.
    StopFleet,
    Faster,
    Slower,
    NextRobot,
    PreviousRobot,
    Help,
    Quit,
}

/// The action of `key`, if it has one. Releases are ignored (terminals rarely send them).
pub fn action(key: KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
    Some(match key.code {
        KeyCode::Char('c') if ctrl => Action::Quit,
        KeyCode::Esc => Action::Quit,
        KeyCode::Char('i') | KeyCode::Up => Action::Forward,
        KeyCode::Char(',') | KeyCode::Down => Action::Reverse,
        KeyCode::Char('k') | KeyCode::Char(' ') => Action::Stop,
        KeyCode::Char('K') => Action::StopFleet,
        KeyCode::Char('q') => Action::Faster,
        KeyCode::Char('z') => Action::Slower,
        KeyCode::Tab => Action::NextRobot,
        KeyCode::BackTab => Action::PreviousRobot,
        KeyCode::Char('?') => Action::Help,
        _ => return None,
    })
}

/// Which way the console drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heading {
    Forward,
    Reverse,
}

/// The deadman: whether the console is driving, which way, and since when no key.
#[derive(Debug, Clone)]
pub struct Deadman {
    timeout: Duration,
    latch: bool,
    /// The heading held and when its key last came.
    held: Option<(Heading, Duration)>,
}

impl Deadman {
    pub fn new(timeout: Duration, latch: bool) -> Deadman {
        Deadman {
            timeout,
            latch,
            held: None,
        }
    }

    /// A drive key at `now`: drive that way from now on.
    pub fn drive(&mut self, heading: Heading, now: Duration) {
        self.held = Some((heading, now));
    }

    /// A stop key, a switch of robot or a quit.
    pub fn stop(&mut self) {
        self.held = None;
    }

    /// The heading to drive at `now`, or `None` to stand still. Past the timeout
    /// without a key (and not latched) the hold ends.
    pub fn heading(&mut self, now: Duration) -> Option<Heading> {
        let (heading, since) = self.held?;
        if !self.latch && now.saturating_sub(since) >= self.timeout {
            self.held = None;
            return None;
        }
        Some(heading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn key(code: KeyCode, modifiers: KeyModifiers) -> KeyEvent {
        KeyEvent::new(code, modifiers)
    }

    #[test]
    fn the_keys_of_teleop_twist_keyboard() {
        let plain = |c| action(key(KeyCode::Char(c), KeyModifiers::NONE));
        assert_eq!(plain('i'), Some(Action::Forward));
        assert_eq!(plain(','), Some(Action::Reverse));
        assert_eq!(plain('k'), Some(Action::Stop));
        assert_eq!(plain(' '), Some(Action::Stop));
        assert_eq!(plain('q'), Some(Action::Faster));
        assert_eq!(plain('z'), Some(Action::Slower));
        assert_eq!(plain('?'), Some(Action::Help));
        assert_eq!(plain('K'), Some(Action::StopFleet));
        assert_eq!(plain('x'), None);
        assert_eq!(plain('c'), None, "c alone is nothing");
        assert_eq!(
            action(key(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(Action::Quit)
        );
        assert_eq!(
            action(key(KeyCode::Esc, KeyModifiers::NONE)),
            Some(Action::Quit)
        );
        assert_eq!(
            action(key(KeyCode::Tab, KeyModifiers::NONE)),
            Some(Action::NextRobot)
        );
        assert_eq!(
            action(key(KeyCode::BackTab, KeyModifiers::SHIFT)),
            Some(Action::PreviousRobot)
        );
        let mut release = key(KeyCode::Char('i'), KeyModifiers::NONE);
        release.kind = KeyEventKind::Release;
        assert_eq!(action(release), None);
    }

    #[test]
    fn a_held_key_keeps_driving_and_its_silence_stops() {
        let mut deadman = Deadman::new(MS(500), false);
        assert_eq!(deadman.heading(MS(0)), None);
        deadman.drive(Heading::Forward, MS(0));
        // The terminal repeats the key every 30 ms or so.
        for t in (30..=900).step_by(30) {
            deadman.drive(Heading::Forward, MS(t));
            assert_eq!(deadman.heading(MS(t + 10)), Some(Heading::Forward), "{t}");
        }
        // Released at 900 ms: still held at 1399, stopped at 1400, and stays stopped.
        assert_eq!(deadman.heading(MS(1399)), Some(Heading::Forward));
        assert_eq!(deadman.heading(MS(1400)), None);
        assert_eq!(deadman.heading(MS(1401)), None);
        assert_eq!(deadman.heading(MS(5000)), None);
    }

    #[test]
    fn another_heading_or_a_stop_takes_over_at_once() {
        let mut deadman = Deadman::new(MS(500), false);
        deadman.drive(Heading::Forward, MS(0));
        deadman.drive(Heading::Reverse, MS(100));
        assert_eq!(deadman.heading(MS(150)), Some(Heading::Reverse));
        deadman.stop();
        assert_eq!(deadman.heading(MS(160)), None);
    }

    #[test]
    fn latched_it_drives_until_stopped() {
        let mut deadman = Deadman::new(MS(500), true);
        deadman.drive(Heading::Reverse, MS(0));
        assert_eq!(deadman.heading(MS(60_000)), Some(Heading::Reverse));
        deadman.stop();
        assert_eq!(deadman.heading(MS(60_001)), None);
    }
}
