//! The step API the agent and the serial-board emulator drive: `proto` commands in,
//! `proto` samples out.
#![allow(clippy::unwrap_used)]

use proto::{ActuatorCommand, ClutchMode, SensorSample};
use robot_model::{SensorConfig, SurfaceParams};
use sim_backend::{ClutchRequest, ContactMode, SimConfig, Simulator};

const PERIOD_S: f64 = 0.002; // 500 Hz, the board's sample rate

fn run(
    config: SimConfig,
    command: ActuatorCommand,
    seconds: f64,
) -> (Simulator, Vec<SensorSample>) {
    let mut sim = Simulator::new(config).unwrap();
    let samples = (0..(seconds / PERIOD_S) as usize)
        .map(|_| sim.step(&command, PERIOD_S))
        .collect();
    (sim, samples)
}

fn forward(speed_hz: f32) -> ActuatorCommand {
    ActuatorCommand {
        rotor_speed_hz: speed_hz,
        clutch: ClutchMode::Forward,
    }
}

#[test]
fn a_seed_reproduces_a_run_bit_for_bit() {
    let with_seed = |seed| SimConfig {
        sensors: SensorConfig {
            seed,
            ..SensorConfig::default()
        },
        ..SimConfig::default()
    };
    let (_, a) = run(with_seed(42), forward(14.0), 1.0);
    let (_, b) = run(with_seed(42), forward(14.0), 1.0);
    let (_, c) = run(with_seed(43), forward(14.0), 1.0);
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Same physics under other noise: the runs differ only within the noise.
    let last = |s: &[SensorSample]| s.last().copied().unwrap();
    assert!((last(&a).stroke_m - last(&c).stroke_m).abs() < 2e-4);
}

#[test]
fn samples_are_timed_quantised_and_follow_the_command() {
    let (sim, samples) = run(SimConfig::default(), forward(14.0), 3.0);
    assert_eq!(samples[0].t_ns, 2_000_000);
    assert!(samples
        .windows(2)
        .all(|w| w[1].t_ns - w[0].t_ns == 2_000_000));
    let resolution = SensorConfig::default().rotor_angle_resolution_rad;
    for s in &samples {
        let steps = f64::from(s.rotor_angle_rad) / resolution;
        assert!(
            (steps - steps.round()).abs() < 1e-3,
            "angle not quantised: {}",
            s.rotor_angle_rad
        );
        assert!((0.0..std::f32::consts::TAU + 1e-4).contains(&s.rotor_angle_rad));
    }
    let late = &samples[samples.len() / 2..];
    let speed = late
        .iter()
        .map(|s| f64::from(s.rotor_speed_hz))
        .sum::<f64>()
        / late.len() as f64;
    assert!((speed - 14.0).abs() < 0.5, "rotor at {speed} Hz");
    let encoder = samples.last().unwrap().wheel_encoder_count;
    let expected = sim.state().wheel_travel * SensorConfig::default().wheel_encoder_counts_per_m;
    assert!(encoder > 100 && (f64::from(encoder) - expected).abs() <= 1.0);
}

#[test]
fn backward_slip_shows_on_the_idler_but_not_on_the_wheel_encoder() {
    // Low grip and a hard drive: the transmitted force beats static friction backward.
    let slippery = SimConfig {
        surface: SurfaceParams {
            mu_static: 0.15,
            mu_kinetic: 0.12,
            mu_rolling: 0.02,
        },
        sensors: SensorConfig::exact(),
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(slippery).unwrap();
    let mut slipping = 0;
    for _ in 0..2000 {
        let before = sim.sample();
        let after = sim.step(&forward(13.0), PERIOD_S);
        if sim.mode() == ContactMode::SlideBackward {
            slipping += 1;
            assert!(after.idler_velocity_m_s < 0.0);
            assert_eq!(after.wheel_encoder_count, before.wheel_encoder_count);
        }
    }
    assert!(slipping > 10, "no back-slip seen");
    assert!(sim.state().skid_travel > 0.0);
}

#[test]
fn clutches_switch_only_at_standstill() {
    let (mut sim, _) = run(SimConfig::default(), forward(16.0), 2.0);
    // Find an instant while the chassis rolls forward.
    while sim.mode() != ContactMode::RollForward {
        sim.advance(1e-4);
    }
    assert_eq!(
        sim.request_clutch(ClutchMode::Reverse),
        ClutchRequest::Deferred
    );
    assert_eq!(sim.clutch(), ClutchMode::Forward);
    assert_eq!(sim.pending_clutch(), Some(ClutchMode::Reverse));
    // The chassis stops within each drive cycle, and the clutch engages then.
    sim.advance(0.1);
    assert_eq!(sim.clutch(), ClutchMode::Reverse);
    assert_eq!(sim.pending_clutch(), None);
    let x = sim.state().x;
    sim.advance(3.0);
    assert!(sim.state().x < x, "reverse clutch drives backward");
}

#[test]
fn a_stopped_rotor_leaves_the_robot_at_rest() {
    let (sim, samples) = run(SimConfig::default(), forward(0.0), 1.0);
    assert_eq!(sim.state().x, 0.0);
    assert_eq!(sim.mode(), ContactMode::Stuck);
    assert!(samples.iter().all(|s| s.wheel_encoder_count == 0));
}

#[test]
fn one_long_advance_equals_many_short_ones() {
    // The integrator carries sin/cos of the rotor angle across steps; chunking must not
    // change the trajectory beyond rounding.
    let config = SimConfig::default();
    let mut long = Simulator::new(config.clone()).unwrap();
    let mut short = Simulator::new(config).unwrap();
    long.set_rotor_speed_hz(15.0);
    short.set_rotor_speed_hz(15.0);
    long.advance(3.0);
    for _ in 0..3000 {
        short.advance(1e-3);
    }
    let (a, b) = (long.state(), short.state());
    assert!((a.x - b.x).abs() < 1e-9, "{} vs {}", a.x, b.x);
    assert!((a.xr - b.xr).abs() < 1e-9);
    assert!((a.theta - b.theta).abs() < 1e-6);
    assert!(a.x > 0.1, "the robot moved: {}", a.x);
}
