//! `GET /metrics`: the station's health in Prometheus' text exposition (OpenMetrics),
//! one registry per station (tests run several in one process). What handlers count as
//! it happens (commands, clients, dropped frames) lives in [`StationMetrics`]; what can
//! be read when Prometheus asks (the fleet, the archive, the ingest) is read then, by
//! a `Snapshot` collector, so nothing is counted twice.

use crate::archive::Archive;
use crate::fleet::Fleet;
use crate::link::StationLink;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeLabelSet, EncodeMetric};
use prometheus_client::metrics::counter::{ConstCounter, Counter};
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::{ConstGauge, Gauge};
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::metrics::info::Info;
use prometheus_client::metrics::MetricType;
use prometheus_client::registry::{Registry, Unit};
use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// The event kinds an agent raises at error level on their own (a mode change into
/// `failsafe` or `fault` comes with one of these): `vibrobot_robot_error_events_total`
/// has a series for each from a robot's first appearance.
pub const ALERTED_KINDS: [proto::EventKind; 4] = [
    proto::EventKind::Failsafe,
    proto::EventKind::Fault,
    proto::EventKind::TravelLimit,
    proto::EventKind::CarriedAway,
];

/// The content type of the exposition.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// What became of a command (`vibrobot_commands_total{result}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandOutcome {
    Accepted,
    Rejected,
    /// No ack within the ack timeout (504).
    Timeout,
    /// The robot is offline or unknown (409/404).
    Offline,
    RateLimited,
    /// Zenoh failed or the ack was unreadable (502).
    LinkError,
}

impl CommandOutcome {
    fn label(self) -> &'static str {
        match self {
            CommandOutcome::Accepted => "accepted",
            CommandOutcome::Rejected => "rejected",
            CommandOutcome::Timeout => "timeout",
            CommandOutcome::Offline => "offline",
            CommandOutcome::RateLimited => "rate_limited",
            CommandOutcome::LinkError => "link_error",
        }
    }
}

/// Which live feed a client follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Endpoint {
    WebSocket,
    Foxglove,
}

impl Endpoint {
    fn label(self) -> &'static str {
        match self {
            Endpoint::WebSocket => "websocket",
            Endpoint::Foxglove => "foxglove",
        }
    }
}

/// Why a client did not get a frame (`vibrobot_frames_dropped_total{reason}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    /// The client fell behind and its buffer overflowed.
    SlowClient,
    /// A newer state of the same robot replaced it (the client asked for `?hz=N`).
    Throttled,
}

impl DropReason {
    fn label(self) -> &'static str {
        match self {
            DropReason::SlowClient => "slow_client",
            DropReason::Throttled => "throttled",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct ResultLabel {
    result: &'static str,
}

impl EncodeLabelSet for ResultLabel {
    fn encode(
        &self,
        encoder: &mut prometheus_client::encoding::LabelSetEncoder,
    ) -> Result<(), std::fmt::Error> {
        [("result", self.result)].encode(encoder)
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct DropLabels {
    endpoint: &'static str,
    reason: &'static str,
}

impl EncodeLabelSet for DropLabels {
    fn encode(
        &self,
        encoder: &mut prometheus_client::encoding::LabelSetEncoder,
    ) -> Result<(), std::fmt::Error> {
        [("endpoint", self.endpoint), ("reason", self.reason)].encode(encoder)
    }
}

/// Command latency buckets: 0.5 ms to about 4 s.
fn latency_buckets() -> impl Iterator<Item = f64> {
    exponential_buckets(0.000_5, 2.0, 14)
}

/// The station's registry and the metrics its handlers update.
#[derive(Debug)]
pub struct StationMetrics {
    registry: Registry,
    commands: Family<ResultLabel, Counter>,
    command_latency: Histogram,
    clients: [Gauge; 2],
    frames_dropped: Family<DropLabels, Counter>,
    /// What the scrape reads from the fleet, link and archive; set once they exist.
    sources: Arc<OnceLock<Sources>>,
}

impl Default for StationMetrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("vibrobot");
        registry.register(
            "build",
            "The station's version",
            Info::new([("version", env!("CARGO_PKG_VERSION"))]),
        );
        let commands = Family::<ResultLabel, Counter>::default();
        registry.register(
            "commands",
            "Commands by what became of them (stops included)",
            commands.clone(),
        );
        let command_latency = Histogram::new(latency_buckets());
        registry.register_with_unit(
            "command_latency",
            "From sending a command to its robot's ack",
            Unit::Seconds,
            command_latency.clone(),
        );
        let clients = [Gauge::default(), Gauge::default()];
        registry.register(
            "websocket_clients",
            "Clients following /ws or /robots/{id}/ws",
            clients[0].clone(),
        );
        registry.register(
            "foxglove_clients",
            "Clients on the Foxglove endpoint",
            clients[1].clone(),
        );
        let frames_dropped = Family::<DropLabels, Counter>::default();
        registry.register(
            "frames_dropped",
            "Live frames a client did not get, by endpoint and reason",
            frames_dropped.clone(),
        );
        let sources = Arc::new(OnceLock::new());
        registry.register_collector(Box::new(Snapshot {
            sources: sources.clone(),
        }));
        StationMetrics {
            registry,
            commands,
            command_latency,
            clients,
            frames_dropped,
            sources,
        }
    }
}

impl StationMetrics {
    /// Lets the scrape read the fleet, the link and the archive.
    pub fn attach(&self, fleet: Arc<Fleet>, link: Arc<StationLink>, archive: Option<Arc<Archive>>) {
        let _ = self.sources.set(Sources {
            fleet,
            link,
            archive,
            zenoh_links: Arc::default(),
        });
    }

    pub fn command(&self, outcome: CommandOutcome) {
        self.commands
            .get_or_create(&ResultLabel {
                result: outcome.label(),
            })
            .inc();
    }

    pub fn command_latency(&self, latency: Duration) {
        self.command_latency.observe(latency.as_secs_f64());
    }

    pub fn frames_dropped(&self, endpoint: Endpoint, reason: DropReason, count: u64) {
        self.frames_dropped
            .get_or_create(&DropLabels {
                endpoint: endpoint.label(),
                reason: reason.label(),
            })
            .inc_by(count);
    }

    /// Counts a client of `endpoint` while the guard lives.
    pub fn client(&self, endpoint: Endpoint) -> ClientGuard {
        let gauge = self.clients[endpoint as usize].clone();
        gauge.inc();
        ClientGuard(gauge)
    }

    /// The exposition text. `zenoh_links` (routers, peers) is read by the caller, since
    /// Zenoh answers asynchronously.
    pub fn encode(&self, zenoh_links: (usize, usize)) -> Result<String, std::fmt::Error> {
        if let Some(sources) = self.sources.get() {
            sources
                .zenoh_links
                .0
                .store(zenoh_links.0, Ordering::Relaxed);
            sources
                .zenoh_links
                .1
                .store(zenoh_links.1, Ordering::Relaxed);
        }
        let mut text = String::new();
        prometheus_client::encoding::text::encode(&mut text, &self.registry)?;
        Ok(text)
    }
}

/// Keeps a client counted; dropping it (the session ends) stops counting.
#[derive(Debug)]
pub struct ClientGuard(Gauge);

impl Drop for ClientGuard {
    fn drop(&mut self) {
        self.0.dec();
    }
}

#[derive(Debug)]
struct Sources {
    fleet: Arc<Fleet>,
    link: Arc<StationLink>,
    archive: Option<Arc<Archive>>,
    zenoh_links: Arc<(
        std::sync::atomic::AtomicUsize,
        std::sync::atomic::AtomicUsize,
    )>,
}

/// Reads, at each scrape, what other parts already count.
#[derive(Debug)]
struct Snapshot {
    sources: Arc<OnceLock<Sources>>,
}

fn gauge(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    unit: Option<&Unit>,
    value: i64,
) -> Result<(), std::fmt::Error> {
    let metric = encoder.encode_descriptor(name, help, unit, MetricType::Gauge)?;
    ConstGauge::new(value).encode(metric)
}

fn counter(
    encoder: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    unit: Option<&Unit>,
    value: u64,
) -> Result<(), std::fmt::Error> {
    let metric = encoder.encode_descriptor(name, help, unit, MetricType::Counter)?;
    ConstCounter::new(value).encode(metric)
}

fn count(value: usize) -> i64 {
    i64::try_from(value).unwrap_or(i64::MAX)
}

impl Collector for Snapshot {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        let Some(sources) = self.sources.get() else {
            return Ok(());
        };
        let robots = sources.fleet.counts();
        let online = robots.iter().filter(|r| r.online).count();
        gauge(
            &mut encoder,
            "robots_online",
            "Robots holding a presence token",
            None,
            count(online),
        )?;
        gauge(
            &mut encoder,
            "robots_known",
            "Robots in the fleet table, online or not",
            None,
            count(robots.len()),
        )?;
        {
            let mut family = encoder.encode_descriptor(
                "robot_online",
                "1 while the robot holds a presence token",
                None,
                MetricType::Gauge,
            )?;
            for robot in &robots {
                let labels = [("robot", robot.id.as_str())];
                ConstGauge::new(i64::from(robot.online)).encode(family.encode_family(&labels)?)?;
            }
        }
        {
            // What each robot's agent said of itself: which versions a fleet runs, before
            // an upgrade (stations and agents go together).
            let mut family = encoder.encode_descriptor(
                "robot",
                "The robot's agent: its version, protocol and backend (robots that said)",
                None,
                MetricType::Info,
            )?;
            for robot in &robots {
                if let Some(agent) = &robot.agent {
                    let protocol = agent.protocol_version.to_string();
                    let labels = [
                        ("robot", robot.id.as_str()),
                        ("agent_version", agent.agent_version.as_str()),
                        ("protocol_version", protocol.as_str()),
                        ("backend", agent.backend),
                    ];
                    family.encode_info(&labels)?;
                }
            }
        }
        {
            let mut family = encoder.encode_descriptor(
                "robot_states_received",
                "States received per robot",
                None,
                MetricType::Counter,
            )?;
            for robot in &robots {
                let labels = [("robot", robot.id.as_str())];
                ConstCounter::new(robot.states_received).encode(family.encode_family(&labels)?)?;
            }
        }
        {
            let mut family = encoder.encode_descriptor(
                "robot_events_received",
                "Events received per robot",
                None,
                MetricType::Counter,
            )?;
            for robot in &robots {
                let labels = [("robot", robot.id.as_str())];
                ConstCounter::new(robot.events_received).encode(family.encode_family(&labels)?)?;
            }
        }
        {
            // The kinds an agent raises as errors are there from the start, at 0, so that
            // `increase()` sees the first (a series born at 1 shows no increase); other
            // kinds only once they happened: a fleet's errors are few, its robots many.
            let mut family = encoder.encode_descriptor(
                "robot_error_events",
                "Error-level events received per robot, by kind (failsafe, fault, travel_limit, carried_away, ...)",
                None,
                MetricType::Counter,
            )?;
            for robot in &robots {
                for (kind, count) in proto::EventKind::ALL.iter().zip(robot.error_events) {
                    if count > 0 || ALERTED_KINDS.contains(kind) {
                        let labels = [("robot", robot.id.as_str()), ("kind", kind.name())];
                        ConstCounter::new(count).encode(family.encode_family(&labels)?)?;
                    }
                }
            }
        }
        {
            let mut family = encoder.encode_descriptor(
                "robot_state_age",
                "Time since the robot's last state",
                Some(&Unit::Seconds),
                MetricType::Gauge,
            )?;
            for robot in &robots {
                if let Some(age) = robot.state_age {
                    let labels = [("robot", robot.id.as_str())];
                    ConstGauge::new(age.as_secs_f64()).encode(family.encode_family(&labels)?)?;
                }
            }
        }
        counter(
            &mut encoder,
            "messages_refused",
            "States and events refused: from an id without a presence token, or past the fleet cap",
            None,
            sources.fleet.refused(),
        )?;
        counter(
            &mut encoder,
            "messages_malformed",
            "States and events that could not be decoded: garbage, or a robot on another version of the wire",
            None,
            sources.link.malformed(),
        )?;
        counter(
            &mut encoder,
            "states_over_rate",
            "Live robots' states dropped before the ingest queue for coming faster than twice any agent's telemetry rate (2000/s)",
            None,
            sources.link.states_over_rate(),
        )?;
        counter(
            &mut encoder,
            "ingest_dropped",
            "Messages dropped because the ingest queue was full",
            None,
            sources.link.ingest_dropped(),
        )?;
        {
            let mut family = encoder.encode_descriptor(
                "zenoh_links",
                "Zenoh routers and peers this station has a link to",
                None,
                MetricType::Gauge,
            )?;
            let (routers, peers) = (
                sources.zenoh_links.0.load(Ordering::Relaxed),
                sources.zenoh_links.1.load(Ordering::Relaxed),
            );
            ConstGauge::new(count(routers)).encode(family.encode_family(&[("kind", "router")])?)?;
            ConstGauge::new(count(peers)).encode(family.encode_family(&[("kind", "peer")])?)?;
        }
        if let Some(archive) = &sources.archive {
            let totals = archive.totals();
            counter(
                &mut encoder,
                "archive_messages_written",
                "Messages written to mission files",
                None,
                totals.written.load(Ordering::Relaxed),
            )?;
            counter(
                &mut encoder,
                "archive_messages_lost",
                "Messages the archive lost (its queue was full, or a write failed)",
                None,
                totals.lost.load(Ordering::Relaxed),
            )?;
            counter(
                &mut encoder,
                "archive_written",
                "Message bytes written to mission files, before compression",
                Some(&Unit::Bytes),
                totals.bytes.load(Ordering::Relaxed),
            )?;
            gauge(
                &mut encoder,
                "archive_file_size",
                "Size of the mission file being recorded (0 when none is)",
                Some(&Unit::Bytes),
                archive
                    .current_file_size()
                    .map_or(0, |size| i64::try_from(size).unwrap_or(i64::MAX)),
            )?;
            gauge(
                &mut encoder,
                "archive_index",
                &format!(
                    "The MCAP writer's in-memory index of the file being recorded, estimated; the file splits at {} MiB",
                    crate::archive::INDEX_BUDGET_BYTES >> 20
                ),
                Some(&Unit::Bytes),
                archive
                    .current_index_bytes()
                    .map_or(0, |size| i64::try_from(size).unwrap_or(i64::MAX)),
            )?;
            counter(
                &mut encoder,
                "archive_missions_deleted",
                "Mission files deleted to keep the archive within --archive-max-gb",
                None,
                archive.missions_deleted(),
            )?;
            gauge(
                &mut encoder,
                "archive_stalled",
                "1 while the mission being recorded cannot be written (a full disk): its messages are counted lost",
                None,
                i64::from(archive.stalled().is_some()),
            )?;
        }
        Ok(())
    }
}
