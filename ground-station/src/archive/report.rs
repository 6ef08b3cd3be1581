//! `ground-station report`: a mission summarised in numbers and a plot.

use super::ArchiveError;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One robot's mission.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotReport {
    pub robot_id: String,
    pub states: u64,
    /// Robot time from the first to the last recorded state.
    pub duration_s: f64,
    /// Net ground distance (odometry, forward positive).
    pub distance_m: f64,
    /// Distance travelled either way, counted in moves of at least
    /// [`PATH_RESOLUTION_M`] (the odometry's noise is not a path) and the last move
    /// short of it: never shorter than `distance_m`.
    pub path_length_m: f64,
    pub mean_speed_m_s: f64,
    pub max_speed_m_s: f64,
    /// Means over the states in which the robot was driving.
    pub mean_drive_freq_hz: f64,
    pub mean_natural_freq_hz: f64,
    pub peak_transmitted_force_n: f64,
    pub mean_backslip_ratio: f64,
    pub max_backslip_ratio: f64,
    pub failsafe_events: u64,
    pub fault_events: u64,
    pub commands: u64,
    /// What the robot last said about itself in the mission (`/robots/{id}/info`): its
    /// agent's version and settings and its robot.toml; `null` if it said nothing (an
    /// agent from before 2026-12-25, or a mission recorded before).
    pub info: Option<proto::RobotInfo>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub file: String,
    pub robots: Vec<RobotReport>,
    /// The operators' markers, in time order.
    pub markers: Vec<MarkerReport>,
    /// False when the file cannot be read to its end (a mission still being recorded
    /// ends in the middle of its next chunk; a crash leaves one cut short): the report
    /// covers what comes before.
    pub complete: bool,
}

/// A marker set with `POST /missions/current/markers`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerReport {
    /// When the station took it, RFC 3339 and ns since the Unix epoch.
    pub time: String,
    pub time_ns: u64,
    /// Seconds after the mission's first message.
    pub mission_time_s: f64,
    pub label: String,
}

/// Whose time series [`report`] keeps for a plot: a mission holds millions of states,
/// and a plot shows one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SeriesOf {
    Nobody,
    /// The robot first by id.
    FirstRobot,
    Robot(String),
}

/// Time series for the plot: (mission time s, value).
#[derive(Debug, Clone, Default)]
pub struct Series {
    pub speed: Vec<(f64, f64)>,
    pub drive_freq: Vec<(f64, f64)>,
    pub stroke: Vec<(f64, f64)>,
}

/// One robot's figures, taken state by state: a mission file holds millions of states,
/// and only the plot's three series are kept, for the robots that are plotted.
#[derive(Default)]
struct Acc {
    keeps_series: bool,
    states: u64,
    /// Robot time and odometry of the first state and of the last.
    first: Option<(u64, f64)>,
    last: (u64, f64),
    path: PathLength,
    max_speed: f64,
    peak_force: f64,
    max_backslip: f64,
    /// Means over the states in which the robot was driving.
    drive_freq: Mean,
    natural_freq: Mean,
    backslip: Mean,
    series: Series,
    failsafe: u64,
    fault: u64,
    commands: u64,
    info: Option<proto::RobotInfo>,
}

impl Acc {
    fn add(&mut self, state: &proto::State) {
        let (first_ns, _) = *self.first.get_or_insert((state.t_ns, state.odometry_m));
        self.last = (state.t_ns, state.odometry_m);
        self.states += 1;
        self.path.to(state.odometry_m);
        self.max_speed = self.max_speed.max(state.chassis_velocity_m_s.abs());
        self.peak_force = self.peak_force.max(state.transmitted_force_n);
        self.max_backslip = self.max_backslip.max(state.backslip_ratio);
        if driving(state) {
            self.drive_freq.add(state.drive_freq_hz);
            if state.natural_freq_hz > 0.0 {
                self.natural_freq.add(state.natural_freq_hz);
            }
            self.backslip.add(state.backslip_ratio);
        }
        if !self.keeps_series {
            return;
        }
        let t = state.t_ns.saturating_sub(first_ns) as f64 * 1e-9;
        self.series.speed.push((t, state.chassis_velocity_m_s));
        self.series.drive_freq.push((t, state.drive_freq_hz));
        self.series.stroke.push((t, state.stroke_amplitude_m * 1e3));
    }
}

/// A running mean.
#[derive(Default)]
struct Mean {
    sum: f64,
    n: u64,
}

impl Mean {
    fn add(&mut self, value: f64) {
        self.sum += value;
        self.n += 1;
    }

    fn get(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }
}

/// Reads `path` and summarises every robot in it: a complete or recovered mission, or
/// one still being recorded or cut short, up to where it can no longer be read
/// ([`Report::complete`] says which); with the time series of the robots `series_of`
/// names.
pub fn report(
    path: &Path,
    series_of: &SeriesOf,
) -> Result<(Report, BTreeMap<String, Series>), ArchiveError> {
    let mut messages =
        super::mission_file::Readable::new(super::mission_file::MissionFile::open(path)?);
    let mut robots: BTreeMap<String, Acc> = BTreeMap::new();
    let mut markers = Vec::new();
    let mut first_ns: Option<u64> = None;
    for message in &mut messages {
        first_ns = Some(first_ns.map_or(message.log_time, |t| t.min(message.log_time)));
        let topic = message.channel.topic.as_str();
        let Some((robot, channel)) = super::Topic::parse(topic) else {
            continue;
        };
        if channel == super::Topic::Markers {
            let log: serde_json::Value = serde_json::from_slice(&message.data).unwrap_or_default();
            markers.push((
                message.log_time,
                log["message"].as_str().unwrap_or_default().to_owned(),
            ));
            continue;
        }
        if !robots.contains_key(robot) {
            let keeps_series = match series_of {
                SeriesOf::Nobody => false,
                SeriesOf::Robot(id) => id == robot,
                // A robot is met at its first message: one first by id so far takes
                // the series over from the one before, which has no more use for its.
                SeriesOf::FirstRobot => match robots.first_entry() {
                    Some(mut first) if first.key().as_str() > robot => {
                        let first = first.get_mut();
                        first.keeps_series = false;
                        first.series = Series::default();
                        true
                    }
                    Some(_) => false,
                    None => true,
                },
            };
            robots.insert(
                robot.to_owned(),
                Acc {
                    keeps_series,
                    ..Acc::default()
                },
            );
        }
        let Some(acc) = robots.get_mut(robot) else {
            continue;
        };
        match channel {
            super::Topic::State => {
                let state: proto::State =
                    serde_json::from_slice(&message.data).map_err(|source| {
                        ArchiveError::UnreadableState {
                            topic: topic.to_owned(),
                            source,
                        }
                    })?;
                acc.add(&state);
            }
            super::Topic::Events => {
                let log: serde_json::Value =
                    serde_json::from_slice(&message.data).unwrap_or_default();
                let name = log["name"].as_str().unwrap_or_default();
                if name.ends_with("/failsafe") {
                    acc.failsafe += 1;
                } else if name.ends_with("/fault") {
                    acc.fault += 1;
                }
            }
            super::Topic::Commands => acc.commands += 1,
            // Checked as the station checked it when it came: a file may be anyone's.
            super::Topic::Info => {
                if let Some(info) = serde_json::from_slice::<proto::RobotInfo>(&message.data)
                    .ok()
                    .filter(proto::RobotInfo::is_plausible)
                {
                    acc.info = Some(info);
                }
            }
            super::Topic::Markers => {}
        }
    }
    let mut series = BTreeMap::new();
    let reports = robots
        .into_iter()
        .map(|(robot_id, acc)| {
            let keeps_series = acc.keeps_series;
            let (report, s) = summarise(&robot_id, acc);
            if keeps_series {
                series.insert(robot_id, s);
            }
            report
        })
        .collect();
    Ok((
        Report {
            file: path.display().to_string(),
            robots: reports,
            markers: marker_reports(markers, first_ns.unwrap_or(0)),
            complete: messages.read_whole(),
        },
        series,
    ))
}

fn marker_reports(mut markers: Vec<(u64, String)>, first_ns: u64) -> Vec<MarkerReport> {
    markers.sort_by_key(|(time_ns, _)| *time_ns);
    markers
        .into_iter()
        .map(|(time_ns, label)| MarkerReport {
            time: super::rfc3339(time_ns),
            time_ns,
            mission_time_s: time_ns.saturating_sub(first_ns) as f64 * 1e-9,
            label,
        })
        .collect()
}

/// The smallest move the path length counts. A robot standing still reads a few
/// hundredths of a millimetre back and forth; summed over an hour of states at 50 Hz
/// that would be metres of a path never travelled. A millimetre is far above that
/// noise, and what it leaves out of a real path is under a millimetre a turn.
pub const PATH_RESOLUTION_M: f64 = 1e-3;

/// The distance travelled either way along the odometry: the moves of at least
/// [`PATH_RESOLUTION_M`] from where the last one ended, and the last one short of it.
#[derive(Default)]
struct PathLength {
    at: Option<f64>,
    length: f64,
}

impl PathLength {
    fn to(&mut self, x: f64) {
        let at = *self.at.get_or_insert(x);
        let moved = (x - at).abs();
        if moved >= PATH_RESOLUTION_M {
            self.length += moved;
            self.at = Some(x);
        }
    }

    /// The path to `last`, the final position: the counted moves and the one since
    /// them, under the resolution, so that the path is never shorter than the distance.
    fn to_the_end(&self, last: f64) -> f64 {
        self.length + self.at.map_or(0.0, |at| (last - at).abs())
    }
}

fn driving(state: &proto::State) -> bool {
    matches!(
        state.mode,
        proto::Mode::Identifying | proto::Mode::Tracking | proto::Mode::Limiting
    )
}

fn summarise(robot_id: &str, acc: Acc) -> (RobotReport, Series) {
    let (first_ns, first_odometry) = acc.first.unwrap_or_default();
    let (last_ns, last_odometry) = if acc.first.is_some() {
        acc.last
    } else {
        (0, 0.0)
    };
    let duration_s = last_ns.saturating_sub(first_ns) as f64 * 1e-9;
    let distance_m = last_odometry - first_odometry;
    let report = RobotReport {
        robot_id: robot_id.to_owned(),
        states: acc.states,
        duration_s,
        distance_m,
        path_length_m: acc.path.to_the_end(last_odometry),
        mean_speed_m_s: if duration_s > 0.0 {
            distance_m / duration_s
        } else {
            0.0
        },
        max_speed_m_s: acc.max_speed,
        mean_drive_freq_hz: acc.drive_freq.get(),
        mean_natural_freq_hz: acc.natural_freq.get(),
        peak_transmitted_force_n: acc.peak_force,
        mean_backslip_ratio: acc.backslip.get(),
        max_backslip_ratio: acc.max_backslip,
        failsafe_events: acc.failsafe,
        fault_events: acc.fault,
        commands: acc.commands,
        info: acc.info,
    };
    (report, acc.series)
}

/// Speed, drive frequency and stroke over time, one robot, into `out`.
pub fn plot(robot_id: &str, series: &Series, out: &Path) -> Result<(), ArchiveError> {
    use sim_backend::plot::{stacked_plot, Panel};
    Ok(stacked_plot(
        out,
        &format!("mission of robot {robot_id}"),
        "mission time [s]",
        &[
            Panel {
                y_label: "chassis speed [m/s]",
                points: &series.speed,
            },
            Panel {
                y_label: "drive frequency [Hz]",
                points: &series.drive_freq,
            },
            Panel {
                y_label: "stroke amplitude [mm]",
                points: &series.stroke,
            },
        ],
    )?)
}

#[cfg(test)]
mod tests {
    use super::super::{Recorder, Topic};
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_file_cut_short_is_reported_up_to_the_cut_and_said_to_be_incomplete() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("m.mcap");
        let recorder = Recorder::create(&path, 0, Arc::default()).unwrap();
        let state = serde_json::to_vec(&proto::State::default()).unwrap();
        for t in 0..20u64 {
            assert!(recorder.record_waiting("r1", Topic::State, t, t, state.clone()));
        }
        recorder.finish().unwrap();
        let (whole, _) = report(&path, &SeriesOf::Nobody).unwrap();
        assert!(whole.complete);
        assert_eq!(whole.robots[0].states, 20);

        // Cut inside a chunk, as a crash or the writer's next chunk leaves it.
        let bytes = std::fs::read(&path).unwrap();
        let cut = scratch.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let (part, _) = report(&cut, &SeriesOf::Nobody).unwrap();
        assert!(!part.complete);
        assert!(part.robots.iter().all(|r| r.states <= 20));
    }

    #[test]
    fn the_path_counts_moves_either_way_and_not_the_odometry_s_noise() {
        // 0.0005 mm of noise either side of the truth, each state.
        let noise = |i: usize| if i % 2 == 0 { 5e-5 } else { -5e-5 };
        let states = |odometry: &dyn Fn(usize) -> f64, n: usize| {
            let mut acc = Acc::default();
            for i in 0..n {
                acc.add(&proto::State {
                    t_ns: i as u64 * 20_000_000,
                    odometry_m: odometry(i) + noise(i),
                    ..proto::State::default()
                });
            }
            acc
        };
        // A minute standing still.
        let (still, _) = summarise("r1", states(&|_| 0.0, 3000));
        assert!(still.path_length_m < 1e-3, "{}", still.path_length_m);
        // 0.3 m forward in 30 s, then 0.1 m back in 10 s.
        let there_and_back = |i: usize| {
            let t = i as f64 * 0.02;
            if t < 30.0 {
                0.01 * t
            } else {
                0.3 - 0.01 * (t - 30.0)
            }
        };
        let (moved, _) = summarise("r1", states(&there_and_back, 2000));
        assert!(
            (moved.path_length_m - 0.4).abs() < 3e-3,
            "{}",
            moved.path_length_m
        );
        assert!(
            (moved.distance_m - 0.2).abs() < 1e-3,
            "{}",
            moved.distance_m
        );
    }

    #[test]
    fn the_path_is_never_shorter_than_the_distance() {
        // 49.5 mm forward in steps of a tenth of a millimetre: until 2026-12-25 the last
        // half millimetre, under the path's resolution, was left out, and the report
        // said "distance 0.050 m (path 0.049 m)".
        for end_mm in [49.5, 0.4, 1.0, 12.3] {
            let mut acc = Acc::default();
            let steps = (end_mm * 10.0_f64).round() as usize;
            for i in 0..=steps {
                acc.add(&proto::State {
                    t_ns: i as u64 * 20_000_000,
                    odometry_m: i as f64 * 1e-4,
                    ..proto::State::default()
                });
            }
            let (report, _) = summarise("r1", acc);
            assert!(
                report.path_length_m >= report.distance_m.abs() - 1e-12,
                "{end_mm} mm: path {} < distance {}",
                report.path_length_m,
                report.distance_m
            );
            assert!(
                (report.path_length_m - end_mm * 1e-3).abs() < 1e-9,
                "{end_mm} mm"
            );
        }
    }

    #[test]
    fn series_are_kept_for_the_plotted_robot_only_and_the_figures_do_not_change() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("m.mcap");
        let recorder = Recorder::create(&path, 0, Arc::default()).unwrap();
        // r2 is met first, then r10, then r1: the first by id comes last.
        for (robot, states) in [("r2", 5u64), ("r10", 7), ("r1", 3)] {
            for t in 0..states {
                let state = proto::State {
                    t_ns: t * 20_000_000,
                    odometry_m: t as f64 * 0.01,
                    ..proto::State::default()
                };
                let state = serde_json::to_vec(&state).unwrap();
                assert!(recorder.record_waiting(robot, Topic::State, t, t, state));
            }
        }
        recorder.finish().unwrap();
        let kept = |series_of: SeriesOf| {
            let (report, series) = report(&path, &series_of).unwrap();
            let lengths: Vec<(String, usize)> = series
                .into_iter()
                .map(|(id, s)| (id, s.speed.len()))
                .collect();
            (report, lengths)
        };
        let (figures, none) = kept(SeriesOf::Nobody);
        assert!(none.is_empty(), "{none:?}");
        let (first_figures, first) = kept(SeriesOf::FirstRobot);
        assert_eq!(first, [("r1".to_owned(), 3)]);
        let (_, r10) = kept(SeriesOf::Robot("r10".into()));
        assert_eq!(r10, [("r10".to_owned(), 7)]);
        assert_eq!(figures, first_figures);
        let states: Vec<u64> = figures.robots.iter().map(|r| r.states).collect();
        assert_eq!(states, [3, 7, 5], "r1, r10, r2");
    }
}
