//! Frequency sweeps of one steady-state quantity.

use super::steady::{response, tow, MeasureOptions};
use crate::sim::SimConfig;
use robot_model::ParamError;
use serde::{Deserialize, Serialize};

/// What a sweep measures at each frequency.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Towing force in the dynamometer, N.
    Tow,
    /// Mean forward speed, m/s.
    Speed,
    /// Stroke amplitude, m.
    Amplitude,
}

impl Quantity {
    pub fn unit(self) -> &'static str {
        match self {
            Quantity::Tow => "N",
            Quantity::Speed => "m/s",
            Quantity::Amplitude => "m",
        }
    }

    pub fn column(self) -> &'static str {
        match self {
            Quantity::Tow => "towing_force_n",
            Quantity::Speed => "mean_speed_m_s",
            Quantity::Amplitude => "relative_amplitude_m",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepPoint {
    pub freq_hz: f64,
    pub value: f64,
}

/// Measures `quantity` at each of `freqs_hz`; `progress(done, total)` after each point.
pub fn sweep(
    config: &SimConfig,
    freqs_hz: &[f64],
    quantity: Quantity,
    hold_chassis: bool,
    options: &MeasureOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<SweepPoint>, ParamError> {
    let mut points = Vec::with_capacity(freqs_hz.len());
    for (i, &freq_hz) in freqs_hz.iter().enumerate() {
        let value = match quantity {
            Quantity::Tow => tow(config, freq_hz, options)?.towing_force_n,
            Quantity::Speed => response(config, freq_hz, hold_chassis, options)?.mean_speed_m_s,
            Quantity::Amplitude => {
                response(config, freq_hz, hold_chassis, options)?.relative_amplitude_m
            }
        };
        points.push(SweepPoint { freq_hz, value });
        progress(i + 1, freqs_hz.len());
    }
    Ok(points)
}

/// `from, from + step, …` up to `to` inclusive (within rounding).
pub fn frequency_grid(from_hz: f64, to_hz: f64, step_hz: f64) -> Result<Vec<f64>, ParamError> {
    robot_model::params::positive("--from-hz", from_hz)?;
    robot_model::params::positive("--step-hz", step_hz)?;
    if !(to_hz.is_finite() && to_hz >= from_hz) {
        return Err(ParamError::Inconsistent(format!(
            "--to-hz ({to_hz}) must not be below --from-hz ({from_hz})"
        )));
    }
    let count = ((to_hz - from_hz) / step_hz + 1e-9).floor() as usize + 1;
    if count > 100_000 {
        return Err(ParamError::Inconsistent(format!(
            "{count} sweep points is too many; use a larger --step-hz"
        )));
    }
    Ok((0..count).map(|i| from_hz + i as f64 * step_hz).collect())
}
