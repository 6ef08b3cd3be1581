//! What the programs accept as a `robot.toml` builds a simulator.

use proptest::prelude::*;
use robot_model::RobotFile;
use sim_backend::{SimConfig, Simulator};

/// robot.toml-ish text: real sections and keys with arbitrary values, and garbage.
fn robot_files() -> impl Strategy<Value = String> {
    let section = prop_oneof![
        Just("[robot]"),
        Just("[motor]"),
        Just("[surface]"),
        Just("[sensors]"),
        Just("[nonsense]"),
    ];
    let key = prop_oneof![
        Just("oscillating_mass_kg"),
        Just("spring_stiffness_n_m"),
        Just("damping_ratio"),
        Just("mu_static"),
        Just("mu_kinetic"),
        Just("max_speed_hz"),
        Just("noise_seed"),
        Just("whatever"),
    ];
    let value = prop_oneof![
        any::<f64>().prop_map(|v| format!("{v:?}")),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        any::<i64>().prop_map(|v| v.to_string()),
        Just("\"text\"".to_owned()),
        Just("[1, 2]".to_owned()),
    ];
    prop_oneof![
        proptest::collection::vec((section, key, value), 0..6).prop_map(|lines| {
            lines
                .iter()
                .map(|(s, k, v)| format!("{s}\n{k} = {v}\n"))
                .collect::<String>()
        }),
        ".{0,200}",
    ]
}

proptest! {
    #[test]
    fn any_robot_file_is_a_valid_robot_or_an_error(text in robot_files()) {
        // What the programs do: parse, then validate (parsing alone checks syntax).
        let accepted = RobotFile::parse(&text)
            .ok()
            .filter(|file| file.validate(None).is_ok());
        if let Some(file) = accepted {
            // Accepted parameters must be usable: a simulator can be built on them.
            let config = SimConfig {
                robot: file.robot,
                motor: file.motor,
                sensors: file.sensors,
                ..SimConfig::default()
            };
            if let Ok(surface) = file.surface(None) {
                let config = SimConfig { surface, ..config };
                prop_assert!(Simulator::new(config).is_ok(), "{text}");
            }
        }
    }
}
