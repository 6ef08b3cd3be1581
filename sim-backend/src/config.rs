//! `robot.toml`: robot, motor, surface and sensor parameters. Every key is optional; the
//! defaults are the paper's prototype on PV tiles. A `[surface]` table overrides the
//! `--surface` preset key by key.

use crate::params::{MotorParams, ParamError, RobotParams, SurfaceParams};
use crate::sensors::SensorConfig;
use crate::surface;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A `robot.toml` as written by a person.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotFile {
    pub robot: RobotParams,
    pub motor: MotorParams,
    pub surface: SurfaceOverrides,
    pub sensors: SensorConfig,
}

/// The `[surface]` table: any key given replaces the preset's value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfaceOverrides {
    pub mu_static: Option<f64>,
    pub mu_kinetic: Option<f64>,
    pub mu_rolling: Option<f64>,
}

/// A `robot.toml` or `--surface` that cannot be used, said so a person can fix it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The I/O error is part of the message, not a `source`: a chain printer
    /// (`anyhow`'s `{:#}`) would otherwise say it twice.
    #[error("cannot read {}: {reason}", path.display())]
    Io {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("unknown surface {name:?}; known surfaces: {}", surface::SURFACE_NAMES.join(", "))]
    UnknownSurface { name: String },
    #[error(transparent)]
    Param(#[from] ParamError),
}

impl RobotFile {
    /// Reads and checks a `robot.toml`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|reason| ConfigError::Io {
            path: path.to_owned(),
            reason,
        })?;
        Self::parse(&text).map_err(|message| ConfigError::Parse {
            path: path.to_owned(),
            message,
        })
    }

    /// Parses `robot.toml` text; the error is one line naming the line and the problem.
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| describe_toml_error(text, &e))
    }

    /// The surface: the named preset (PV when none is named) with this file's overrides.
    pub fn surface(&self, preset: Option<&str>) -> Result<SurfaceParams, ConfigError> {
        let name = preset.unwrap_or("pv");
        let base = surface::preset(name).ok_or_else(|| ConfigError::UnknownSurface {
            name: name.to_owned(),
        })?;
        let surface = SurfaceParams {
            mu_static: self.surface.mu_static.unwrap_or(base.mu_static),
            mu_kinetic: self.surface.mu_kinetic.unwrap_or(base.mu_kinetic),
            mu_rolling: self.surface.mu_rolling.unwrap_or(base.mu_rolling),
        };
        surface.validate()?;
        Ok(surface)
    }

    /// Checks every parameter.
    pub fn validate(&self, preset: Option<&str>) -> Result<(), ConfigError> {
        self.robot.validate()?;
        self.motor.validate()?;
        self.surface(preset)?;
        Ok(())
    }
}

/// A TOML error as one line: `line N: message`.
pub fn describe_toml_error(text: &str, error: &toml::de::Error) -> String {
    let message = error.message().replace('\n', " ");
    // Through `#[serde(flatten)]` an unknown key's span is the whole table: name the
    // line that defines the key instead.
    let unknown_key_line = message
        .strip_prefix("unknown field `")
        .and_then(|rest| rest.split_once('`'))
        .and_then(|(key, _)| line_defining(text, key));
    let span_line = error
        .span()
        .map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1);
    match unknown_key_line.or(span_line) {
        Some(line) => format!("line {line}: {message}"),
        None => message,
    }
}

/// The 1-based line on which `key = ...` is written (bare or quoted).
fn line_defining(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|line| {
            let line = line.trim_start();
            let rest = line
                .strip_prefix(key)
                .or_else(|| line.strip_prefix(&format!("\"{key}\"")));
            rest.is_some_and(|r| r.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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
                let config = crate::SimConfig {
                    robot: file.robot,
                    motor: file.motor,
                    sensors: file.sensors,
                    ..crate::SimConfig::default()
                };
                if let Ok(surface) = file.surface(None) {
                    let config = crate::SimConfig { surface, ..config };
                    prop_assert!(crate::Simulator::new(config).is_ok(), "{text}");
                }
            }
        }
    }

    #[test]
    fn an_unknown_key_is_reported_on_its_own_line() {
        // As the programs' config files are read: flags flattened into one table.
        #[derive(Debug, serde::Deserialize)]
        #[allow(dead_code)]
        struct Inner {
            a: Option<u8>,
        }
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Outer {
            b: Option<u8>,
            #[serde(flatten)]
            inner: Inner,
        }
        let text = "a = 1\n\n# comment\nfrobnicate = 3\n";
        let error = toml::from_str::<Outer>(text).unwrap_err();
        let described = describe_toml_error(text, &error);
        assert!(
            described.starts_with("line 4: unknown field"),
            "{described}"
        );
    }

    #[test]
    fn empty_file_is_the_prototype_on_pv() {
        let file = RobotFile::parse("").unwrap();
        assert_eq!(file.robot, RobotParams::default());
        assert_eq!(file.surface(None).unwrap(), surface::PV);
    }

    #[test]
    fn surface_table_overrides_the_preset_key_by_key() {
        let file = RobotFile::parse("[surface]\nmu_rolling = 0.05\n").unwrap();
        let s = file.surface(Some("tarmac")).unwrap();
        assert_eq!(s.mu_rolling, 0.05);
        assert_eq!(s.mu_static, surface::TARMAC.mu_static);
    }

    #[test]
    fn mistakes_are_one_line_errors() {
        let err = RobotFile::parse("[robot]\nspring_stifness_n_m = 3.0\n").unwrap_err();
        assert!(err.starts_with("line 2:"), "{err}");
        assert!(err.contains("spring_stifness_n_m"), "{err}");
        assert!(!err.contains('\n'));
        let err = RobotFile::parse("[robot]\noscillating_mass_kg = \"heavy\"\n").unwrap_err();
        assert!(err.contains("line 2"), "{err}");
        let file = RobotFile::parse("[surface]\nmu_kinetic = 0.9\n").unwrap();
        let err = file.surface(Some("pv")).unwrap_err().to_string();
        assert!(err.contains("mu_kinetic"), "{err}");
        let err = RobotFile::default()
            .surface(Some("ice"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("ice") && err.contains("tarmac"), "{err}");
    }
}
