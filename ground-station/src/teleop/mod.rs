//! `ground-station teleop`: drive and watch a robot from a keyboard, in a terminal (over
//! ssh too). A panel of the robot's numbers, sparklines and events; keys after ROS's
//! teleop_twist_keyboard; a deadman on both ends (the console stops a robot whose key
//! is no longer repeated; the station stops it if the console goes silent).
//!
//! The pieces: [`keys`] (keys and the deadman), [`console`] (what is shown), [`view`]
//! (drawing it), [`link`] (the station's Foxglove endpoint); this module runs them in a
//! terminal and always gives the terminal back (on quit, an error, SIGTERM or a panic).

mod about;
pub mod console;
pub mod keys;
pub mod link;
pub mod view;

use console::{Console, Link};
use keys::{Action, Deadman, Heading};
use link::{Incoming, Outgoing, Target};
use ratatui::crossterm::event::{self, Event as TermEvent};
use ratatui::crossterm::{cursor, execute, terminal};
use std::io::IsTerminal;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Redraws at most this often (20 Hz).
pub const FRAME: Duration = Duration::from_millis(50);
/// A held or latched drive is repeated to the station this often (its cmd_vel deadman
/// is 0.5 s).
pub const TWIST_EVERY: Duration = Duration::from_millis(200);
/// How long quitting waits for the robot to report its stop.
pub const STOP_WAIT: Duration = Duration::from_secs(2);

/// How the console runs.
#[derive(Debug, Clone)]
pub struct TeleopOptions {
    pub target: Target,
    pub robot: Option<String>,
    pub latch: bool,
    pub deadman: Duration,
}

/// Why the console could not run.
#[derive(Debug, thiserror::Error)]
pub enum TeleopError {
    #[error("teleop needs a terminal: run it in one (over ssh: ssh -t)")]
    NoTerminal,
    /// Its cause is in its message, and so not also its `source`: the program prints
    /// the chain (`{:#}`), which said it twice.
    #[error("terminal: {0}")]
    Terminal(std::io::Error),
}

impl From<std::io::Error> for TeleopError {
    fn from(e: std::io::Error) -> Self {
        TeleopError::Terminal(e)
    }
}

/// Raw mode and the alternate screen while it lives; the terminal as it was after.
struct TerminalGuard;

impl TerminalGuard {
    fn enter() -> std::io::Result<TerminalGuard> {
        terminal::enable_raw_mode()?;
        let guard = TerminalGuard;
        execute!(
            std::io::stdout(),
            terminal::EnterAlternateScreen,
            cursor::Hide
        )?;
        Ok(guard)
    }
}

fn restore_terminal() {
    let _ = terminal::disable_raw_mode();
    let _ = execute!(
        std::io::stdout(),
        terminal::LeaveAlternateScreen,
        cursor::Show
    );
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore_terminal();
    }
}

/// A panic prints on a usable terminal: restore it first, then the usual report.
fn restore_on_panic() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore_terminal();
        previous(info);
    }));
}

/// The console's state machine, apart from the terminal: keys and link messages in,
/// Twists out. `now` is console time.
struct Driver {
    console: Console,
    deadman: Deadman,
    last_twist: Option<Duration>,
    /// The robot the console is driving, and how (`x` of its last Twist).
    driving: Option<(String, f64)>,
    quit: bool,
}

impl Driver {
    fn new(options: &TeleopOptions) -> Driver {
        Driver {
            console: Console::new(&options.target.url, options.robot.as_deref(), options.latch),
            deadman: Deadman::new(options.deadman, options.latch),
            last_twist: None,
            driving: None,
            quit: false,
        }
    }

    /// Stops what the console drives (a Twist of 0), if anything.
    fn stop(&mut self, out: &mut Vec<Outgoing>) {
        self.deadman.stop();
        self.console.heading = None;
        if let Some((robot, _)) = self.driving.take() {
            out.push(Outgoing::Twist { robot, x: 0.0 });
        }
    }

    fn key(&mut self, action: Action, now: Duration, out: &mut Vec<Outgoing>) {
        match action {
            Action::Quit => {
                self.stop(out);
                self.quit = true;
            }
            Action::Help => self.console.help = !self.console.help,
            Action::Stop => self.stop(out),
            Action::StopFleet => {
                self.stop(out);
                out.push(Outgoing::StopFleet);
                self.console.notice = Some("stopping every robot…".to_owned());
            }
            Action::NextRobot | Action::PreviousRobot => {
                self.stop(out);
                self.console
                    .cycle(if action == Action::NextRobot { 1 } else { -1 });
            }
            Action::Faster | Action::Slower => {
                self.console
                    .step_speed(if action == Action::Faster { 1.0 } else { -1.0 });
                self.last_twist = None;
            }
            Action::Forward | Action::Reverse => {
                if self.console.may_drive == Some(false) {
                    self.console.notice = Some("a viewer token may watch but not drive".to_owned());
                    return;
                }
                if self.console.selected_robot().is_none() {
                    self.console.notice = Some("no robot to drive yet".to_owned());
                    return;
                }
                let heading = if action == Action::Forward {
                    Heading::Forward
                } else {
                    Heading::Reverse
                };
                if self.console.heading != Some(heading) {
                    self.last_twist = None;
                }
                self.deadman.drive(heading, now);
            }
        }
        self.tick(now, out);
    }

    /// The deadman and the Twist stream, at `now`.
    fn tick(&mut self, now: Duration, out: &mut Vec<Outgoing>) {
        let heading = self.deadman.heading(now);
        self.console.heading = heading;
        let Some(heading) = heading else {
            // Released past the deadman: stop, once.
            if let Some((robot, _)) = self.driving.take() {
                out.push(Outgoing::Twist { robot, x: 0.0 });
            }
            return;
        };
        let Some(robot) = self.console.selected.clone() else {
            return;
        };
        let x = match heading {
            Heading::Forward => self.console.speed,
            Heading::Reverse => -self.console.speed,
        };
        let due = self
            .last_twist
            .is_none_or(|at| now.saturating_sub(at) >= TWIST_EVERY);
        let changed = self.driving.as_ref() != Some(&(robot.clone(), x));
        if due || changed {
            out.push(Outgoing::Twist {
                robot: robot.clone(),
                x,
            });
            self.last_twist = Some(now);
            self.driving = Some((robot, x));
        }
    }

    fn incoming(&mut self, incoming: Incoming, now: Duration) {
        let console = &mut self.console;
        match incoming {
            Incoming::Up { may_drive } => {
                console.link = Link::Up;
                console.may_drive = Some(may_drive);
                console.notice = None;
            }
            Incoming::Down { error, retry_in } => {
                console.link = Link::Down {
                    error,
                    retry_at: now + retry_in,
                };
                // The station stops the robot when the link goes (its cmd_vel deadman);
                // the console must not restart it on reconnection.
                self.deadman.stop();
                self.driving = None;
                console.heading = None;
            }
            Incoming::Appeared(robot) => console.appeared(&robot),
            Incoming::Left(robot) => console.left(&robot),
            Incoming::State(robot, state) => console.state(&robot, *state, now),
            Incoming::Event(robot, event) => console.event(&robot, event),
            Incoming::Status(message) => console.notice = Some(message),
            Incoming::About(robot, line) => console.about(&robot, line),
        }
    }
}

/// Keys from the terminal, on a thread of their own (crossterm reads block).
fn read_keys(keys: mpsc::Sender<TermEvent>) {
    std::thread::Builder::new()
        .name("teleop-keys".into())
        .spawn(move || loop {
            match event::poll(Duration::from_millis(100)) {
                Ok(true) => match event::read() {
                    Ok(ev) => {
                        if keys.blocking_send(ev).is_err() {
                            return;
                        }
                    }
                    Err(_) => return,
                },
                Ok(false) => {
                    if keys.is_closed() {
                        return;
                    }
                }
                Err(_) => return,
            }
        })
        .map(drop)
        .unwrap_or_else(|e| tracing::warn!("cannot read keys: {e}"));
}

async fn send_all(link: &mpsc::Sender<Outgoing>, out: &mut Vec<Outgoing>) {
    for message in out.drain(..) {
        // A full or closed link drops it: the station's deadman covers a lost Twist.
        let _ = link.try_send(message);
    }
}

/// Runs the console until the operator quits, SIGTERM or SIGINT.
pub async fn run(options: TeleopOptions) -> Result<(), TeleopError> {
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        return Err(TeleopError::NoTerminal);
    }
    let (to_console, mut from_link) = mpsc::channel(1024);
    let (to_link, from_console) = mpsc::channel(64);
    let link = tokio::spawn(link::run(options.target.clone(), to_console, from_console));
    restore_on_panic();
    let guard = TerminalGuard::enter()?;
    let mut screen =
        ratatui::Terminal::new(ratatui::backend::CrosstermBackend::new(std::io::stdout()))?;
    let (keys_tx, mut keys) = mpsc::channel(256);
    read_keys(keys_tx);
    let mut terminate = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut interrupt = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
    let started = Instant::now();
    let mut driver = Driver::new(&options);
    let mut frame = tokio::time::interval(FRAME);
    let mut out = Vec::new();
    while !driver.quit {
        tokio::select! {
            Some(ev) = keys.recv() => {
                if let TermEvent::Key(key) = ev {
                    if let Some(action) = keys::action(key) {
                        driver.key(action, started.elapsed(), &mut out);
                    }
                }
            }
            Some(incoming) = from_link.recv() => driver.incoming(incoming, started.elapsed()),
            _ = frame.tick() => {
                driver.tick(started.elapsed(), &mut out);
                let now = started.elapsed();
                screen.draw(|f| view::draw(f, &driver.console, now))?;
            }
            _ = terminate.recv() => driver.key(Action::Quit, started.elapsed(), &mut out),
            _ = interrupt.recv() => driver.key(Action::Quit, started.elapsed(), &mut out),
        }
        send_all(&to_link, &mut out).await;
    }
    // The stop went out with the quit; wait (a little) to see the robot take it.
    let stopping = driver.console.selected.clone();
    let deadline = tokio::time::Instant::now() + STOP_WAIT;
    while let Some(robot) = &stopping {
        let stopped = driver
            .console
            .robots
            .get(robot)
            .and_then(|r| r.state.as_ref())
            .is_none_or(|s| s.speed_setpoint == 0.0);
        if stopped || driver.console.link != Link::Up {
            break;
        }
        match tokio::time::timeout_at(deadline, from_link.recv()).await {
            Ok(Some(incoming)) => driver.incoming(incoming, started.elapsed()),
            _ => break,
        }
    }
    drop(to_link);
    let _ = tokio::time::timeout(Duration::from_secs(1), link).await;
    drop(guard);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    /// As the program prints it (`{:#}`, the chain): the terminal's error once.
    #[test]
    fn a_terminal_error_is_said_once() {
        let e = anyhow::Error::from(TeleopError::from(std::io::Error::other("it went away")));
        assert_eq!(format!("{e:#}"), "terminal: it went away");
    }

    fn driver() -> Driver {
        let options = TeleopOptions {
            target: Target {
                url: "http://127.0.0.1:1".into(),
                token: "t".into(),
                tls: None,
                hz: 20,
            },
            robot: None,
            latch: false,
            deadman: MS(500),
        };
        let mut driver = Driver::new(&options);
        driver.incoming(Incoming::Up { may_drive: true }, MS(0));
        driver.incoming(Incoming::Appeared("r1".into()), MS(0));
        driver.incoming(Incoming::Appeared("r2".into()), MS(0));
        driver
    }

    fn twists(out: &[Outgoing]) -> Vec<(String, f64)> {
        out.iter()
            .filter_map(|o| match o {
                Outgoing::Twist { robot, x } => Some((robot.clone(), *x)),
                Outgoing::StopFleet => None,
            })
            .collect()
    }

    #[test]
    fn a_held_key_streams_twists_and_its_release_stops_after_the_deadman() {
        let mut d = driver();
        let mut out = Vec::new();
        d.key(Action::Forward, MS(0), &mut out);
        assert_eq!(twists(&out), [("r1".into(), 0.5)]);
        out.clear();
        // Repeated every 30 ms for a second: a Twist every 200 ms, no stop.
        for t in (30..=1000).step_by(30) {
            d.key(Action::Forward, MS(t), &mut out);
            d.tick(MS(t + 5), &mut out);
        }
        let sent = twists(&out);
        assert!(sent.iter().all(|(r, x)| r == "r1" && *x == 0.5), "{sent:?}");
        assert!((4..=6).contains(&sent.len()), "{sent:?}");
        out.clear();
        // Released at 990 ms: nothing until 1490, then one stop, then nothing.
        for t in (1000..1490).step_by(50) {
            d.tick(MS(t), &mut out);
        }
        assert!(twists(&out).iter().all(|(_, x)| *x == 0.5), "{out:?}");
        out.clear();
        d.tick(MS(1490), &mut out);
        assert_eq!(twists(&out), [("r1".into(), 0.0)]);
        out.clear();
        d.tick(MS(3000), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn speed_keys_change_the_twist_and_switching_robots_stops_the_driven_one() {
        let mut d = driver();
        let mut out = Vec::new();
        d.key(Action::Reverse, MS(0), &mut out);
        d.key(Action::Faster, MS(10), &mut out);
        assert_eq!(twists(&out), [("r1".into(), -0.5), ("r1".into(), -0.6)]);
        out.clear();
        d.key(Action::NextRobot, MS(20), &mut out);
        assert_eq!(twists(&out), [("r1".into(), 0.0)]);
        assert_eq!(d.console.selected.as_deref(), Some("r2"));
        out.clear();
        d.key(Action::Forward, MS(30), &mut out);
        d.key(Action::Quit, MS(40), &mut out);
        assert_eq!(twists(&out), [("r2".into(), 0.6), ("r2".into(), 0.0)]);
        assert!(d.quit);
    }

    #[test]
    fn a_viewer_never_sends_and_a_lost_link_never_resumes() {
        let mut d = driver();
        d.incoming(Incoming::Up { may_drive: false }, MS(0));
        let mut out = Vec::new();
        d.key(Action::Forward, MS(0), &mut out);
        assert!(out.is_empty());
        assert!(d.console.notice.as_deref().unwrap().contains("viewer"));

        let mut d = driver();
        d.key(Action::Forward, MS(0), &mut out);
        out.clear();
        d.incoming(
            Incoming::Down {
                error: "gone".into(),
                retry_in: MS(500),
            },
            MS(100),
        );
        d.incoming(Incoming::Up { may_drive: true }, MS(700));
        d.tick(MS(800), &mut out);
        assert!(out.is_empty(), "{out:?}");
    }

    #[test]
    fn latched_it_keeps_streaming_until_k() {
        let mut d = driver();
        d.deadman = Deadman::new(MS(500), true);
        let mut out = Vec::new();
        d.key(Action::Forward, MS(0), &mut out);
        for t in (0..10_000).step_by(50) {
            d.tick(MS(t), &mut out);
        }
        assert!(twists(&out).len() >= 45 && twists(&out).iter().all(|(_, x)| *x == 0.5));
        out.clear();
        d.key(Action::Stop, MS(10_000), &mut out);
        assert_eq!(twists(&out), [("r1".into(), 0.0)]);
    }

    #[test]
    fn shift_k_stops_its_own_robot_then_asks_the_station_to_stop_every_robot() {
        let mut d = driver();
        let mut out = Vec::new();
        d.key(Action::Forward, MS(0), &mut out);
        out.clear();
        d.key(Action::StopFleet, MS(100), &mut out);
        assert_eq!(
            out,
            [
                Outgoing::Twist {
                    robot: "r1".into(),
                    x: 0.0
                },
                Outgoing::StopFleet
            ]
        );
        // And the deadman is let go: nothing drives on.
        out.clear();
        d.tick(MS(200), &mut out);
        assert!(out.is_empty(), "{out:?}");
    }
}
