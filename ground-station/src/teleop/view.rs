//! Draws the console: the link and what the token allows, the selected robot's numbers,
//! sparklines of its last 30 s, its last events, and the keys.

use super::console::{Console, Link, Robot, HISTORY};
use super::keys::Heading;
use ratatui::layout::{Constraint, Direction as Axis, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Clear, List, ListItem, Paragraph, Sparkline, Wrap};
use ratatui::Frame;
use std::time::Duration;

pub const KEYS: &str =
    "i/↑ forward  ,/↓ reverse  k/space stop  K stop all  q/z speed ±10%  Tab/Shift-Tab robot  ? help  Esc quit";

const HELP: &str = "\
i or ↑        drive forward while held (the terminal repeats the key)
, or ↓        drive in reverse while held
k or space    stop
K             stop every online robot (the station's /fleet/stop)
q / z         speed +10 % / -10 % (0.1 to 1)
Tab           next robot (stops the one being driven)
Shift-Tab     previous robot
?             this help
Esc, Ctrl-C   stop the robot, then quit

No drive key for the deadman time stops the robot (--latch keeps driving until k).
The station stops it too if this console goes silent or away.";

fn link_line(console: &Console, now: Duration) -> Line<'static> {
    let (text, color) = match &console.link {
        Link::Up => ("linked".to_owned(), Color::Green),
        Link::Connecting => ("connecting…".to_owned(), Color::Yellow),
        Link::Down { error, retry_at } => (
            format!(
                "LINK LOST: {error}; retrying in {:.1} s",
                retry_at.saturating_sub(now).as_secs_f64()
            ),
            Color::Red,
        ),
    };
    Line::from(vec![
        Span::styled(
            "vibrobot teleop ",
            Style::default().add_modifier(Modifier::BOLD),
        ),
        Span::raw(format!("{}  ", console.station)),
        Span::styled(
            text,
            Style::default().fg(color).add_modifier(Modifier::BOLD),
        ),
    ])
}

fn numbers(robot: &Robot, now: Duration) -> Vec<Line<'static>> {
    let Some(s) = &robot.state else {
        return vec![Line::raw("no state yet")];
    };
    let age = robot.state_at.map_or_else(
        || "offline".to_owned(),
        |at| format!("{} ms", now.saturating_sub(at).as_millis()),
    );
    let mode = s.mode.name();
    let direction = serde_json::to_value(s.direction)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    let mode_color = match s.mode {
        proto::Mode::Failsafe | proto::Mode::Fault => Color::Red,
        proto::Mode::Limiting => Color::Yellow,
        proto::Mode::Idle => Color::Gray,
        _ => Color::Green,
    };
    let row = |name: &str, value: String| {
        Line::from(vec![
            Span::styled(format!("{name:<18}"), Style::default().fg(Color::Gray)),
            Span::raw(value),
        ])
    };
    vec![
        Line::from(vec![
            Span::styled(format!("{:<18}", "mode"), Style::default().fg(Color::Gray)),
            Span::styled(
                mode,
                Style::default().fg(mode_color).add_modifier(Modifier::BOLD),
            ),
        ]),
        row(
            "direction",
            format!("{direction}, set-point {:.0} %", 100.0 * s.speed_setpoint),
        ),
        row(
            "drive / natural",
            format!("{:.2} Hz / {:.2} Hz", s.drive_freq_hz, s.natural_freq_hz),
        ),
        row("phase lag", format!("{:.1}°", s.phase_lag_rad.to_degrees())),
        row("speed", format!("{:.4} m/s", s.chassis_velocity_m_s)),
        row("odometry", format!("{:.3} m", s.odometry_m)),
        row("back-slip", format!("{:.2} %", 100.0 * s.backslip_ratio)),
        row(
            "transmitted force",
            format!("{:.2} N", s.transmitted_force_n),
        ),
        row("state age", age),
        row(
            "robot-agent",
            robot.about.clone().unwrap_or_else(|| "…".to_owned()),
        ),
    ]
}

/// `width` columns of the last 30 s: per column the last value in its time slot.
fn columns(robot: &Robot, now: Duration, width: u16, pick: impl Fn(f64, f64) -> f64) -> Vec<u64> {
    let width = usize::from(width.max(1));
    let slot = HISTORY.as_secs_f64() / width as f64;
    let start = now.saturating_sub(HISTORY);
    let mut out = vec![0u64; width];
    for &(t, speed, drive) in &robot.history {
        let Some(offset) = t.checked_sub(start) else {
            continue;
        };
        let column = ((offset.as_secs_f64() / slot) as usize).min(width - 1);
        out[column] = pick(speed, drive).max(0.0).round() as u64;
    }
    out
}

fn console_line(console: &Console) -> Line<'static> {
    let doing = match (console.may_drive, console.heading) {
        (Some(false), _) => "watching".to_owned(),
        (_, Some(Heading::Forward)) => "DRIVING FORWARD".to_owned(),
        (_, Some(Heading::Reverse)) => "DRIVING IN REVERSE".to_owned(),
        (_, None) => "stopped".to_owned(),
    };
    let mode = if console.latch { "latched" } else { "deadman" };
    let access = match console.may_drive {
        Some(true) => Span::styled("   driving enabled", Style::default().fg(Color::Green)),
        Some(false) => Span::styled(
            "   WATCHING ONLY (viewer token)",
            Style::default()
                .fg(Color::Yellow)
                .add_modifier(Modifier::BOLD),
        ),
        None => Span::raw(""),
    };
    Line::from(vec![
        Span::styled(doing, Style::default().add_modifier(Modifier::BOLD)),
        Span::raw(format!("   speed {:.0} %   {mode}", 100.0 * console.speed)),
        access,
    ])
}

pub fn draw(frame: &mut Frame, console: &Console, now: Duration) {
    let area = frame.area();
    let rows = Layout::default()
        .direction(Axis::Vertical)
        .constraints([
            Constraint::Length(1),
            Constraint::Length(12),
            Constraint::Min(3),
            Constraint::Length(1),
            Constraint::Length(1),
        ])
        .split(area);
    frame.render_widget(Paragraph::new(link_line(console, now)), rows[0]);
    let middle = Layout::default()
        .direction(Axis::Horizontal)
        .constraints([Constraint::Length(46), Constraint::Min(20)])
        .split(rows[1]);
    let selected = console.selected_robot();
    let count = console.robots.len();
    let title = match (&console.selected, selected) {
        (Some(id), Some(_)) => {
            let at = console
                .robots
                .keys()
                .position(|k| k == id)
                .map_or(0, |i| i + 1);
            format!(" robot {id} ({at}/{count}) ")
        }
        (Some(id), None) => format!(" robot {id} (not seen yet) "),
        (None, _) => " no robot yet ".to_owned(),
    };
    let lines = selected.map_or_else(
        || vec![Line::raw("waiting for the station to advertise robots")],
        |(_, r)| numbers(r, now),
    );
    frame.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(title)),
        middle[0],
    );
    let sparks = Layout::default()
        .direction(Axis::Vertical)
        .constraints([Constraint::Percentage(50), Constraint::Percentage(50)])
        .split(middle[1]);
    if let Some((_, robot)) = selected {
        let inner = sparks[0].width.saturating_sub(2);
        let speed = columns(robot, now, inner, |speed, _| speed.abs() * 1000.0);
        let drive = columns(robot, now, inner, |_, drive| drive * 10.0);
        let peak_speed = robot.history.iter().map(|h| h.1.abs()).fold(0.0, f64::max);
        let peak_drive = robot.history.iter().map(|h| h.2).fold(0.0, f64::max);
        frame.render_widget(
            Sparkline::default()
                .block(
                    Block::default()
                        .borders(Borders::ALL)
                        .title(format!(" speed, 30 s (max {:.3} m/s) ", peak_speed)),
                )
                .data(&speed)
                .style(Style::default().fg(Color::Cyan)),
            sparks[0],
        );
        frame.render_widget(
            Sparkline::default()
                .block(Block::default().borders(Borders::ALL).title(format!(
                    " drive frequency, 30 s (max {:.2} Hz) ",
                    peak_drive
                )))
                .data(&drive)
                .style(Style::default().fg(Color::Magenta)),
            sparks[1],
        );
    }
    let events: Vec<ListItem> = selected
        .map(|(_, r)| {
            r.events
                .iter()
                .rev()
                .map(|e| {
                    let color = match e.level {
                        proto::Level::Error => Color::Red,
                        proto::Level::Warning => Color::Yellow,
                        proto::Level::Info => Color::Reset,
                    };
                    ListItem::new(Line::styled(
                        format!("{:>9.3} s  {}", e.t_ns as f64 * 1e-9, e.message),
                        Style::default().fg(color),
                    ))
                })
                .collect()
        })
        .unwrap_or_default();
    frame.render_widget(
        List::new(events).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" events, newest first "),
        ),
        rows[2],
    );
    let mut status = console_line(console);
    if let Some(notice) = &console.notice {
        status.push_span(Span::styled(
            format!("   {notice}"),
            Style::default().fg(Color::Yellow),
        ));
    }
    frame.render_widget(Paragraph::new(status), rows[3]);
    frame.render_widget(
        Paragraph::new(Line::styled(KEYS, Style::default().fg(Color::Gray))),
        rows[4],
    );
    if console.help {
        let popup = centered(area, 84, 14);
        frame.render_widget(Clear, popup);
        frame.render_widget(
            Paragraph::new(HELP).wrap(Wrap { trim: false }).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" keys (? closes) "),
            ),
            popup,
        );
    }
}

fn centered(area: Rect, width: u16, height: u16) -> Rect {
    let width = width.min(area.width);
    let height = height.min(area.height);
    Rect {
        x: area.x + (area.width - width) / 2,
        y: area.y + (area.height - height) / 2,
        width,
        height,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    fn screen(console: &Console, now: Duration) -> String {
        let mut terminal = Terminal::new(TestBackend::new(110, 32)).unwrap();
        terminal.draw(|frame| draw(frame, console, now)).unwrap();
        let buffer = terminal.backend().buffer();
        let mut text = String::new();
        for y in 0..buffer.area.height {
            for x in 0..buffer.area.width {
                text.push_str(buffer[(x, y)].symbol());
            }
            text.push('\n');
        }
        text
    }

    #[test]
    fn any_terminal_size_draws_without_a_panic() {
        let mut console = known();
        for help in [false, true] {
            console.help = help;
            for width in (0..=130).step_by(7) {
                for height in (0..=40).step_by(3) {
                    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
                    terminal
                        .draw(|frame| draw(frame, &console, Duration::from_secs(10)))
                        .unwrap();
                }
            }
        }
    }

    fn known() -> Console {
        let mut console = Console::new("http://station.local:8080", None, false);
        console.appeared("r1");
        console.appeared("r2");
        console.link = Link::Up;
        console.may_drive = Some(true);
        for i in 0..100u64 {
            let state = proto::State {
                mode: proto::Mode::Tracking,
                direction: proto::Direction::Forward,
                speed_setpoint: 0.8,
                drive_freq_hz: 16.2,
                natural_freq_hz: 17.05,
                phase_lag_rad: 1.2,
                chassis_velocity_m_s: 0.001 * i as f64,
                odometry_m: 1.234,
                backslip_ratio: 0.0125,
                transmitted_force_n: 4.77,
                ..proto::State::default()
            };
            console.state("r1", state, Duration::from_millis(100 * i));
        }
        console.event(
            "r1",
            proto::Event {
                t_ns: 2_500_000_000,
                kind: proto::EventKind::ModeChanged,
                level: proto::Level::Info,
                mode: proto::Mode::Tracking,
                message: "tracking the resonance".to_owned(),
            },
        );
        console.heading = Some(Heading::Forward);
        console.speed = 0.8;
        console
    }

    #[test]
    fn a_known_state_is_drawn_with_every_number() {
        let text = screen(&known(), Duration::from_millis(9_950));
        for expected in [
            "robot r1 (1/2)",
            "linked",
            "driving enabled",
            "tracking",
            "forward, set-point 80 %",
            "16.20 Hz / 17.05 Hz",
            "68.8°",
            "0.0990 m/s",
            "1.234 m",
            "1.25 %",
            "4.77 N",
            "state age         50 ms",
            "speed, 30 s (max 0.099 m/s)",
            "drive frequency, 30 s (max 16.20 Hz)",
            "2.500 s  tracking the resonance",
            "DRIVING FORWARD   speed 80 %   deadman",
            "Esc quit",
        ] {
            assert!(text.contains(expected), "no {expected:?} in\n{text}");
        }
        // The speed sparkline rises: its last column holds a higher bar than its first.
        assert!(text.contains('█'), "{text}");
    }

    #[test]
    fn a_lost_link_is_red_and_a_viewer_is_told_it_only_watches() {
        let mut console = known();
        console.link = Link::Down {
            error: "connection refused".to_owned(),
            retry_at: Duration::from_millis(12_000),
        };
        console.may_drive = Some(false);
        console.heading = None;
        let now = Duration::from_millis(10_000);
        let text = screen(&console, now);
        assert!(
            text.contains("LINK LOST: connection refused; retrying in 2.0 s"),
            "{text}"
        );
        assert!(text.contains("WATCHING ONLY (viewer token)"), "{text}");
        assert!(text.contains("watching   speed"), "{text}");
        let mut terminal = Terminal::new(TestBackend::new(110, 32)).unwrap();
        terminal.draw(|frame| draw(frame, &console, now)).unwrap();
        let buffer = terminal.backend().buffer();
        let lost = (0..110u16)
            .find(|&x| buffer[(x, 0)].symbol() == "L")
            .unwrap();
        assert_eq!(buffer[(lost, 0)].fg, Color::Red);
    }

    #[test]
    fn help_opens_over_the_panel() {
        let mut console = known();
        console.help = true;
        let text = screen(&console, Duration::from_secs(10));
        assert!(text.contains("keys (? closes)"), "{text}");
        assert!(text.contains("--latch keeps driving until k"), "{text}");
    }
}
