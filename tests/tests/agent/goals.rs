//! Goals and travel limits, enforced by the controller itself, on the simulator and a
//! virtual clock: where the robot really ends (the simulator's chassis, not the
//! controller's odometry) against where it was told to stop.

use proto::{CommandKind, Direction, EventKind, Goal};
use robot_agent::backend::{SimBackend, SimHandle};
use robot_agent::control::{CommandRefused, Controller, ControllerConfig, TravelLimits};
use robot_model::surface;
use sim_backend::{Load, SimConfig, Simulator};
use std::time::Duration;

const TICK: Duration = Duration::from_millis(10);

struct Rig {
    controller: Controller,
    sim: SimHandle,
    now: Duration,
    events: Vec<proto::Event>,
}

impl Rig {
    fn new(sim_config: SimConfig, limits: Option<TravelLimits>) -> Rig {
        let mut config =
            ControllerConfig::for_robot(&sim_config.robot, &sim_config.motor, &sim_config.sensors);
        config.travel_limits = limits;
        let backend = SimBackend::new(Simulator::new(sim_config).unwrap());
        let sim = backend.handle();
        Rig {
            controller: Controller::new(Box::new(backend), config),
            sim,
            now: Duration::ZERO,
            events: Vec::new(),
        }
    }

    fn on(surface_name: &str) -> Rig {
        Rig::new(
            SimConfig {
                surface: surface::preset(surface_name).unwrap(),
                ..SimConfig::default()
            },
            None,
        )
    }

    fn command(&mut self, kind: CommandKind) -> Result<(), CommandRefused> {
        self.controller.command(&kind)
    }

    fn tick(&mut self) {
        self.now += TICK;
        self.controller.tick(self.now);
        self.events.extend(self.controller.drain_events());
    }

    fn run(&mut self, seconds: f64) {
        for _ in 0..(seconds / TICK.as_secs_f64()).round() as usize {
            self.tick();
        }
    }

    /// Runs until the robot cuts its drive by itself (its speed set-point drops to 0;
    /// the rotor set-point alone is 0 while the clutches switch), `max_s` at most; the
    /// time it took.
    fn run_until_stopped(&mut self, max_s: f64) -> f64 {
        let start = self.now;
        while self.controller.state(0).speed_setpoint > 0.0 || self.now == start {
            assert!(
                (self.now - start).as_secs_f64() < max_s,
                "still driving after {max_s} s"
            );
            self.tick();
        }
        (self.now - start).as_secs_f64()
    }

    /// Where the chassis really is.
    fn x(&self) -> f64 {
        self.sim.lock().state().x
    }

    fn reached(&self, kind: EventKind) -> bool {
        self.event(kind).is_some()
    }

    fn event(&self, kind: EventKind) -> Option<&proto::Event> {
        self.events.iter().find(|e| e.kind == kind)
    }
}

fn drive_until(direction: Direction, speed: f64, until: Goal) -> CommandKind {
    CommandKind::DriveUntil {
        direction,
        speed,
        until,
    }
}

#[test]
fn distance_goals_end_within_2_cm_at_three_speeds_on_two_surfaces() {
    const GOAL_M: f64 = 0.25;
    for surface_name in ["pv", "tarmac"] {
        for speed in [0.4, 0.7, 1.0] {
            let mut rig = Rig::on(surface_name);
            let x0 = rig.x();
            rig.command(drive_until(
                Direction::Forward,
                speed,
                Goal::DistanceM(GOAL_M),
            ))
            .unwrap();
            rig.tick();
            let state = rig.controller.state(0);
            assert_eq!(state.goal, Some(Goal::DistanceM(GOAL_M)));
            assert!(state.goal_remaining > 0.2, "{}", state.goal_remaining);
            rig.run_until_stopped(60.0);
            assert!(rig.reached(EventKind::GoalReached), "{:?}", rig.events);
            assert_eq!(rig.controller.goal(), None);
            rig.run(2.0); // the coast
            let travelled = rig.x() - x0;
            let error = travelled - GOAL_M;
            eprintln!(
                "{surface_name} speed {speed}: travelled {travelled:.4} m for {GOAL_M} m ({:+.1} mm), coast {:.3} s",
                1000.0 * error,
                rig.controller.coast_s()
            );
            assert!(
                error.abs() <= 0.02_f64.max(0.02 * GOAL_M),
                "{surface_name} at speed {speed}: travelled {travelled:.4} m for a {GOAL_M} m goal"
            );
        }
    }
}

#[test]
fn a_reverse_distance_goal_counts_backwards() {
    let mut rig = Rig::on("pv");
    let x0 = rig.x();
    rig.command(drive_until(Direction::Reverse, 1.0, Goal::DistanceM(0.2)))
        .unwrap();
    rig.run_until_stopped(60.0);
    rig.run(2.0);
    let travelled = x0 - rig.x();
    assert!(
        (travelled - 0.2).abs() <= 0.02,
        "reversed {travelled:.4} m for 0.2 m"
    );
}

#[test]
fn duration_goals_end_within_one_control_period() {
    for seconds in [0.5, 2.0, 3.33] {
        let mut rig = Rig::on("tarmac");
        rig.command(drive_until(
            Direction::Forward,
            0.8,
            Goal::DurationS(seconds),
        ))
        .unwrap();
        let took = rig.run_until_stopped(10.0);
        assert!(
            took >= seconds - 1e-9 && took <= seconds + TICK.as_secs_f64() + 1e-9,
            "a {seconds} s goal stopped after {took} s"
        );
        assert!(rig.reached(EventKind::GoalReached));
    }
}

#[test]
fn a_failsafe_mid_goal_stops_and_the_goal_never_resumes() {
    let mut rig = Rig::on("pv");
    rig.command(drive_until(Direction::Forward, 1.0, Goal::DistanceM(1.0)))
        .unwrap();
    rig.run(3.0);
    let moved = rig.x();
    assert!(moved > 0.01, "moved only {moved} m");
    rig.controller.enter_failsafe("station silent");
    rig.run(2.0);
    rig.controller.clear_failsafe(); // the station is back
    rig.run(5.0);
    assert_eq!(rig.controller.drive_hz(), 0.0);
    assert_eq!(rig.controller.goal(), None);
    assert_eq!(rig.controller.state(0).goal, None);
    assert!(!rig.reached(EventKind::GoalReached));
    let still = rig.x();
    rig.run(2.0);
    assert!(
        (rig.x() - still).abs() < 1e-3,
        "the robot moved on after the failsafe"
    );
}

#[test]
fn goals_out_of_range_are_refused_and_a_stop_clears_a_goal() {
    let mut rig = Rig::on("pv");
    for bad in [
        Goal::DistanceM(0.0),
        Goal::DistanceM(f64::NAN),
        Goal::DurationS(-1.0),
    ] {
        let refused = rig
            .command(drive_until(Direction::Forward, 0.5, bad))
            .unwrap_err();
        assert!(refused.to_string().starts_with("until."), "{refused}");
    }
    rig.command(drive_until(Direction::Forward, 0.5, Goal::DurationS(30.0)))
        .unwrap();
    rig.run(1.0);
    rig.command(CommandKind::Stop).unwrap();
    assert_eq!(rig.controller.goal(), None);
}

/// The chassis' stall force: the most it pulls against a dynamometer.
fn stall_force(config: &SimConfig) -> f64 {
    (0..=12)
        .map(|i| {
            sim_backend::analysis::tow(
                config,
                10.0 + f64::from(i) * 0.5,
                &sim_backend::analysis::MeasureOptions::default(),
            )
            .unwrap()
            .towing_force_n
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_fence_stops_the_robot_under_load_refuses_beyond_and_lets_it_back() {
    let free = SimConfig::default();
    let towing = SimConfig {
        load: Load::Constant {
            force_n: -0.4 * stall_force(&free),
        },
        ..free
    };
    let fence = TravelLimits::new(-0.1, 0.15).unwrap();
    let mut rig = Rig::new(towing, Some(fence));
    rig.command(CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    })
    .unwrap();
    rig.run_until_stopped(120.0);
    let cut_ns = rig.now.as_nanos() as f64;
    let event = rig
        .event(EventKind::TravelLimit)
        .expect("a travel_limit event");
    assert!(
        event.message.ends_with("for the travel limit at 0.15 m"),
        "{}",
        event.message
    );
    // Stamped with the tick that cut the drive (the clock is the controller's).
    assert!(
        (event.t_ns as f64 - cut_ns).abs() < 1e3,
        "{} ns, cut at {cut_ns} ns",
        event.t_ns
    );
    rig.run(2.0);
    let x = rig.x();
    assert!(
        (x - 0.15).abs() <= 0.02,
        "stopped at {x:.4} m for a limit at 0.15 m"
    );
    // Beyond the limit: refused, saying why; a goal that would pass it too.
    let refused = rig
        .command(CommandKind::Drive {
            direction: Direction::Forward,
            speed: 0.5,
        })
        .unwrap_err();
    assert!(
        matches!(refused, CommandRefused::OutsideTravelLimits(_)),
        "{refused}"
    );
    assert_eq!(refused.code(), proto::Refusal::OutsideTravelLimits);
    // Held at the limit by the forward clutch against the load: not carried.
    assert!(!rig.reached(EventKind::CarriedAway), "{:?}", rig.events);
    // Back inside is allowed. (Not much further: parked after a reverse drive, this
    // load drags the robot on backwards, for the reverse clutch rolls freely that way
    // and the clutches switch only at a standstill; docs/controller.md, "Goals and the
    // fence". The lower limit's refusals are checked free running, below.)
    rig.command(drive_until(Direction::Reverse, 1.0, Goal::DistanceM(0.1)))
        .unwrap();
    rig.run_until_stopped(60.0);
    assert!(rig.x() < x - 0.07, "backed only to {:.4} m", rig.x());
    // Nothing on board can stop that; the operator is told, once.
    rig.run(3.0);
    let carried: Vec<_> = rig
        .events
        .iter()
        .filter(|e| e.kind == EventKind::CarriedAway)
        .collect();
    assert_eq!(carried.len(), 1, "{carried:?}");
    assert_eq!(carried[0].level, proto::Level::Error);
    let message = &carried[0].message;
    assert!(message.starts_with("carried on backwards at"), "{message}");
    let past: Vec<_> = rig
        .events
        .iter()
        .filter(|e| e.kind == EventKind::TravelLimit && e.level == proto::Level::Error)
        .collect();
    assert_eq!(past.len(), 1, "{past:?}");
    assert!(
        past[0]
            .message
            .starts_with("carried backwards past the lower travel limit (-0.1 m)"),
        "{}",
        past[0].message
    );
}

#[test]
fn zero_moves_the_fence_with_the_robot() {
    let fence = TravelLimits::new(-0.05, 0.1).unwrap();
    let mut rig = Rig::new(SimConfig::default(), Some(fence));
    // Goals that would end past a limit are refused before the robot moves.
    for (direction, limit) in [(Direction::Forward, "upper"), (Direction::Reverse, "lower")] {
        let refused = rig
            .command(drive_until(direction, 1.0, Goal::DistanceM(0.2)))
            .unwrap_err();
        assert!(
            refused
                .to_string()
                .contains(&format!("would pass the {limit} travel limit")),
            "{refused}"
        );
    }
    rig.command(CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    })
    .unwrap();
    rig.run_until_stopped(60.0);
    rig.run(2.0);
    assert!(rig.controller.position_m() > 0.08);
    rig.command(CommandKind::ZeroPosition).unwrap();
    assert!(rig.controller.position_m().abs() < 1e-9);
    // The fence now counts from here: forward is open again.
    rig.command(CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    })
    .unwrap();
    let x = rig.x();
    rig.run_until_stopped(60.0);
    rig.run(2.0);
    assert!(
        (rig.x() - x - 0.1).abs() <= 0.02,
        "went {:.4} m past the new zero",
        rig.x() - x
    );
}

#[test]
fn the_state_reports_electrical_power_and_metres_per_joule() {
    let mut rig = Rig::on("pv");
    let idle = rig.controller.state(0);
    assert_eq!(idle.metres_per_joule, 0.0);
    rig.command(CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    })
    .unwrap();
    rig.run(6.0);
    let x0 = rig.x();
    rig.run(2.0);
    let speed = (rig.x() - x0) / 2.0;
    let state = rig.controller.state(0);
    // Above the mechanical power the torque makes (copper loss on top), below the limit.
    assert!(
        state.electrical_power_w > 0.1 && state.electrical_power_w < 20.0,
        "{} W",
        state.electrical_power_w
    );
    let expected = speed / state.electrical_power_w;
    assert!(
        (state.metres_per_joule - expected).abs() < 0.3 * expected,
        "{} m/J for {speed} m/s at {} W",
        state.metres_per_joule,
        state.electrical_power_w
    );
}

#[test]
fn metres_per_joule_is_reported_whenever_the_robot_moves_on_power() {
    // A short goal creeps up to its end slowly, on a few tens of milliwatts: moving,
    // the robot is not "at rest" however little it draws.
    let mut rig = Rig::on("pv");
    rig.command(drive_until(Direction::Forward, 0.8, Goal::DistanceM(0.05)))
        .unwrap();
    let mut moving_ticks = 0;
    for _ in 0..600 {
        rig.tick();
        let state = rig.controller.state(0);
        if state.chassis_velocity_m_s.abs() > 0.005 && state.electrical_power_w > 0.005 {
            moving_ticks += 1;
            assert!(
                state.metres_per_joule > 0.0,
                "0 m/J moving at {} m/s on {} W",
                state.chassis_velocity_m_s,
                state.electrical_power_w
            );
        }
    }
    assert!(moving_ticks > 100, "moved on {moving_ticks} ticks of 600");
}
