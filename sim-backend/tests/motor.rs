//! The DC-motor model: limits, and the Sommerfeld effect of an underpowered motor.
#![allow(clippy::unwrap_used)]

use robot_model::MotorParams;
use sim_backend::{MotorKind, SimConfig, Simulator};
use std::f64::consts::TAU;

fn dc(motor: MotorParams, hold_chassis: bool) -> Simulator {
    Simulator::new(SimConfig {
        motor,
        motor_kind: MotorKind::Dc,
        hold_chassis,
        ..SimConfig::default()
    })
    .unwrap()
}

/// Mean rotor frequency over `seconds`, after `settle` seconds.
fn mean_rotor_hz(sim: &mut Simulator, settle: f64, seconds: f64) -> f64 {
    sim.advance(settle);
    let mut turns = 0.0;
    let steps = (seconds * 1000.0) as usize;
    for _ in 0..steps {
        let before = sim.state().theta;
        sim.advance(1e-3);
        turns += (sim.state().theta - before).rem_euclid(TAU) / TAU;
    }
    turns / seconds
}

#[test]
fn an_underpowered_motor_sticks_below_resonance() {
    let resonance = SimConfig::default().robot.natural_freq_hz();
    let target = 1.25 * resonance;
    let weak = MotorParams {
        max_power_w: 1.5,
        ..MotorParams::default()
    };
    let mut sim = dc(weak, true);
    sim.set_rotor_speed_hz(target);
    let weak_hz = mean_rotor_hz(&mut sim, 6.0, 2.0);
    assert!(
        weak_hz < resonance,
        "a 1.5 W motor passed resonance: {weak_hz:.2} Hz (f_n {resonance:.2} Hz)"
    );
    // The motor has the power to spin the bare rotor that fast: it is the resonance,
    // absorbing power in the springs' damping, that holds it back.
    let bare_power = MotorParams::default().viscous_friction_nm_s_rad * (TAU * target).powi(2);
    assert!(bare_power < 0.5 * weak.max_power_w, "{bare_power} W");

    let strong = MotorParams {
        max_power_w: 20.0,
        max_torque_nm: 0.3,
        ..MotorParams::default()
    };
    let mut sim = dc(strong, true);
    sim.set_rotor_speed_hz(target);
    let strong_hz = mean_rotor_hz(&mut sim, 6.0, 2.0);
    assert!(
        (strong_hz - target).abs() < 0.05 * target,
        "a 20 W motor should pass resonance: {strong_hz:.2} Hz"
    );
}

#[test]
fn set_points_beyond_the_speed_limit_are_clamped() {
    let motor = MotorParams::default();
    let mut sim = dc(motor, false);
    sim.set_rotor_speed_hz(50.0);
    assert!((sim.rotor_setpoint_hz() - motor.max_speed_hz).abs() < 1e-12);
    let mut fastest: f64 = 0.0;
    let mut worst_power: f64 = 0.0;
    for _ in 0..5000 {
        sim.advance(1e-3);
        let y = sim.state();
        fastest = fastest.max(y.omega / TAU);
        worst_power = worst_power.max(sim.derived().motor_torque_nm * y.omega);
    }
    assert!(
        fastest <= motor.max_speed_hz * 1.02,
        "rotor reached {fastest} Hz"
    );
    assert!(
        worst_power <= motor.max_power_w * 1.001,
        "motor delivered {worst_power} W"
    );
    assert!(sim.state().torque.abs() <= motor.max_torque_nm);
}

#[test]
fn the_dc_motor_tracks_a_reachable_set_point() {
    let mut sim = dc(MotorParams::default(), false);
    sim.set_rotor_speed_hz(8.0);
    let hz = mean_rotor_hz(&mut sim, 2.0, 2.0);
    assert!((hz - 8.0).abs() < 0.2, "{hz}");
    let current = sim.sample().motor_current_a;
    assert!(
        current > 0.0,
        "a motor turning against friction draws current: {current}"
    );
}
