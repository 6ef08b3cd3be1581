//! A state's JSON, written field by field: the same bytes `serde_json` writes for
//! [`State`], without escaping its constant key names again for every state.
//!
//! Why: the station encodes every state it takes (a thousand robots: 50,000 a second)
//! for the archive and the live feed. Through serde, 40 % of the ingest thread went to
//! that, most of it scanning each key for characters to escape and dispatching each
//! field. Numbers, enums and the goal still go through `serde_json`, so their text is
//! exactly its own; a test holds the whole to `serde_json::to_vec` on random states.

use proto::State;
use serde::Serialize;

/// Appends `state` as JSON to `out`, byte for byte what `serde_json::to_writer` writes.
pub fn write_state(state: &State, out: &mut Vec<u8>) {
    // Destructured without `..`: a field appended to `State` fails to compile here
    // until it is written too.
    let State {
        t_ns,
        seq,
        mode,
        direction,
        speed_setpoint,
        drive_freq_hz,
        natural_freq_hz,
        damping_ratio,
        phase_lag_rad,
        stroke_amplitude_m,
        transmitted_force_n,
        chassis_velocity_m_s,
        odometry_m,
        backslip_ratio,
        backend,
        link_frames,
        link_crc_errors,
        link_resyncs,
        electrical_power_w,
        metres_per_joule,
        goal,
        goal_remaining,
        position_m,
    } = state;
    out.extend_from_slice(b"{\"t_ns\":");
    value(out, t_ns);
    out.extend_from_slice(b",\"seq\":");
    value(out, seq);
    out.extend_from_slice(b",\"mode\":");
    value(out, mode);
    out.extend_from_slice(b",\"direction\":");
    value(out, direction);
    for (key, number) in [
        (&b",\"speed_setpoint\":"[..], speed_setpoint),
        (b",\"drive_freq_hz\":", drive_freq_hz),
        (b",\"natural_freq_hz\":", natural_freq_hz),
        (b",\"damping_ratio\":", damping_ratio),
        (b",\"phase_lag_rad\":", phase_lag_rad),
        (b",\"stroke_amplitude_m\":", stroke_amplitude_m),
        (b",\"transmitted_force_n\":", transmitted_force_n),
        (b",\"chassis_velocity_m_s\":", chassis_velocity_m_s),
        (b",\"odometry_m\":", odometry_m),
        (b",\"backslip_ratio\":", backslip_ratio),
    ] {
        out.extend_from_slice(key);
        value(out, number);
    }
    out.extend_from_slice(b",\"backend\":");
    value(out, backend);
    out.extend_from_slice(b",\"link_frames\":");
    value(out, link_frames);
    out.extend_from_slice(b",\"link_crc_errors\":");
    value(out, link_crc_errors);
    out.extend_from_slice(b",\"link_resyncs\":");
    value(out, link_resyncs);
    out.extend_from_slice(b",\"electrical_power_w\":");
    value(out, electrical_power_w);
    out.extend_from_slice(b",\"metres_per_joule\":");
    value(out, metres_per_joule);
    out.extend_from_slice(b",\"goal\":");
    value(out, goal);
    out.extend_from_slice(b",\"goal_remaining\":");
    value(out, goal_remaining);
    out.extend_from_slice(b",\"position_m\":");
    value(out, position_m);
    out.push(b'}');
}

/// A value as `serde_json` writes it (an integer; a float: shortest round trip, or
/// `null` when not finite; an enum: its name).
fn value(out: &mut Vec<u8>, value: &impl Serialize) {
    // Into a Vec, and of types that always serialise: cannot fail.
    let _ = value.serialize(&mut serde_json::Serializer::new(out));
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proto::{BackendKind, Direction, Goal, Mode};

    fn any_float() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            Just(0.0),
            Just(-0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            -1e3..1e3f64,
        ]
    }

    fn any_state() -> impl Strategy<Value = State> {
        (
            (any::<u64>(), any::<u64>(), 0..Mode::ALL.len(), 0..3usize),
            prop::collection::vec(any_float(), 14),
            (any::<bool>(), any::<u64>(), any::<u64>(), any::<u64>()),
            prop_oneof![
                Just(None),
                any_float().prop_map(|d| Some(Goal::DistanceM(d))),
                any_float().prop_map(|t| Some(Goal::DurationS(t))),
            ],
        )
            .prop_map(|((t_ns, seq, mode, direction), f, link, goal)| State {
                t_ns,
                seq,
                mode: Mode::ALL[mode],
                direction: [Direction::Forward, Direction::Reverse, Direction::None][direction],
                speed_setpoint: f[0],
                drive_freq_hz: f[1],
                natural_freq_hz: f[2],
                damping_ratio: f[3],
                phase_lag_rad: f[4],
                stroke_amplitude_m: f[5],
                transmitted_force_n: f[6],
                chassis_velocity_m_s: f[7],
                odometry_m: f[8],
                backslip_ratio: f[9],
                backend: if link.0 {
                    BackendKind::Serial
                } else {
                    BackendKind::Sim
                },
                link_frames: link.1,
                link_crc_errors: link.2,
                link_resyncs: link.3,
                electrical_power_w: f[10],
                metres_per_joule: f[11],
                goal,
                goal_remaining: f[12],
                position_m: f[13],
            })
    }

    proptest! {
        #[test]
        fn writes_what_serde_json_writes(state in any_state()) {
            let mut written = Vec::new();
            write_state(&state, &mut written);
            prop_assert_eq!(
                String::from_utf8(written).unwrap(),
                serde_json::to_string(&state).unwrap()
            );
        }
    }

    #[test]
    fn a_default_state_too() {
        let mut written = Vec::new();
        write_state(&State::default(), &mut written);
        assert_eq!(written, serde_json::to_vec(&State::default()).unwrap());
    }
}
