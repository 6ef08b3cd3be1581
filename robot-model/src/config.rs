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
    #[error("{}: {error}", path.display())]
    Parse { path: PathBuf, error: SyntaxError },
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
        Self::parse(&text).map_err(|error| ConfigError::Parse {
            path: path.to_owned(),
            error,
        })
    }

    /// Parses `robot.toml` text; the error is one line naming the line and the problem.
    pub fn parse(text: &str) -> Result<Self, SyntaxError> {
        toml::from_str(text).map_err(|e| SyntaxError::new(text, &e))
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

/// A `robot.toml` (or fleet file) text that is not valid TOML or names an unknown key,
/// as one line: `line N: message`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SyntaxError(String);

impl SyntaxError {
    /// `error` from parsing `text` (any TOML file: the fleet file says it the same way).
    pub fn new(text: &str, error: &toml::de::Error) -> Self {
        let message = error.message().replace('\n', " ");
        match error.span() {
            Some(span) => {
                let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
                SyntaxError(format!("line {line}: {message}"))
            }
            None => SyntaxError(message),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let err = RobotFile::parse("[robot]\nspring_stifness_n_m = 3.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("line 2:"), "{err}");
        assert!(err.contains("spring_stifness_n_m"), "{err}");
        assert!(!err.contains('\n'));
        let err = RobotFile::parse("[robot]\noscillating_mass_kg = \"heavy\"\n")
            .unwrap_err()
            .to_string();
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
