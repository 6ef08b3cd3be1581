//! Chassis on the ground: propulsion, clutches, conservation and integration accuracy.
#![allow(clippy::unwrap_used)]

use proto::ClutchMode;
use robot_model::SurfaceParams;
use sim_backend::analysis::{response, sweep, MeasureOptions, Quantity};
use sim_backend::table1::Configuration;
use sim_backend::{MotorKind, SimConfig, Simulator};

fn ideal() -> SimConfig {
    SimConfig {
        motor_kind: MotorKind::Ideal,
        ..SimConfig::default()
    }
}

fn mean_speed(config: &SimConfig, freq_hz: f64) -> f64 {
    response(config, freq_hz, false, &MeasureOptions::default())
        .unwrap()
        .mean_speed_m_s
}

#[test]
fn speed_peaks_at_the_free_free_mode_not_at_the_held_resonance() {
    for configuration in [Configuration::A, Configuration::B] {
        let config = SimConfig {
            robot: configuration.robot(),
            ..ideal()
        };
        let held = config.robot.natural_freq_hz();
        let free_free = config.robot.free_free_freq_hz();
        let freqs: Vec<f64> = (0..=100)
            .map(|i| 0.7 * held + i as f64 * 0.01 * held)
            .collect();
        let points = sweep(
            &config,
            &freqs,
            Quantity::Speed,
            false,
            &MeasureOptions::default(),
            &mut |_, _| {},
        )
        .unwrap();
        let peak = points
            .iter()
            .max_by(|a, b| a.value.total_cmp(&b.value))
            .unwrap();
        assert!(
            (peak.freq_hz - free_free).abs() < 0.05 * free_free,
            "{configuration:?}: peak at {:.2} Hz, free-free mode {free_free:.2} Hz, held {held:.2} Hz",
            peak.freq_hz
        );
        let at_held = points
            .iter()
            .min_by(|a, b| {
                (a.freq_hz - held)
                    .abs()
                    .total_cmp(&(b.freq_hz - held).abs())
            })
            .unwrap();
        assert!(
            peak.value > 1.5 * at_held.value,
            "peak {:.4} m/s vs {:.4} m/s at √(k/M)",
            peak.value,
            at_held.value
        );
    }
}

#[test]
fn halving_the_time_step_changes_mean_speed_by_less_than_a_tenth_of_a_percent() {
    for freq in [7.0, 12.0, 17.0, 20.0] {
        let coarse = mean_speed(&ideal(), freq);
        let fine = mean_speed(
            &SimConfig {
                max_step_s: 0.5e-3,
                ..ideal()
            },
            freq,
        );
        let change = (coarse - fine).abs() / fine.abs();
        assert!(
            change < 1e-3,
            "{freq} Hz: {coarse} vs {fine} ({:.4}%)",
            100.0 * change
        );
        assert!(fine > 0.0);
    }
}

#[test]
fn reverse_clutch_mirrors_forward_motion() {
    let forward = mean_speed(&ideal(), 15.0);
    let mut sim = Simulator::new(ideal()).unwrap();
    sim.request_clutch(ClutchMode::Reverse);
    assert_eq!(sim.clutch(), ClutchMode::Reverse);
    sim.set_rotor_speed_hz(15.0);
    sim.advance(4.0);
    let x0 = sim.state().x;
    sim.advance(4.0);
    let reverse = (sim.state().x - x0) / 4.0;
    assert!(forward > 0.05, "forward {forward}");
    assert!(
        (reverse + forward).abs() < 0.01 * forward,
        "reverse {reverse} vs forward {forward}"
    );
}

fn drift_over(config: SimConfig, clutch: ClutchMode, freq_hz: f64, seconds: f64) -> (f64, f64) {
    let mut sim = Simulator::new(config).unwrap();
    sim.request_clutch(clutch);
    sim.set_rotor_speed_hz(freq_hz);
    // The ideal drive starts the rotor at full speed, an impulse that rolling
    // resistance takes a few seconds to absorb.
    sim.advance(10.0);
    let x0 = sim.state().x;
    let mut extent: f64 = 0.0;
    for _ in 0..(seconds * 100.0) as usize {
        sim.advance(0.01);
        extent = extent.max((sim.state().x - x0).abs());
    }
    ((sim.state().x - x0) / seconds, extent)
}

#[test]
fn a_dean_drive_cannot_propel_itself_on_frictionless_ground() {
    let frictionless = SurfaceParams {
        mu_static: 0.0,
        mu_kinetic: 0.0,
        mu_rolling: 0.0,
    };
    // The DC motor spins the rotor up from rest, so the robot starts with zero momentum,
    // as a real one does; the eccentric masses' reaction is felt from the first instant.
    let config = SimConfig {
        surface: frictionless,
        motor_kind: MotorKind::Dc,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(config.clone()).unwrap();
    sim.request_clutch(ClutchMode::Free);
    sim.set_rotor_speed_hz(15.0);
    let r = config.robot;
    let momentum = |sim: &Simulator| {
        let y = sim.state();
        (r.chassis_mass_kg + r.wheel_inertia_kg) * y.v
            + r.oscillating_mass_kg * (y.v + y.vr)
            + r.unbalance_kg_m() * y.omega * y.theta.cos()
    };
    let centre_of_mass = |sim: &Simulator| {
        let y = sim.state();
        (r.chassis_mass_kg * y.x
            + r.oscillating_mass_kg * (y.x + y.xr)
            + r.unbalance_kg_m() * y.theta.sin())
            / r.total_mass_kg()
    };
    let mut worst_momentum: f64 = 0.0;
    let mut worst_excursion: f64 = 0.0;
    for _ in 0..2000 {
        sim.advance(0.01);
        worst_momentum = worst_momentum.max(momentum(&sim).abs());
        worst_excursion = worst_excursion.max(centre_of_mass(&sim).abs());
    }
    assert!(
        sim.state().omega > 90.0,
        "rotor spun up: {}",
        sim.state().omega
    );
    // Shaking in place: the unbalance alone moves the centre of mass by ~0.1 mm; a drive
    // that drifted at even 1 mm/s would be 20 mm away after 20 s.
    // Integration error only: m·e·ω alone is 0.14 kg·m/s.
    assert!(worst_momentum < 1e-5, "momentum {worst_momentum:e}");
    assert!(
        worst_excursion < 2e-3,
        "centre of mass wandered {worst_excursion:e} m"
    );
}

#[test]
fn locked_or_free_wheels_on_friction_ground_only_shake_in_place() {
    for clutch in [ClutchMode::Locked, ClutchMode::Free] {
        let (speed, extent) = drift_over(ideal(), clutch, 15.0, 10.0);
        assert!(speed.abs() < 1e-4, "{clutch:?}: drifts at {speed} m/s");
        assert!(extent < 0.02, "{clutch:?}: wandered {extent} m");
    }
    let (forward, _) = drift_over(ideal(), ClutchMode::Forward, 15.0, 10.0);
    assert!(
        forward > 0.05,
        "the same drive with a one-way clutch moves: {forward}"
    );
}

#[test]
fn a_slope_slows_the_robot_and_a_steep_one_makes_it_slide_back() {
    let on = |degrees: f64| {
        mean_speed(
            &SimConfig {
                slope_rad: degrees.to_radians(),
                ..ideal()
            },
            16.0,
        )
    };
    let (flat, gentle, steep) = (on(0.0), on(3.0), on(35.0));
    assert!(gentle < flat && gentle > 0.0, "flat {flat}, 3°: {gentle}");
    // tan 35° = 0.7 > μs = 0.47: no clutch can hold it.
    assert!(steep < 0.0, "35°: {steep}");
}

#[test]
fn a_constant_drag_slows_the_robot() {
    let with_drag = |force_n: f64| {
        mean_speed(
            &SimConfig {
                load: sim_backend::Load::Constant { force_n },
                ..ideal()
            },
            16.0,
        )
    };
    let (free, dragged) = (with_drag(0.0), with_drag(-2.0));
    assert!(dragged < free && dragged > 0.0, "{free} {dragged}");
}
