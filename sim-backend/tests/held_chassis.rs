//! Chassis held: the simulator against the closed forms of section II.
#![allow(clippy::unwrap_used)]

use robot_model::closed_form as cf;
use robot_model::RobotParams;
use sim_backend::analysis::{free_decay, response, MeasureOptions};
use sim_backend::{MotorKind, SimConfig};
use std::f64::consts::TAU;

fn ideal(robot: RobotParams) -> SimConfig {
    SimConfig {
        robot,
        motor_kind: MotorKind::Ideal,
        ..SimConfig::default()
    }
}

fn assert_close(what: &str, simulated: f64, expected: f64, tolerance: f64) {
    let error = (simulated - expected).abs() / expected.abs();
    assert!(
        error <= tolerance,
        "{what}: simulated {simulated:.6e}, closed form {expected:.6e}, error {:.3}%",
        100.0 * error
    );
}

#[test]
fn steady_state_matches_eqs_3_4_6_within_half_a_percent() {
    for zeta in [0.05, 0.1, 0.2, 0.3] {
        let robot = RobotParams {
            damping_ratio: zeta,
            ..RobotParams::default()
        };
        for ratio in [0.3, 0.5, 0.8, 0.95, 1.0, 1.05, 1.3, 1.6, 2.0] {
            let freq = ratio * robot.natural_freq_hz();
            let omega = TAU * freq;
            let r = response(&ideal(robot), freq, true, &MeasureOptions::default()).unwrap();
            let case = format!("zeta {zeta}, ratio {ratio}");
            assert_close(
                &format!("{case} amplitude"),
                r.relative_amplitude_m,
                cf::relative_amplitude_m(&robot, omega),
                0.005,
            );
            assert_close(
                &format!("{case} phase"),
                r.phase_lag_rad,
                cf::phase_lag_rad(&robot, omega),
                0.005,
            );
            assert_close(
                &format!("{case} force"),
                r.transmitted_force_n,
                cf::transmitted_force_n(&robot, omega),
                0.005,
            );
            assert_close(&format!("{case} ratio"), r.freq_ratio, ratio, 1e-6);
            assert_eq!(r.mean_speed_m_s, 0.0);
        }
    }
}

#[test]
fn phase_passes_quarter_turn_at_resonance_and_keeps_rising() {
    let robot = RobotParams::default();
    let fn_hz = robot.natural_freq_hz();
    let phase = |ratio: f64| {
        response(
            &ideal(robot),
            ratio * fn_hz,
            true,
            &MeasureOptions::default(),
        )
        .unwrap()
        .phase_lag_rad
    };
    let (below, at, above) = (phase(0.9), phase(1.0), phase(1.2));
    assert!(below < at && at < above, "{below} {at} {above}");
    assert!((at - std::f64::consts::FRAC_PI_2).abs() < 0.005);
    assert!(
        above > std::f64::consts::FRAC_PI_2,
        "eq. (4) without atan2 would wrap here"
    );
}

#[test]
fn free_decay_recovers_damping_and_natural_frequency_within_one_percent() {
    for (zeta, stiffness) in [(0.05, 7195.0), (0.1, 4000.0), (0.2, 12000.0), (0.3, 7195.0)] {
        let robot = RobotParams {
            damping_ratio: zeta,
            spring_stiffness_n_m: stiffness,
            ..RobotParams::default()
        };
        let cycles = if zeta > 0.15 { 3 } else { 6 };
        let fit = free_decay(&robot, 0.004, cycles).unwrap().unwrap();
        assert_close(
            &format!("zeta {zeta} damping"),
            fit.damping_ratio,
            zeta,
            0.01,
        );
        assert_close(
            &format!("zeta {zeta} natural frequency"),
            fit.natural_freq_hz,
            robot.natural_freq_hz(),
            0.01,
        );
        assert_eq!(fit.cycles, cycles);
    }
}
