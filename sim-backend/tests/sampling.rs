//! Sampling the sensors leaves the simulation exactly as it would be unsampled.
#![allow(clippy::unwrap_used)]

use proto::{ActuatorCommand, ClutchMode};
use sim_backend::{Load, MotorKind, SimConfig, Simulator};

/// The bits of everything the simulation carries from one period to the next.
fn bits(sim: &Simulator) -> Vec<u64> {
    let y = sim.state();
    let d = sim.derived();
    [
        y.x,
        y.v,
        y.xr,
        y.vr,
        y.theta,
        y.omega,
        y.torque,
        y.wheel_travel,
        y.skid_travel,
        d.chassis_accel_m_s2,
        d.transmitted_force_n,
        d.motor_torque_nm,
    ]
    .iter()
    .map(|v| v.to_bits())
    .chain([sim.contact_events()])
    .collect()
}

#[test]
fn a_sampled_robot_moves_bit_for_bit_as_an_unsampled_one() {
    // The DC motor, a towed load and a drive that climbs through resonance, reverses
    // and stops: rolling, sticking and sliding, and a clutch switch.
    let config = SimConfig {
        motor_kind: MotorKind::Dc,
        load: Load::Constant { force_n: -2.0 },
        ..SimConfig::default()
    };
    let mut sampled = Simulator::new(config.clone()).unwrap();
    let mut unsampled = Simulator::new(config).unwrap();
    let period = 0.002;
    for i in 0..4000u32 {
        let t = f64::from(i) * period;
        let command = ActuatorCommand {
            rotor_speed_hz: match t {
                t if t < 5.0 => (3.0 * t) as f32,
                t if t < 7.0 => 12.0,
                _ => 0.0,
            },
            clutch: if t < 5.5 {
                ClutchMode::Forward
            } else {
                ClutchMode::Reverse
            },
        };
        sampled.apply(&command);
        unsampled.apply(&command);
        sampled.advance(period);
        unsampled.advance(period);
        sampled.sample();
        assert_eq!(bits(&sampled), bits(&unsampled), "at {t:.3} s");
    }
    assert!(
        sampled.contact_events() > 50,
        "{}",
        sampled.contact_events()
    );
    assert!(sampled.state().x.abs() > 0.01, "{:?}", sampled.state());
}
