//! One robot's series: what its control loop, its command inbox and its watchdog
//! report. A single agent registers them bare (`vibrobot_agent_mode{mode="idle"}`); a
//! fleet registers each once, with a `robot` label for every robot of the process
//! (`vibrobot_agent_mode{robot="r7",mode="idle"}`), as one exporter of many targets
//! does. Each robot holds its own handles to its series, so an update is an atomic
//! store: no lookup, no lock.

use prometheus_client::encoding::{EncodeLabelSet, LabelSetEncoder};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::TypedMetric;
use prometheus_client::registry::{Metric, Registry, Unit};
use proto::Mode;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

pub(super) type FloatGauge = Gauge<f64, AtomicU64>;

/// Whose series these are: the process's one robot, or each of a fleet's.
pub(super) enum Robots<'a> {
    One,
    Fleet(&'a [Arc<str>]),
}

/// A label set of an optional `robot` and at most one more fixed-name label.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(super) struct Labels {
    pub(super) robot: Option<Arc<str>>,
    pub(super) other: Option<(&'static str, &'static str)>,
}

impl EncodeLabelSet for Labels {
    fn encode(&self, encoder: &mut LabelSetEncoder) -> Result<(), std::fmt::Error> {
        if let Some(robot) = &self.robot {
            [("robot", &**robot)].encode(encoder)?;
        }
        if let Some(pair) = self.other {
            [pair].encode(encoder)?;
        }
        Ok(())
    }
}

/// A metric's name, help and unit.
pub(super) struct Describe<'a> {
    pub(super) name: &'a str,
    pub(super) help: &'a str,
    pub(super) unit: Option<Unit>,
}

pub(super) fn register(registry: &mut Registry, what: Describe<'_>, metric: impl Metric) {
    match what.unit {
        Some(unit) => registry.register_with_unit(what.name, what.help, unit, metric),
        None => registry.register(what.name, what.help, metric),
    }
}

/// A per-robot metric as registered: bare for the process's one robot, or a family
/// with a `robot` label for a fleet's.
enum Registered<M> {
    Bare(M),
    Labelled(Family<Labels, M>),
}

impl<M> Registered<M>
where
    M: Metric + TypedMetric + Default + Clone,
{
    fn new(registry: &mut Registry, what: Describe<'_>, robots: &Robots<'_>) -> Registered<M> {
        match robots {
            Robots::One => {
                let metric = M::default();
                register(registry, what, metric.clone());
                Registered::Bare(metric)
            }
            Robots::Fleet(_) => {
                let family = Family::<Labels, M>::default();
                register(registry, what, family.clone());
                Registered::Labelled(family)
            }
        }
    }

    /// The handle of `robot`'s series (`None`: the one robot).
    fn of(&self, robot: Option<&Arc<str>>) -> M {
        match self {
            Registered::Bare(metric) => metric.clone(),
            Registered::Labelled(family) => family
                .get_or_create(&Labels {
                    robot: robot.cloned(),
                    other: None,
                })
                .clone(),
        }
    }
}

/// One robot's series.
#[derive(Debug, Clone)]
pub(super) struct RobotSeries {
    /// One gauge per `Mode::ALL`, in its order.
    pub(super) mode: Vec<Gauge>,
    pub(super) drive_hz: FloatGauge,
    pub(super) natural_hz: FloatGauge,
    pub(super) backslip: FloatGauge,
    pub(super) speed: FloatGauge,
    pub(super) odometry: FloatGauge,
    pub(super) heartbeat_age: FloatGauge,
    pub(super) link_frames: Gauge<i64>,
    pub(super) link_crc_errors: Gauge<i64>,
    pub(super) link_resyncs: Gauge<i64>,
    pub(super) reconnects: Counter,
    pub(super) failsafes: Counter,
    pub(super) faults: Counter,
    pub(super) carried_away: Counter,
    pub(super) commands_dropped: Counter,
    pub(super) states: Counter,
}

/// Every per-robot metric, registered once.
struct Families {
    mode: Family<Labels, Gauge>,
    drive_hz: Registered<FloatGauge>,
    natural_hz: Registered<FloatGauge>,
    backslip: Registered<FloatGauge>,
    speed: Registered<FloatGauge>,
    odometry: Registered<FloatGauge>,
    heartbeat_age: Registered<FloatGauge>,
    link_frames: Registered<Gauge<i64>>,
    link_crc_errors: Registered<Gauge<i64>>,
    link_resyncs: Registered<Gauge<i64>>,
    reconnects: Registered<Counter>,
    failsafes: Registered<Counter>,
    faults: Registered<Counter>,
    carried_away: Registered<Counter>,
    commands_dropped: Registered<Counter>,
    states: Registered<Counter>,
}

impl Families {
    fn new(registry: &mut Registry, robots: &Robots<'_>) -> Families {
        let mode = Family::<Labels, Gauge>::default();
        register(
            registry,
            Describe {
                name: "mode",
                help: "1 for the controller's current mode, 0 for the others",
                unit: None,
            },
            mode.clone(),
        );
        let d = |name, help, unit| Describe { name, help, unit };
        let hertz = || Some(Unit::Other("hertz".to_owned()));
        Families {
            mode,
            drive_hz: Registered::new(
                registry,
                d("drive_frequency", "Rotor frequency commanded to the motor", hertz()),
                robots,
            ),
            natural_hz: Registered::new(
                registry,
                d(
                    "natural_frequency",
                    "The controller's estimate of the effective resonance",
                    hertz(),
                ),
                robots,
            ),
            backslip: Registered::new(
                registry,
                d(
                    "backslip_ratio",
                    "Backward slip per distance rolled, over the last second",
                    None,
                ),
                robots,
            ),
            speed: Registered::new(
                registry,
                d(
                    "chassis_velocity",
                    "Chassis speed, forward positive",
                    Some(Unit::Other("meters_per_second".to_owned())),
                ),
                robots,
            ),
            odometry: Registered::new(
                registry,
                d(
                    "odometry",
                    "Ground distance since start, signed",
                    Some(Unit::Meters),
                ),
                robots,
            ),
            heartbeat_age: Registered::new(
                registry,
                d(
                    "heartbeat_age",
                    "Since the commanding station's last heartbeat (0 before any command)",
                    Some(Unit::Seconds),
                ),
                robots,
            ),
            link_frames: Registered::new(
                registry,
                d(
                    "link_frames",
                    "Serial link: valid frames from the board since start",
                    None,
                ),
                robots,
            ),
            link_crc_errors: Registered::new(
                registry,
                d(
                    "link_crc_errors",
                    "Serial link: frames rejected by their CRC since start",
                    None,
                ),
                robots,
            ),
            link_resyncs: Registered::new(
                registry,
                d(
                    "link_resyncs",
                    "Serial link: decoder resynchronisations since start",
                    None,
                ),
                robots,
            ),
            reconnects: Registered::new(
                registry,
                d(
                    "backend_reconnects",
                    "Times the backend came back after a fault",
                    None,
                ),
                robots,
            ),
            failsafes: Registered::new(
                registry,
                d(
                    "failsafes",
                    "Failsafe stops (the commanding station went silent)",
                    None,
                ),
                robots,
            ),
            faults: Registered::new(
                registry,
                d(
                    "faults",
                    "Fault stops (the backend failed, or its data was not finite)",
                    None,
                ),
                robots,
            ),
            carried_away: Registered::new(
                registry,
                d(
                    "carried_away",
                    "Times a load or a slope carried the robot on with its drive off (nothing on board can stop it)",
                    None,
                ),
                robots,
            ),
            commands_dropped: Registered::new(
                registry,
                d(
                    "commands_dropped",
                    "Commands dropped unanswered: more were waiting for the control loop than it holds (256; stops 1280)",
                    None,
                ),
                robots,
            ),
            states: Registered::new(
                registry,
                d("states_published", "State messages published", None),
                robots,
            ),
        }
    }

    fn of(&self, robot: Option<&Arc<str>>) -> RobotSeries {
        // Every mode at 0 from the first scrape, so that a robot's modes are all there.
        let mode = Mode::ALL
            .iter()
            .map(|m| {
                self.mode
                    .get_or_create(&Labels {
                        robot: robot.cloned(),
                        other: Some(("mode", m.name())),
                    })
                    .clone()
            })
            .collect();
        RobotSeries {
            mode,
            drive_hz: self.drive_hz.of(robot),
            natural_hz: self.natural_hz.of(robot),
            backslip: self.backslip.of(robot),
            speed: self.speed.of(robot),
            odometry: self.odometry.of(robot),
            heartbeat_age: self.heartbeat_age.of(robot),
            link_frames: self.link_frames.of(robot),
            link_crc_errors: self.link_crc_errors.of(robot),
            link_resyncs: self.link_resyncs.of(robot),
            reconnects: self.reconnects.of(robot),
            failsafes: self.failsafes.of(robot),
            faults: self.faults.of(robot),
            carried_away: self.carried_away.of(robot),
            commands_dropped: self.commands_dropped.of(robot),
            states: self.states.of(robot),
        }
    }
}

/// Registers every robot's series: one `RobotSeries` a robot, in `robots`' order.
pub(super) fn register_robots(registry: &mut Registry, robots: &Robots<'_>) -> Vec<RobotSeries> {
    let families = Families::new(registry, robots);
    match robots {
        Robots::One => vec![families.of(None)],
        Robots::Fleet(ids) => ids.iter().map(|id| families.of(Some(id))).collect(),
    }
}
