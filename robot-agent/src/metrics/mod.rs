//! The agent's Prometheus metrics (`--metrics-bind`): what the control loop does, read
//! by a scraper without touching the loop. The loop only stores numbers (atomics); the
//! exposition is built when a scrape asks ([`http`]).

pub mod http;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::metrics::info::Info;
use prometheus_client::registry::{Registry, Unit};
use proto::{Event, EventKind, Mode, State};
use std::sync::atomic::AtomicU64;
use std::sync::Mutex;
use std::time::Duration;

/// The content type of the exposition.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// One label of a fixed name: `mode="idle"`, `kind="peer"`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Label {
    name: &'static str,
    value: &'static str,
}

impl Label {
    fn mode(mode: Mode) -> Label {
        Label {
            name: "mode",
            value: mode.name(),
        }
    }

    fn kind(kind: &'static str) -> Label {
        Label {
            name: "kind",
            value: kind,
        }
    }
}

impl EncodeLabelSet for Label {
    fn encode(
        &self,
        encoder: &mut prometheus_client::encoding::LabelSetEncoder,
    ) -> Result<(), std::fmt::Error> {
        [(self.name, self.value)].encode(encoder)
    }
}

type FloatGauge = Gauge<f64, AtomicU64>;

/// One agent's registry and what its control loop updates.
#[derive(Debug)]
pub struct AgentMetrics {
    registry: Mutex<Registry>,
    tick_lateness: Histogram,
    mode: Family<Label, Gauge>,
    drive_hz: FloatGauge,
    natural_hz: FloatGauge,
    backslip: FloatGauge,
    speed: FloatGauge,
    odometry: FloatGauge,
    link_frames: Gauge<i64>,
    link_crc_errors: Gauge<i64>,
    link_resyncs: Gauge<i64>,
    reconnects: Counter,
    failsafes: Counter,
    faults: Counter,
    carried_away: Counter,
    events_dropped: Counter,
    commands_dropped: Counter,
    heartbeats_dropped: Counter,
    /// Follows the process's log writer, at each scrape.
    log_lines_dropped: Counter,
    states: Counter,
    heartbeat_age: FloatGauge,
    zenoh_links: Family<Label, Gauge>,
}

impl AgentMetrics {
    pub fn new(robot_id: &str) -> AgentMetrics {
        let mut registry = Registry::with_prefix("vibrobot_agent");
        registry.register(
            "build",
            "The agent's version and robot id",
            Info::new([
                ("version", env!("CARGO_PKG_VERSION").to_owned()),
                ("robot", robot_id.to_owned()),
            ]),
        );
        let tick_lateness = Histogram::new(exponential_buckets(0.000_01, 2.0, 14));
        registry.register_with_unit(
            "tick_lateness",
            "How late each control tick started after its deadline",
            Unit::Seconds,
            tick_lateness.clone(),
        );
        let mode = Family::<Label, Gauge>::default();
        for m in Mode::ALL {
            mode.get_or_create(&Label::mode(m)).set(0);
        }
        registry.register(
            "mode",
            "1 for the controller's current mode, 0 for the others",
            mode.clone(),
        );
        let float = |registry: &mut Registry, name: &str, help: &str, unit: Option<Unit>| {
            let gauge = FloatGauge::default();
            match unit {
                Some(unit) => registry.register_with_unit(name, help, unit, gauge.clone()),
                None => registry.register(name, help, gauge.clone()),
            }
            gauge
        };
        let hertz = || Unit::Other("hertz".to_owned());
        let drive_hz = float(
            &mut registry,
            "drive_frequency",
            "Rotor frequency commanded to the motor",
            Some(hertz()),
        );
        let natural_hz = float(
            &mut registry,
            "natural_frequency",
            "The controller's estimate of the effective resonance",
            Some(hertz()),
        );
        let backslip = float(
            &mut registry,
            "backslip_ratio",
            "Backward slip per distance rolled, over the last second",
            None,
        );
        let speed = float(
            &mut registry,
            "chassis_velocity",
            "Chassis speed, forward positive",
            Some(Unit::Other("meters_per_second".to_owned())),
        );
        let odometry = float(
            &mut registry,
            "odometry",
            "Ground distance since start, signed",
            Some(Unit::Meters),
        );
        let heartbeat_age = float(
            &mut registry,
            "heartbeat_age",
            "Since the commanding station's last heartbeat (0 before any command)",
            Some(Unit::Seconds),
        );
        let gauge = |registry: &mut Registry, name: &str, help: &str| {
            let gauge = Gauge::<i64>::default();
            registry.register(name, help, gauge.clone());
            gauge
        };
        let link_frames = gauge(
            &mut registry,
            "link_frames",
            "Serial link: valid frames from the board since start",
        );
        let link_crc_errors = gauge(
            &mut registry,
            "link_crc_errors",
            "Serial link: frames rejected by their CRC since start",
        );
        let link_resyncs = gauge(
            &mut registry,
            "link_resyncs",
            "Serial link: decoder resynchronisations since start",
        );
        let counter = |registry: &mut Registry, name: &str, help: &str| {
            let counter = Counter::default();
            registry.register(name, help, counter.clone());
            counter
        };
        let reconnects = counter(
            &mut registry,
            "backend_reconnects",
            "Times the backend came back after a fault",
        );
        let failsafes = counter(
            &mut registry,
            "failsafes",
            "Failsafe stops (the commanding station went silent)",
        );
        let faults = counter(
            &mut registry,
            "faults",
            "Fault stops (the backend failed, or its data was not finite)",
        );
        let carried_away = counter(
            &mut registry,
            "carried_away",
            "Times a load or a slope carried the robot on with its drive off (nothing on board can stop it)",
        );
        let events_dropped = counter(
            &mut registry,
            "events_dropped",
            "Events dropped unsent: more were waiting for a stalled link than the outbox holds",
        );
        let commands_dropped = counter(
            &mut registry,
            "commands_dropped",
            "Commands dropped unanswered: more were waiting for the control loop than it holds (256; stops 1280)",
        );
        let heartbeats_dropped = counter(
            &mut registry,
            "heartbeats_dropped",
            "Station heartbeats dropped undecoded: a station beat faster than 20 ms apart, or more than 1000 beats came in a second",
        );
        let log_lines_dropped = counter(
            &mut registry,
            "log_lines_dropped",
            "Log lines dropped unwritten: stderr was not read fast enough (the control loop never waits for it)",
        );
        let states = counter(
            &mut registry,
            "states_published",
            "State messages published",
        );
        let zenoh_links = Family::<Label, Gauge>::default();
        for kind in ["router", "peer"] {
            zenoh_links.get_or_create(&Label::kind(kind)).set(0);
        }
        registry.register(
            "zenoh_links",
            "Zenoh links now, by the kind of node at the other end (looked at twice a second)",
            zenoh_links.clone(),
        );
        AgentMetrics {
            registry: Mutex::new(registry),
            tick_lateness,
            mode,
            drive_hz,
            natural_hz,
            backslip,
            speed,
            odometry,
            link_frames,
            link_crc_errors,
            link_resyncs,
            reconnects,
            failsafes,
            faults,
            carried_away,
            events_dropped,
            commands_dropped,
            heartbeats_dropped,
            log_lines_dropped,
            states,
            heartbeat_age,
            zenoh_links,
        }
    }

    /// The session's links now: `routers` and `peers`.
    pub fn zenoh_links(&self, routers: usize, peers: usize) {
        for (kind, n) in [("router", routers), ("peer", peers)] {
            self.zenoh_links
                .get_or_create(&Label::kind(kind))
                .set(i64::try_from(n).unwrap_or(i64::MAX));
        }
    }

    pub fn tick(&self, lateness: Duration) {
        self.tick_lateness.observe(lateness.as_secs_f64());
    }

    /// A published state.
    pub fn state(&self, state: &State) {
        self.states.inc();
        for m in Mode::ALL {
            self.mode
                .get_or_create(&Label::mode(m))
                .set(i64::from(m == state.mode));
        }
        self.drive_hz.set(state.drive_freq_hz);
        self.natural_hz.set(state.natural_freq_hz);
        self.backslip.set(state.backslip_ratio);
        self.speed.set(state.chassis_velocity_m_s);
        self.odometry.set(state.odometry_m);
        let count = |n: u64| i64::try_from(n).unwrap_or(i64::MAX);
        self.link_frames.set(count(state.link_frames));
        self.link_crc_errors.set(count(state.link_crc_errors));
        self.link_resyncs.set(count(state.link_resyncs));
    }

    pub fn events(&self, events: &[Event]) {
        for event in events {
            match event.kind {
                EventKind::Failsafe => self.failsafes.inc(),
                EventKind::Fault => self.faults.inc(),
                EventKind::BackendRestored => self.reconnects.inc(),
                EventKind::CarriedAway => self.carried_away.inc(),
                _ => 0,
            };
        }
    }

    /// An event the outbox had no room for.
    pub fn event_dropped(&self) {
        self.events_dropped.inc();
    }

    /// A command query dropped unanswered: too many were waiting.
    pub fn command_dropped(&self) {
        self.commands_dropped.inc();
    }

    /// A station heartbeat the gate dropped (`link/heartbeat_gate.rs`).
    pub fn heartbeat_dropped(&self) {
        self.heartbeats_dropped.inc();
    }

    /// The commanding station's last heartbeat, in agent time, and the time now.
    pub fn heartbeat(&self, last: Option<Duration>, now: Duration) {
        let age = last.map_or(0.0, |last| now.saturating_sub(last).as_secs_f64());
        self.heartbeat_age.set(age);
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
    fn stops_and_a_robot_carried_away_are_counted_by_kind() {
        let metrics = AgentMetrics::new("r1");
        let event = |kind| Event {
            t_ns: 0,
            kind,
            level: Level::Error,
            mode: Mode::Idle,
            message: String::new(),
        };
        metrics.events(&[
            event(EventKind::CarriedAway),
            event(EventKind::Fault),
            event(EventKind::CarriedAway),
            event(EventKind::GoalReached),
        ]);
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
