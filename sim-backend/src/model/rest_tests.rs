//! A state at rest skips its steps (`Model::stays_put`): that must give, bit for bit,
//! what stepping gives, on every robot, load and slope, through a drive and its stop.

use super::*;
use crate::sim::SimConfig;
use std::f64::consts::TAU;

/// What `advance` did before it could skip: every step taken.
fn stepped(
    model: &Model,
    y: &mut State,
    mode: &mut ContactMode,
    setpoint: f64,
    h: f64,
    steps: usize,
) -> usize {
    let mut trig = Trig::of(y.theta);
    (0..steps)
        .map(|_| model.advance_one(y, &mut trig, mode, setpoint, h))
        .sum()
}

fn bits(y: &State) -> [u64; 9] {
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
    ]
    .map(f64::to_bits)
}

fn model_for(config: &SimConfig) -> Model {
    Model::new(ModelInputs {
        robot: &config.robot,
        motor: &config.motor,
        surface: &config.surface,
        motor_kind: config.motor_kind,
        clutch: ClutchMode::Forward,
        load: config.load,
        slope_rad: config.slope_rad,
        hold_chassis: config.hold_chassis,
    })
}

#[test]
fn skipping_a_rest_gives_exactly_what_stepping_gives() {
    let configs = [
        SimConfig::default(),
        SimConfig {
            motor_kind: MotorKind::Ideal,
            ..SimConfig::default()
        },
        SimConfig {
            load: Load::Constant { force_n: -1.5 },
            ..SimConfig::default()
        },
        SimConfig {
            slope_rad: 0.05,
            ..SimConfig::default()
        },
    ];
    let (h, steps) = (1e-3, 2);
    let mut skipped = 0;
    for config in &configs {
        let model = model_for(config);
        let mut y = State::default();
        let mut mode = model.initial_mode(&y);
        // Parked, then driven at 12 Hz for a second, then stopped for three.
        let setpoints = (0..250)
            .map(|_| 0.0)
            .chain((0..500).map(|_| TAU * 12.0))
            .chain((0..1500).map(|_| 0.0));
        for (i, setpoint) in setpoints.enumerate() {
            let setpoint = model.clamp_setpoint(setpoint);
            let (mut reference, mut reference_mode) = (y, mode);
            let reference_events = stepped(
                &model,
                &mut reference,
                &mut reference_mode,
                setpoint,
                h,
                steps,
            );
            if model.stays_put(&y, Trig::of(y.theta), mode, setpoint, h) {
                skipped += 1;
            }
            let events = model.advance(&mut y, &mut mode, setpoint, h, steps);
            assert_eq!(bits(&y), bits(&reference), "{config:?}, sample {i}");
            assert_eq!(
                (mode, events),
                (reference_mode, reference_events),
                "sample {i}"
            );
            y.theta = y.theta.rem_euclid(TAU);
        }
    }
    // The parked start of the flat robots is skipped; the slope's springs sag first.
    assert!(skipped >= 3 * 250, "only {skipped} samples skipped");
}

#[test]
fn a_state_with_a_signed_zero_or_any_motion_is_stepped() {
    let model = model_for(&SimConfig::default());
    let trig = Trig::of(0.0);
    let mode = model.initial_mode(&State::default());
    assert!(model.stays_put(&State::default(), trig, mode, 0.0, 1e-3));
    for y in [
        State {
            v: -0.0,
            ..State::default()
        },
        State {
            xr: 1e-300,
            ..State::default()
        },
        State {
            omega: 1e-9,
            ..State::default()
        },
    ] {
        assert!(!model.stays_put(&y, trig, mode, 0.0, 1e-3), "{y:?}");
    }
    assert!(!model.stays_put(&State::default(), trig, mode, 1.0, 1e-3));
    // A creep too small to change x's bits in one step still moves it over many.
    let far_and_creeping = State {
        x: 1e6,
        v: 1e-12,
        ..State::default()
    };
    assert!(!model.stays_put(&far_and_creeping, trig, ContactMode::Stuck, 0.0, 1e-3));
    // Held by nothing: a load beyond static friction is an event due, not a rest.
    let overloaded = model_for(&SimConfig {
        load: Load::Constant { force_n: -100.0 },
        ..SimConfig::default()
    });
    let stuck = ContactMode::Stuck;
    assert!(!overloaded.stays_put(&State::default(), trig, stuck, 0.0, 1e-3));
}
