//! The resonance controller on the simulator, on a virtual clock.

use proto::{CommandKind, Direction, EventKind, Mode};
use robot_agent::backend::{SimBackend, SimHandle};
use robot_agent::control::{Controller, ControllerConfig};
use robot_model::{surface, SurfaceParams};
use sim_backend::analysis::{sweep, tow, MeasureOptions, Quantity};
use sim_backend::table1::Configuration;
use sim_backend::{Load, SimConfig, Simulator};
use std::time::Duration;

const TICK: Duration = Duration::from_millis(10);

struct Rig {
    controller: Controller,
    sim: SimHandle,
    now: Duration,
    config: ControllerConfig,
}

impl Rig {
    fn new(sim_config: SimConfig) -> Rig {
        Rig::tuned(sim_config, |_| {})
    }

    /// A rig whose controller tuning `tune` changes from the robot's defaults.
    fn tuned(sim_config: SimConfig, tune: impl FnOnce(&mut ControllerConfig)) -> Rig {
        let mut config =
            ControllerConfig::for_robot(&sim_config.robot, &sim_config.motor, &sim_config.sensors);
        tune(&mut config);
        let backend = SimBackend::new(Simulator::new(sim_config).unwrap());
        let sim = backend.handle();
        Rig {
            controller: Controller::new(Box::new(backend), config.clone()),
            sim,
            now: Duration::ZERO,
            config,
        }
    }

    fn drive(&mut self, direction: Direction, speed: f64) {
        self.controller
            .command(&CommandKind::Drive { direction, speed })
            .unwrap();
    }

    /// Runs for `seconds`, checking the motor limits on every tick.
    fn run(&mut self, seconds: f64) {
        let ticks = (seconds / TICK.as_secs_f64()).round() as usize;
        for _ in 0..ticks {
            let before = self.controller.drive_hz();
            self.now += TICK;
            self.controller.tick(self.now);
            let after = self.controller.drive_hz();
            assert!(
                after <= self.config.max_speed_hz + 1e-9,
                "set-point {after} Hz"
            );
            let ramp = self.config.ramp_hz_per_s * TICK.as_secs_f64();
            assert!(
                after - before <= ramp + 1e-9 || before < self.config.min_drive_hz,
                "ramped {before} -> {after} Hz in one tick"
            );
        }
    }

    fn x(&self) -> f64 {
        self.sim.lock().state().x
    }

    /// Mean ground speed over the next `seconds`.
    fn mean_speed(&mut self, seconds: f64) -> f64 {
        let x0 = self.x();
        self.run(seconds);
        (self.x() - x0) / seconds
    }

    /// How the chassis and the wheels moved over the next `seconds`.
    fn stretch(&mut self, seconds: f64) -> Stretch {
        let before = *self.sim.lock().state();
        self.run(seconds);
        let after = *self.sim.lock().state();
        Stretch {
            seconds,
            advanced_m: after.x - before.x,
            rolled_m: after.wheel_travel - before.wheel_travel,
            skidded_m: after.skid_travel - before.skid_travel,
        }
    }
}

/// A stretch of driving: ground gained, distance the wheels rolled, and backward skid.
struct Stretch {
    seconds: f64,
    advanced_m: f64,
    rolled_m: f64,
    skidded_m: f64,
}

impl Stretch {
    fn speed(&self) -> f64 {
        self.advanced_m / self.seconds
    }

    /// Backward skid as a share of the distance rolled.
    fn backslip(&self) -> f64 {
        self.skidded_m / self.rolled_m
    }
}

/// The best steady speed over constant drive frequencies of the same DC motor.
fn best_swept_speed(config: &SimConfig) -> f64 {
    let freqs: Vec<f64> = (0..=40).map(|i| 10.0 + 0.25 * f64::from(i)).collect();
    let points = sweep(
        config,
        &freqs,
        Quantity::Speed,
        false,
        &MeasureOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    points.iter().map(|p| p.value).fold(0.0, f64::max)
}

#[test]
fn full_speed_from_standstill_reaches_ninety_percent_of_the_best_sweep_within_5_s() {
    let config = SimConfig::default();
    let best = best_swept_speed(&config);
    let mut rig = Rig::new(config);
    rig.drive(Direction::Forward, 1.0);
    rig.run(4.0);
    let speed = rig.mean_speed(1.0);
    eprintln!("after 5 s: {speed:.4} m/s; sweep best {best:.4} m/s");
    assert!(
        speed >= 0.9 * best,
        "{speed:.4} m/s after 5 s, sweep best {best:.4} m/s"
    );
    assert!(matches!(
        rig.controller.mode(),
        Mode::Tracking | Mode::Identifying
    ));
}

#[test]
fn five_set_points_give_strictly_increasing_speeds() {
    let mut speeds = Vec::new();
    for set_point in [0.2, 0.4, 0.6, 0.8, 1.0] {
        let mut rig = Rig::new(SimConfig::default());
        rig.drive(Direction::Forward, set_point);
        rig.run(8.0);
        speeds.push(rig.mean_speed(4.0));
    }
    eprintln!("steady speeds at 0.2..1.0: {speeds:.4?}");
    assert!(speeds.windows(2).all(|w| w[1] > w[0]), "{speeds:?}");
    assert!(speeds[0] > 0.0);
}

#[test]
fn identifies_the_free_free_resonance_while_rolling() {
    let config = SimConfig::default();
    let free_free = config.robot.free_free_freq_hz();
    let mut rig = Rig::new(config);
    rig.drive(Direction::Forward, 1.0);
    rig.run(8.0);
    let state = rig.controller.state(0);
    assert_eq!(state.mode, Mode::Tracking);
    assert!(
        (state.natural_freq_hz - free_free).abs() < 0.05 * free_free,
        "identified {:.2} Hz, free-free {free_free:.2} Hz",
        state.natural_freq_hz
    );
    assert!(
        state.damping_ratio > 0.03 && state.damping_ratio < 0.3,
        "{}",
        state.damping_ratio
    );
    // Just left of it, as the paper asks: the stroke lags by less than a quarter turn.
    assert!(state.phase_lag_rad < std::f64::consts::FRAC_PI_2);
    assert!(state.phase_lag_rad > 1.2);
}

#[test]
fn holds_ground_against_eighty_percent_of_the_stall_force() {
    let config = SimConfig::default();
    let stall = (0..=12)
        .map(|i| {
            tow(
                &config,
                10.0 + f64::from(i) * 0.5,
                &MeasureOptions::default(),
            )
            .unwrap()
            .towing_force_n
        })
        .fold(0.0, f64::max);
    let loaded = SimConfig {
        load: Load::Constant {
            force_n: -0.8 * stall,
        },
        ..config
    };
    let mut rig = Rig::new(loaded);
    rig.drive(Direction::Forward, 1.0);
    rig.run(10.0);
    let stretch = rig.stretch(10.0);
    let advanced = stretch.advanced_m;
    assert!(
        advanced >= 0.0,
        "pushed back {advanced} m under {:.2} N",
        0.8 * stall
    );
    assert!(stretch.rolled_m > 0.0);
    let backslip = stretch.backslip();
    eprintln!(
        "stall {stall:.2} N; under 80 %: advanced {advanced:.3} m in 10 s, back-slip {:.2} %",
        100.0 * backslip
    );
    assert!(
        backslip < 0.05,
        "back-slip {:.1} % of distance rolled",
        100.0 * backslip
    );
}

/// Runs to a steady state, applies `change`, and checks the drive is within 5 % of its
/// final frequency and 90 % of its final speed 5 s later. (At full speed the seeker
/// dithers over ±0.25 Hz on the flat top of the speed curve, so two instants of the
/// same steady drive differ by up to 0.5 Hz: 3 % at 15 Hz.)
fn reconverges_after(start: SimConfig, change: impl FnOnce(&mut sim_backend::Simulator)) {
    let mut rig = Rig::new(start);
    rig.drive(Direction::Forward, 1.0);
    rig.run(10.0);
    change(&mut rig.sim.lock());
    rig.run(4.0);
    let speed_at_5 = rig.mean_speed(1.0);
    let freq_at_5 = rig.controller.drive_hz();
    rig.run(10.0);
    let final_speed = rig.mean_speed(5.0);
    let final_freq = rig.controller.drive_hz();
    eprintln!("5 s after the change: {freq_at_5:.2} Hz {speed_at_5:.4} m/s; final {final_freq:.2} Hz {final_speed:.4} m/s");
    assert!(
        (freq_at_5 - final_freq).abs() < 0.05 * final_freq,
        "{freq_at_5:.2} Hz after 5 s, settles at {final_freq:.2} Hz"
    );
    assert!(
        speed_at_5 >= 0.9 * final_speed,
        "{speed_at_5:.4} m/s after 5 s, settles at {final_speed:.4} m/s"
    );
    assert_ne!(rig.controller.mode(), Mode::Idle);
}

#[test]
fn reconverges_after_moving_from_pv_onto_tarmac() {
    reconverges_after(SimConfig::default(), |sim| {
        sim.set_surface(surface::TARMAC).unwrap()
    });
}

#[test]
fn towing_on_better_ground_the_guard_lets_the_drive_climb() {
    // Where the grip matters: on PV the back-slip guard holds the drive back; on tarmac
    // it probes upwards. It does so slowly (a few % of drive per second), so this
    // checks a 15 s horizon, not 5 s.
    let towing = SimConfig {
        load: Load::Constant { force_n: -3.8 },
        ..SimConfig::default()
    };
    let mut rig = Rig::new(towing);
    rig.drive(Direction::Forward, 1.0);
    rig.run(10.0);
    let on_pv = rig.mean_speed(10.0);
    rig.sim.lock().set_surface(surface::TARMAC).unwrap();
    rig.run(15.0);
    let stretch = rig.stretch(10.0);
    let (on_tarmac, backslip) = (stretch.speed(), stretch.backslip());
    eprintln!(
        "towing 3.8 N: {on_pv:.4} m/s on PV, {on_tarmac:.4} m/s on tarmac, back-slip {:.2} %",
        100.0 * backslip
    );
    assert!(on_tarmac > 1.2 * on_pv, "{on_pv:.4} -> {on_tarmac:.4} m/s");
    assert!(backslip < 0.05, "{backslip}");
}

#[test]
fn reconverges_after_adding_600_g_to_the_inner_frame() {
    let mut rig = Rig::new(SimConfig::default());
    rig.drive(Direction::Forward, 1.0);
    rig.run(10.0);
    let before = rig.controller.state(0).natural_freq_hz;
    rig.sim.lock().set_robot(Configuration::B.robot()).unwrap();
    rig.run(10.0);
    let after = rig.controller.state(0).natural_freq_hz;
    let expected = Configuration::B.robot().free_free_freq_hz();
    eprintln!("+0.6 kg: resonance estimate {before:.2} -> {after:.2} Hz (free-free {expected:.2})");
    assert!(
        (after - expected).abs() < 0.06 * expected,
        "{before:.2} -> {after:.2} Hz, expected {expected:.2}"
    );
    reconverges_after(SimConfig::default(), |sim| {
        sim.set_robot(Configuration::B.robot()).unwrap()
    });
}

#[test]
fn reverse_is_as_fast_as_forward() {
    let mut rig = Rig::new(SimConfig::default());
    rig.drive(Direction::Forward, 0.8);
    rig.run(8.0);
    let forward = rig.mean_speed(4.0);
    rig.drive(Direction::Reverse, 0.8);
    rig.run(10.0);
    assert_eq!(rig.sim.lock().clutch(), proto::ClutchMode::Reverse);
    let reverse = rig.mean_speed(4.0);
    eprintln!("forward {forward:.4} m/s, reverse {reverse:.4} m/s");
    assert!(forward > 0.1, "{forward}");
    assert!(
        (reverse + forward).abs() < 0.1 * forward,
        "reverse {reverse:.4} m/s vs forward {forward:.4} m/s"
    );
    let events = rig.controller.drain_events();
    assert!(events
        .iter()
        .any(|e| e.kind == proto::EventKind::ClutchSwitched));
}

#[test]
fn stop_and_failsafe_bring_the_rotor_to_rest() {
    let mut rig = Rig::new(SimConfig::default());
    rig.drive(Direction::Forward, 1.0);
    rig.run(3.0);
    rig.controller.enter_failsafe("station silent");
    rig.run(0.5);
    assert_eq!(rig.controller.mode(), Mode::Failsafe);
    assert_eq!(rig.controller.drive_hz(), 0.0);
    assert!(
        rig.sim.lock().state().omega.abs() < 0.5,
        "rotor still turning"
    );
    rig.controller.clear_failsafe();
    rig.drive(Direction::Forward, 0.5);
    rig.run(2.0);
    assert!(rig.controller.drive_hz() > 5.0);
    rig.controller.command(&CommandKind::Stop).unwrap();
    rig.run(1.0);
    assert_eq!(rig.controller.mode(), Mode::Idle);
    assert!(rig.sim.lock().state().omega.abs() < 0.5);
}

#[test]
fn a_coast_after_a_stop_at_full_speed_is_not_being_carried_away() {
    let mut cases = Vec::new();
    for configuration in [Configuration::A, Configuration::B] {
        for ground in ["pv", "tarmac", "cement"] {
            for seed in 0..3 {
                for direction in [Direction::Forward, Direction::Reverse] {
                    let mut config = SimConfig {
                        robot: configuration.robot(),
                        surface: surface::preset(ground).unwrap(),
                        ..SimConfig::default()
                    };
                    config.sensors.seed = seed;
                    cases.push((config, direction));
                }
            }
        }
    }
    for (config, direction) in cases {
        let mut rig = Rig::new(config);
        rig.drive(direction, 1.0);
        rig.run(6.0);
        let v = rig.controller.state(0).chassis_velocity_m_s;
        assert!(v.abs() > 0.1, "{direction:?} at {v} m/s");
        rig.controller.command(&CommandKind::Stop).unwrap();
        rig.run(4.0);
        let events = rig.controller.drain_events();
        assert!(
            !events.iter().any(|e| e.kind == EventKind::CarriedAway),
            "{direction:?}: {events:?}"
        );
    }
}

#[test]
fn a_drive_at_speed_0_is_a_stop_whatever_its_direction() {
    for direction in [Direction::None, Direction::Forward, Direction::Reverse] {
        let mut rig = Rig::new(SimConfig::default());
        rig.drive(Direction::Forward, 1.0);
        rig.run(2.0);
        assert!(rig.controller.drive_hz() > 5.0);
        rig.drive(direction, 0.0);
        rig.run(1.0);
        assert_eq!(rig.controller.mode(), Mode::Idle, "{direction:?}");
        assert_eq!(rig.controller.drive_hz(), 0.0, "{direction:?}");
    }
}

#[test]
fn commands_out_of_range_are_rejected_with_reasons() {
    let mut rig = Rig::new(SimConfig::default());
    for (direction, speed, needle) in [
        (Direction::Forward, 1.5, "between 0.0 and 1.0"),
        (Direction::Forward, f64::NAN, "between 0.0 and 1.0"),
        (Direction::None, 0.5, "forward or reverse"),
    ] {
        let err = rig
            .controller
            .command(&CommandKind::Drive { direction, speed })
            .unwrap_err()
            .to_string();
        assert!(err.contains(needle), "{err}");
    }
}

/// Drives at full speed against a 3.8 N tow on `ground` with the given back-slip limit;
/// returns the mean speed and back-slip over 10 s after 15 s of settling.
fn towing_with_backslip_limit(ground: SurfaceParams, limit: f64) -> (f64, f64) {
    let towing = SimConfig {
        load: Load::Constant { force_n: -3.8 },
        surface: ground,
        ..SimConfig::default()
    };
    let mut rig = Rig::tuned(towing, |config| config.backslip_limit = limit);
    rig.drive(Direction::Forward, 1.0);
    rig.run(15.0);
    let stretch = rig.stretch(10.0);
    (stretch.speed(), stretch.backslip())
}

#[test]
fn a_looser_backslip_limit_trades_slip_for_speed_under_tow() {
    let (guarded, guarded_slip) = towing_with_backslip_limit(surface::TARMAC, 0.02);
    let (loose, loose_slip) = towing_with_backslip_limit(surface::TARMAC, 0.2);
    eprintln!(
        "towing 3.8 N on tarmac: limit 2 % -> {guarded:.4} m/s at {:.1} % back-slip; \
         limit 20 % -> {loose:.4} m/s at {:.1} %",
        100.0 * guarded_slip,
        100.0 * loose_slip
    );
    assert!(guarded_slip < 0.05, "{guarded_slip}");
    assert!(loose_slip < 0.25, "{loose_slip}");
    // (Twice as fast with the guard that cut the drive as a share of the speed; the
    // ceiling in hertz made the guarded run itself faster: 0.031 → 0.036 m/s.)
    assert!(loose > 1.5 * guarded, "{guarded:.4} -> {loose:.4} m/s");
}
