//! Golden bytes pin the wire format; property tests pin the round trip.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use proto::{decode, encode, ActuatorCommand, ClutchMode, DecodeError, SensorSample};

#[test]
fn actuator_command_golden_bytes() {
    let cmd = ActuatorCommand {
        rotor_speed_hz: 12.5,
        clutch: ClutchMode::Reverse,
    };
    // f32 12.5 little-endian is 00 00 48 41; the clutch enum is varint index 1.
    let bytes = encode(&cmd).unwrap();
    assert_eq!(bytes, [0x00, 0x00, 0x48, 0x41, 0x01]);
    assert_eq!(decode::<ActuatorCommand>(&bytes).unwrap(), cmd);
}

#[test]
fn sensor_sample_golden_bytes() {
    let sample = SensorSample {
        t_ns: 300,
        rotor_angle_rad: 1.0,
        rotor_speed_hz: 2.0,
        stroke_m: -0.5,
        chassis_accel_m_s2: 0.0,
        wheel_encoder_count: -2,
        idler_velocity_m_s: 0.25,
        motor_current_a: 4.0,
        clutch: ClutchMode::Locked,
    };
    let bytes = encode(&sample).unwrap();
    #[rustfmt::skip]
    let expected = [
        0xAC, 0x02,             // t_ns 300 as varint
        0x00, 0x00, 0x80, 0x3F, // 1.0
        0x00, 0x00, 0x00, 0x40, // 2.0
        0x00, 0x00, 0x00, 0xBF, // -0.5
        0x00, 0x00, 0x00, 0x00, // 0.0
        0x03,                   // -2 zigzag
        0x00, 0x00, 0x80, 0x3E, // 0.25
        0x00, 0x00, 0x80, 0x40, // 4.0
        0x03,                   // ClutchMode::Locked
    ];
    assert_eq!(bytes, expected);
    assert_eq!(decode::<SensorSample>(&bytes).unwrap(), sample);
}

#[test]
fn command_golden_bytes_end_with_the_send_time() {
    let command = proto::Command {
        command_id: 5,
        station_id: "gs".into(),
        kind: proto::CommandKind::Stop,
        sent_unix_ns: 300,
    };
    let bytes = encode(&command).unwrap();
    #[rustfmt::skip]
    let expected = [
        0x05,             // command_id
        0x02, b'g', b's', // station_id
        0x01,             // CommandKind::Stop
        0xAC, 0x02,       // sent_unix_ns 300, appended last
    ];
    assert_eq!(bytes, expected);
    assert_eq!(decode::<proto::Command>(&bytes).unwrap(), command);
}

#[test]
fn goal_and_zero_commands_are_appended_variants_with_golden_bytes() {
    let command = |kind| proto::Command {
        command_id: 5,
        station_id: "gs".into(),
        kind,
        sent_unix_ns: 300,
    };
    let until = command(proto::CommandKind::DriveUntil {
        direction: proto::Direction::Reverse,
        speed: 1.0,
        until: proto::Goal::DurationS(2.0),
    });
    let bytes = encode(&until).unwrap();
    #[rustfmt::skip]
    let expected = [
        0x05, 0x02, b'g', b's',
        0x02,                                           // CommandKind::DriveUntil, after Stop
        0x01,                                           // Direction::Reverse
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xF0, 0x3F, // speed 1.0
        0x01,                                           // Goal::DurationS
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, // 2.0
        0xAC, 0x02,
    ];
    assert_eq!(bytes, expected);
    assert_eq!(decode::<proto::Command>(&bytes).unwrap(), until);
    let zero = command(proto::CommandKind::ZeroPosition);
    let bytes = encode(&zero).unwrap();
    assert_eq!(bytes, [0x05, 0x02, b'g', b's', 0x03, 0xAC, 0x02]);
    assert_eq!(decode::<proto::Command>(&bytes).unwrap(), zero);
}

#[test]
fn an_ack_ends_with_its_refusal_code() {
    let ack = proto::Ack::rejected(7, Some(proto::Refusal::OutsideTravelLimits), "x");
    let bytes = encode(&ack).unwrap();
    #[rustfmt::skip]
    let expected = [
        0x07,             // command_id
        0x01,             // AckResult::Rejected
        0x01, 0x01, b'x', // Some("x")
        0x01, 0x01,       // Some(Refusal::OutsideTravelLimits), appended last
    ];
    assert_eq!(bytes, expected);
    assert_eq!(decode::<proto::Ack>(&bytes).unwrap(), ack);
}

#[test]
fn trailing_bytes_are_rejected() {
    let mut bytes = encode(&ActuatorCommand::default()).unwrap();
    bytes.push(0);
    assert_eq!(
        decode::<ActuatorCommand>(&bytes),
        Err(DecodeError::TrailingBytes(1))
    );
}

#[test]
fn truncated_and_unknown_variants_are_rejected() {
    let bytes = encode(&ActuatorCommand::default()).unwrap();
    assert!(matches!(
        decode::<ActuatorCommand>(&bytes[..3]),
        Err(DecodeError::Malformed(_))
    ));
    assert!(matches!(
        decode::<ActuatorCommand>(&[0, 0, 0, 0, 9]),
        Err(DecodeError::Malformed(_))
    ));
}

fn clutch() -> impl Strategy<Value = ClutchMode> {
    prop_oneof![
        Just(ClutchMode::Forward),
        Just(ClutchMode::Reverse),
        Just(ClutchMode::Free),
        Just(ClutchMode::Locked),
    ]
}

proptest! {
    #[test]
    fn actuator_command_round_trips(speed in -1e6f32..1e6, clutch in clutch()) {
        let cmd = ActuatorCommand { rotor_speed_hz: speed, clutch };
        prop_assert_eq!(decode::<ActuatorCommand>(&encode(&cmd).unwrap()).unwrap(), cmd);
    }

    #[test]
    fn sensor_sample_round_trips(
        t_ns in any::<u64>(),
        floats in proptest::array::uniform6(-1e9f32..1e9),
        count in any::<i32>(),
        clutch in clutch(),
    ) {
        let sample = SensorSample {
            t_ns,
            rotor_angle_rad: floats[0],
            rotor_speed_hz: floats[1],
            stroke_m: floats[2],
            chassis_accel_m_s2: floats[3],
            wheel_encoder_count: count,
            idler_velocity_m_s: floats[4],
            motor_current_a: floats[5],
            clutch,
        };
        prop_assert_eq!(decode::<SensorSample>(&encode(&sample).unwrap()).unwrap(), sample);
    }

    #[test]
    fn decoding_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
        let _ = decode::<SensorSample>(&bytes);
        let _ = decode::<ActuatorCommand>(&bytes);
    }
}

#[test]
fn event_kinds_keep_their_indices_and_new_ones_come_last() {
    use proto::EventKind;
    for (kind, index) in [
        (EventKind::ModeChanged, 0u8),
        (EventKind::BackendRestored, 8),
        (EventKind::GoalReached, 9),
        (EventKind::TravelLimit, 10),
        (EventKind::CarriedAway, 11),
    ] {
        let bytes = encode(&kind).unwrap();
        assert_eq!(bytes, [index], "{kind:?}");
        assert_eq!(decode::<EventKind>(&bytes).unwrap(), kind);
    }
    assert!(decode::<EventKind>(&[12]).is_err());
}

fn robot_info(surface: Option<f64>, limits: Option<(f64, f64)>) -> proto::RobotInfo {
    proto::RobotInfo {
        agent_version: "0.1.0".into(),
        protocol_version: 1,
        backend: proto::BackendKind::Serial,
        simulated_surface: surface.map(|mu| proto::SurfaceFriction {
            mu_static: mu,
            mu_kinetic: mu / 2.0,
            mu_rolling: mu / 100.0,
        }),
        control_period_s: 0.01,
        telemetry_hz: 50.0,
        failsafe_timeout_s: 0.5,
        backslip_limit: 0.02,
        travel_limits: limits.map(|(min_m, max_m)| proto::TravelLimits { min_m, max_m }),
        robot: proto::RobotDescription {
            eccentric_mass_kg: 0.12,
            eccentricity_m: 0.0125,
            oscillating_mass_kg: 1.0,
            chassis_mass_kg: 1.5,
            spring_stiffness_n_m: 7195.0,
            damping_ratio: 0.1,
            motor_max_speed_hz: 60.0,
            motor_max_power_w: 40.0,
        },
    }
}

/// The info answer's layout: its fields in order, `f64`s as 8 little-endian bytes.
#[test]
fn robot_info_golden_bytes() {
    let info = robot_info(None, Some((-0.5, 2.0)));
    let bytes = encode(&info).unwrap();
    let mut expected = vec![0x05, b'0', b'.', b'1', b'.', b'0']; // agent_version
    expected.push(0x01); // protocol_version 1 (varint)
    expected.push(0x01); // BackendKind::Serial
    expected.push(0x00); // simulated_surface: None
    for x in [0.01, 50.0, 0.5, 0.02] {
        expected.extend(f64::to_le_bytes(x));
    }
    expected.push(0x01); // travel_limits: Some
    #[rustfmt::skip]
    expected.extend([
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0xE0, 0xBF, // -0.5
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x40, //  2.0
    ]);
    for x in [0.12, 0.0125, 1.0, 1.5, 7195.0, 0.1, 60.0, 40.0] {
        expected.extend(f64::to_le_bytes(x));
    }
    assert_eq!(bytes, expected);
    assert_eq!(decode::<proto::RobotInfo>(&bytes).unwrap(), info);
}

#[test]
fn robot_info_that_a_station_would_not_show_is_implausible() {
    assert!(robot_info(Some(0.9), Some((-0.5, 2.0))).is_plausible());
    let mut long = robot_info(None, None);
    long.agent_version = "9".repeat(proto::MAX_INFO_TEXT + 1);
    let mut control = robot_info(None, None);
    control.agent_version = "0.1\u{1b}[2J".into();
    let mut nan = robot_info(None, None);
    nan.robot.spring_stiffness_n_m = f64::NAN;
    let slippery_nan = robot_info(Some(f64::NAN), None);
    let backwards = robot_info(None, Some((2.0, -0.5)));
    let infinite = robot_info(None, Some((f64::NEG_INFINITY, 1.0)));
    for bad in [&long, &control, &nan, &slippery_nan, &backwards, &infinite] {
        assert!(!bad.is_plausible(), "{bad:?}");
    }
    control.agent_version = "0.1.0".into();
    assert!(control.is_plausible());
}

proptest! {
    #[test]
    fn robot_info_round_trips(
        version in "[ -~]{0,64}",
        surface in proptest::option::of(proptest::array::uniform3(0.0f64..10.0)),
        numbers in proptest::array::uniform12(-1e9f64..1e9),
        limits in proptest::option::of((-1e3f64..0.0, 0.0f64..1e3)),
        protocol_version in any::<u16>(),
    ) {
        let info = proto::RobotInfo {
            agent_version: version,
            protocol_version,
            backend: proto::BackendKind::Sim,
            simulated_surface: surface.map(|[mu_static, mu_kinetic, mu_rolling]| proto::SurfaceFriction {
                mu_static,
                mu_kinetic,
                mu_rolling,
            }),
            control_period_s: numbers[0],
            telemetry_hz: numbers[1],
            failsafe_timeout_s: numbers[2],
            backslip_limit: numbers[3],
            travel_limits: limits.map(|(min_m, max_m)| proto::TravelLimits { min_m, max_m }),
            robot: proto::RobotDescription {
                eccentric_mass_kg: numbers[4],
                eccentricity_m: numbers[5],
                oscillating_mass_kg: numbers[6],
                chassis_mass_kg: numbers[7],
                spring_stiffness_n_m: numbers[8],
                damping_ratio: numbers[9],
                motor_max_speed_hz: numbers[10],
                motor_max_power_w: numbers[11],
            },
        };
        prop_assert_eq!(decode::<proto::RobotInfo>(&encode(&info).unwrap()).unwrap(), info);
    }
}
