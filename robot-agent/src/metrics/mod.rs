//! The agent's Prometheus metrics (`--metrics-bind`): what the control loop does, read
//! by a scraper without touching the loop. The loop only stores numbers (atomics); the
//! exposition is built when a scrape asks ([`http`]).

pub mod http;
mod robot;

use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::metrics::info::Info;
use prometheus_client::registry::{Registry, Unit};
use proto::{Event, EventKind, Mode, State};
use robot::{register_robots, Labels, RobotSeries, Robots};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The content type of the exposition.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The tick lateness histogram's upper bounds, in seconds: 1-2-5 from 10 µs to 100 ms,
/// so that the share of ticks within 1 ms or 2 ms (a fleet's target) is read straight
/// off a bucket.
const TICK_LATENESS_BUCKETS: [f64; 13] = [
    0.000_01, 0.000_02, 0.000_05, 0.000_1, 0.000_2, 0.000_5, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05,
    0.1,
];

/// One agent's registry (one robot's, or a fleet's) and what its control loops update.
#[derive(Debug)]
pub struct AgentMetrics {
    registry: Mutex<Registry>,
    /// Every tick of every robot of the process.
    tick_lateness: Histogram,
    /// By robot index in the process (`robot_loop`'s), one for a single agent.
    robots: Vec<RobotSeries>,
    events_dropped: Counter,
    heartbeats_dropped: Counter,
    /// Follows the process's log writer, at each scrape.
    log_lines_dropped: Counter,
    zenoh_links: Family<Labels, Gauge>,
}

impl AgentMetrics {
    /// A single agent's metrics: its series bare, `build_info` naming the robot.
    pub fn new(robot_id: &str) -> AgentMetrics {
        AgentMetrics::registered(("robot", robot_id.to_owned()), &Robots::One)
    }

    /// A fleet's (`--fleet`, `--fleet-file`): each robot's series labelled with its
    /// `robot`, in the order of `ids` (the robots' indices in the process).
    pub fn fleet(ids: &[String]) -> AgentMetrics {
        let ids: Vec<Arc<str>> = ids.iter().map(|id| Arc::from(id.as_str())).collect();
        AgentMetrics::registered(("robots", ids.len().to_string()), &Robots::Fleet(&ids))
    }

    fn registered(who: (&'static str, String), robots: &Robots<'_>) -> AgentMetrics {
        let mut registry = Registry::with_prefix("vibrobot_agent");
        registry.register(
            "build",
            "The agent's version and the robot it runs (or how many, for a fleet)",
            Info::new([
                ("version", env!("CARGO_PKG_VERSION").to_owned()),
                (who.0, who.1),
            ]),
        );
        let tick_lateness = Histogram::new(TICK_LATENESS_BUCKETS);
        registry.register_with_unit(
            "tick_lateness",
            "How late each control tick started after its deadline",
            Unit::Seconds,
            tick_lateness.clone(),
        );
        let robot_series = register_robots(&mut registry, robots);
        let counter = |registry: &mut Registry, name: &str, help: &str| {
            let counter = Counter::default();
            registry.register(name, help, counter.clone());
            counter
        };
        let events_dropped = counter(
            &mut registry,
            "events_dropped",
            "Events dropped unsent: more were waiting for a stalled link than the outbox holds",
        );
        let heartbeats_dropped = counter(
            &mut registry,
            "heartbeats_dropped",
            "Station heartbeats dropped undecoded: a station's beats came closer than 20 ms apart, or more than 1000 beats came in a second",
        );
        let log_lines_dropped = counter(
            &mut registry,
            "log_lines_dropped",
            "Log lines dropped unwritten: stderr was not read fast enough (the control loop never waits for it)",
        );
        let zenoh_links = Family::<Labels, Gauge>::default();
        for kind in ["router", "peer"] {
            zenoh_links.get_or_create(&link_kind(kind)).set(0);
        }
        registry.register(
            "zenoh_links",
            "Zenoh links now, by the kind of node at the other end (looked at twice a second)",
            zenoh_links.clone(),
        );
        AgentMetrics {
            registry: Mutex::new(registry),
            tick_lateness,
            robots: robot_series,
            events_dropped,
            heartbeats_dropped,
            log_lines_dropped,
            zenoh_links,
        }
    }

    /// The session's links now: `routers` and `peers`.
    pub fn zenoh_links(&self, routers: usize, peers: usize) {
        for (kind, n) in [("router", routers), ("peer", peers)] {
            self.zenoh_links
                .get_or_create(&link_kind(kind))
                .set(i64::try_from(n).unwrap_or(i64::MAX));
        }
    }

    pub fn tick(&self, lateness: Duration) {
        self.tick_lateness.observe(lateness.as_secs_f64());
    }

    /// A state `robot` (its index in the process) published.
    pub fn state(&self, robot: usize, state: &State) {
        let Some(series) = self.robots.get(robot) else {
            return;
        };
        series.states.inc();
        for (gauge, m) in series.mode.iter().zip(Mode::ALL) {
            gauge.set(i64::from(m == state.mode));
        }
        series.drive_hz.set(state.drive_freq_hz);
        series.natural_hz.set(state.natural_freq_hz);
        series.backslip.set(state.backslip_ratio);
        series.speed.set(state.chassis_velocity_m_s);
        series.odometry.set(state.odometry_m);
        let count = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        series.link_frames.set(count(state.link_frames));
        series.link_crc_errors.set(count(state.link_crc_errors));
        series.link_resyncs.set(count(state.link_resyncs));
    }

    /// The events of one of `robot`'s ticks.
    pub fn events(&self, robot: usize, events: &[Event]) {
        let Some(series) = self.robots.get(robot) else {
            return;
        };
        for event in events {
            match event.kind {
                EventKind::Failsafe => series.failsafes.inc(),
                EventKind::Fault => series.faults.inc(),
                EventKind::BackendRestored => series.reconnects.inc(),
                EventKind::CarriedAway => series.carried_away.inc(),
                _ => 0,
            };
        }
    }

    /// An event the outbox had no room for.
    pub fn event_dropped(&self) {
        self.events_dropped.inc();
    }

    /// A command query for `robot` dropped unanswered: too many were waiting.
    pub fn command_dropped(&self, robot: usize) {
        if let Some(series) = self.robots.get(robot) {
            series.commands_dropped.inc();
        }
    }

    /// A station heartbeat the gate dropped (`link/heartbeat_gate.rs`).
    pub fn heartbeat_dropped(&self) {
        self.heartbeats_dropped.inc();
    }

    /// `robot`'s commanding station's last heartbeat, in agent time, and the time now.
    pub fn heartbeat(&self, robot: usize, last: Option<Duration>, now: Duration) {
        if let Some(series) = self.robots.get(robot) {
            let age = last.map_or(0.0, |last| now.saturating_sub(last).as_secs_f64());
            series.heartbeat_age.set(age);
        }
    }

    /// The exposition text.
    pub fn encode(&self) -> Result<String, std::fmt::Error> {
        let mut text = String::new();
        let registry = self.registry.lock().unwrap_or_else(|p| p.into_inner());
        // Under the registry's lock: two scrapes at once do not both add the difference.
        catch_up(&self.log_lines_dropped, cli_support::log_lines_dropped());
        prometheus_client::encoding::text::encode(&mut text, &registry)?;
        Ok(text)
    }
}

fn link_kind(kind: &'static str) -> Labels {
    Labels {
        robot: None,
        other: Some(("kind", kind)),
    }
}

/// Raises `counter` to `total`, a count kept elsewhere that only grows.
fn catch_up(counter: &Counter, total: u64) {
    let behind = total.saturating_sub(counter.get());
    if behind > 0 {
        counter.inc_by(behind);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proto::Level;

    #[test]
    fn a_count_kept_elsewhere_is_followed_and_never_counted_down() {
        let counter = Counter::default();
        catch_up(&counter, 3);
        assert_eq!(counter.get(), 3);
        catch_up(&counter, 3);
        assert_eq!(counter.get(), 3);
        catch_up(&counter, 1);
        assert_eq!(counter.get(), 3);
        catch_up(&counter, 10);
        assert_eq!(counter.get(), 10);
    }

    #[test]
    fn tick_lateness_has_a_bucket_at_the_fleet_target_of_2_ms() {
        let metrics = AgentMetrics::new("r1");
        for us in [5, 1_500, 2_000, 2_500, 200_000] {
            metrics.tick(Duration::from_micros(us));
        }
        exposes(
            &metrics,
            &[
                "vibrobot_agent_tick_lateness_seconds_bucket{le=\"0.00001\"} 1",
                "vibrobot_agent_tick_lateness_seconds_bucket{le=\"0.002\"} 3",
                "vibrobot_agent_tick_lateness_seconds_bucket{le=\"0.005\"} 4",
                "vibrobot_agent_tick_lateness_seconds_bucket{le=\"0.1\"} 4",
                "vibrobot_agent_tick_lateness_seconds_bucket{le=\"+Inf\"} 5",
            ],
        );
    }

    /// `metrics`' exposition has each of `lines`, whole.
    fn exposes(metrics: &AgentMetrics, lines: &[&str]) {
        let text = metrics.encode().unwrap();
        for line in lines {
            assert!(text.contains(&format!("\n{line}\n")), "{line} in {text}");
        }
    }

    #[test]
    fn a_fleet_labels_each_robot_and_a_state_moves_only_its_own_series() {
        let metrics = AgentMetrics::fleet(&["a1".into(), "a2".into()]);
        let state = State {
            mode: Mode::Tracking,
            drive_freq_hz: 12.5,
            ..State::default()
        };
        metrics.state(1, &state);
        metrics.command_dropped(0);
        // Out of range: ignored, not a panic.
        metrics.state(2, &state);
        metrics.command_dropped(7);
        exposes(
            &metrics,
            &[
                "vibrobot_agent_build_info{version=\"0.1.0\",robots=\"2\"} 1",
                "vibrobot_agent_drive_frequency_hertz{robot=\"a2\"} 12.5",
                "vibrobot_agent_drive_frequency_hertz{robot=\"a1\"} 0.0",
                "vibrobot_agent_mode{robot=\"a2\",mode=\"tracking\"} 1",
                "vibrobot_agent_mode{robot=\"a1\",mode=\"tracking\"} 0",
                "vibrobot_agent_mode{robot=\"a1\",mode=\"idle\"} 0",
                "vibrobot_agent_states_published_total{robot=\"a2\"} 1",
                "vibrobot_agent_states_published_total{robot=\"a1\"} 0",
                "vibrobot_agent_commands_dropped_total{robot=\"a1\"} 1",
                "vibrobot_agent_commands_dropped_total{robot=\"a2\"} 0",
                // The process's own series stay bare.
                "vibrobot_agent_heartbeats_dropped_total 0",
                "vibrobot_agent_zenoh_links{kind=\"peer\"} 0",
            ],
        );
    }

    #[test]
    fn stops_and_a_robot_carried_away_are_counted_by_kind() {
        let metrics = AgentMetrics::new("r1");
        let event = |kind| Event {
            t_ns: 0,
            kind,
            level: Level::Error,
            mode: Mode::Idle,
            message: String::new(),
        };
        metrics.events(
            0,
            &[
                event(EventKind::CarriedAway),
                event(EventKind::Fault),
                event(EventKind::CarriedAway),
                event(EventKind::GoalReached),
            ],
        );
        let text = metrics.encode().unwrap();
        assert!(
            text.contains("\nvibrobot_agent_carried_away_total 2\n"),
            "{text}"
        );
        assert!(text.contains("\nvibrobot_agent_faults_total 1\n"), "{text}");
        assert!(
            text.contains("\nvibrobot_agent_failsafes_total 0\n"),
            "{text}"
        );
    }
}
