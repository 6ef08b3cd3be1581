//! Frequency sweeps of one steady-state quantity.

use super::steady::{drive_frequency, response, tow, MeasureOptions, MAX_DRIVE_FREQ_HZ};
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

/// Most frequencies one sweep visits.
pub const MAX_SWEEP_POINTS: usize = 100_000;

/// `from, from + step, …` up to `to` inclusive (within rounding).
pub fn frequency_grid(from_hz: f64, to_hz: f64, step_hz: f64) -> Result<Vec<f64>, ParamError> {
    drive_frequency("--from-hz", from_hz)?;
    robot_model::params::positive("--step-hz", step_hz)?;
    // Past the top, as the flag: the grid's first point beyond it would be said instead.
    if to_hz > MAX_DRIVE_FREQ_HZ {
        drive_frequency("--to-hz", to_hz)?;
    }
    if !(to_hz.is_finite() && to_hz >= from_hz) {
        return Err(ParamError::Inconsistent(format!(
            "--to-hz ({to_hz:?}) must not be below --from-hz ({from_hz:?})"
        )));
    }
    // Counted as a float first: a range the integers cannot hold saturated, then
    // overflowed when the last point was added.
    let count = ((to_hz - from_hz) / step_hz + 1e-9).floor() + 1.0;
    // NaN cannot come (both ends are finite, the step positive), but is refused too.
    if count.is_nan() || count > MAX_SWEEP_POINTS as f64 {
        let count = if count < 1e15 {
            format!("{count:.0}")
        } else {
            format!("{count:e}")
        };
        return Err(ParamError::Inconsistent(format!(
            "{count} sweep points is too many (at most {MAX_SWEEP_POINTS}); use a larger --step-hz"
        )));
    }
    Ok((0..count as usize)
        .map(|i| from_hz + i as f64 * step_hz)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_holds_its_ends_and_refuses_more_points_than_it_can_count() {
        let grid = frequency_grid(5.0, 6.0, 0.25).unwrap();
        assert_eq!(grid, vec![5.0, 5.25, 5.5, 5.75, 6.0]);
        assert_eq!(frequency_grid(5.0, 5.0, 1.0).unwrap(), vec![5.0]);
        // Until 2026-12-25 the count overflowed (a panic; an empty grid in a release build).
        for (to_hz, step_hz) in [(500.0, 1e-300), (50.0, 1e-9)] {
            let refused = frequency_grid(5.0, to_hz, step_hz).unwrap_err().to_string();
            assert!(refused.contains("sweep points is too many"), "{refused}");
        }
        // Past the analyses' range, said as the flag and its range, not as a grid point.
        for (from_hz, to_hz, flag) in [(5.0, 1e300, "--to-hz"), (0.01, 5.0, "--from-hz")] {
            let refused = frequency_grid(from_hz, to_hz, 1.0).unwrap_err().to_string();
            assert!(
                refused.starts_with(&format!("{flag} must be between 0.1 and 500")),
                "{refused}"
            );
        }
        assert!(frequency_grid(5.0, 4.0, 1.0).is_err());
        assert!(frequency_grid(5.0, f64::NAN, 1.0).is_err());
    }
}
