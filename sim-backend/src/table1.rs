//! The paper's Table 1 (towing force on three grounds, two configurations) and the one
//! parameter set per configuration and surface that reproduces it.
//!
//! Configuration A is the prototype of section III (M = 1.0 kg, M_T = 2.5 kg); B adds
//! 0.6 kg to the inner frame (M = 1.6 kg, M_T = 3.12 kg; the chassis gains 0.02 kg of
//! fixings). Both use one spring set, k = 7195 N/m with ζ = 0.1: the held resonance is
//! 13.5 Hz for A and 10.7 Hz for B. The frequencies in the table are the drive
//! frequencies; the towing force is the mean pull in a soft dynamometer
//! ([`crate::Load::towing_dynamometer`]). The surfaces differ only in friction
//! ([`robot_model::surface`]): μs 0.47 / 0.59 / 0.64 for PV / tarmac / cement, all below the
//! 0.6–0.8 handbooks give for rubber on dry asphalt or concrete, as fits the
//! prototype's hard, machined, tread-less wheels.

use crate::analysis::{tow, MeasureOptions};
use crate::model::MotorKind;
use crate::sim::SimConfig;
use robot_model::params::{ParamError, RobotParams};
use robot_model::surface;
use serde::Serialize;

/// A configuration of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Configuration {
    /// M = 1.0 kg, M_T = 2.5 kg (M/M_T = 0.4): the prototype.
    A,
    /// M = 1.6 kg, M_T = 3.12 kg (M/M_T = 0.52).
    B,
}

impl Configuration {
    pub fn robot(self) -> RobotParams {
        let prototype = RobotParams::default();
        match self {
            Configuration::A => prototype,
            Configuration::B => RobotParams {
                oscillating_mass_kg: 1.6,
                chassis_mass_kg: 1.52,
                ..prototype
            },
        }
    }
}

/// One measurement of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Measurement {
    pub surface: &'static str,
    pub configuration: Configuration,
    pub freq_hz: f64,
    pub measured_n: f64,
}

/// Table 1 of the paper, row by row.
pub const MEASUREMENTS: [Measurement; 7] = [
    row("pv", Configuration::A, 6.33, 2.5),
    row("pv", Configuration::A, 10.7, 4.5),
    row("pv", Configuration::A, 10.8, 5.0),
    row("pv", Configuration::A, 12.5, 4.8),
    row("tarmac", Configuration::B, 10.8, 7.5),
    row("tarmac", Configuration::B, 12.5, 8.0),
    row("cement", Configuration::B, 13.7, 8.5),
];

const fn row(
    surface: &'static str,
    configuration: Configuration,
    freq_hz: f64,
    measured_n: f64,
) -> Measurement {
    Measurement {
        surface,
        configuration,
        freq_hz,
        measured_n,
    }
}

/// A row measured vs simulated. `error_ratio` = (simulated − measured) / measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Comparison {
    pub surface: &'static str,
    pub configuration: Configuration,
    pub freq_hz: f64,
    pub measured_n: f64,
    pub simulated_n: f64,
    pub error_ratio: f64,
}

/// The simulation setup for one row: its configuration on its surface, ideal drive.
pub fn setup(measurement: &Measurement) -> SimConfig {
    SimConfig {
        robot: measurement.configuration.robot(),
        surface: surface::preset(measurement.surface).unwrap_or(surface::PV),
        motor_kind: MotorKind::Ideal,
        ..SimConfig::default()
    }
}

/// Simulates every row of Table 1.
pub fn compare() -> Result<Vec<Comparison>, ParamError> {
    MEASUREMENTS
        .iter()
        .map(|m| {
            let simulated_n = tow(&setup(m), m.freq_hz, &MeasureOptions::default())?.towing_force_n;
            Ok(Comparison {
                surface: m.surface,
                configuration: m.configuration,
                freq_hz: m.freq_hz,
                measured_n: m.measured_n,
                simulated_n,
                error_ratio: (simulated_n - m.measured_n) / m.measured_n,
            })
        })
        .collect()
}

/// Root-mean-square of the error ratios.
pub fn rms_error(rows: &[Comparison]) -> f64 {
    (rows.iter().map(|r| r.error_ratio.powi(2)).sum::<f64>() / rows.len().max(1) as f64).sqrt()
}
