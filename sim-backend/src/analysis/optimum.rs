//! The best constant drive frequency under a load: the fastest steady speed whose
//! back-slip stays within a limit; where two frequencies give the same speed within
//! 1 %, the one drawing less electrical power. What an online controller is measured
//! against.

use super::steady::{response, MeasureOptions, Response};
use crate::sim::SimConfig;
use robot_model::ParamError;
use serde::Serialize;

/// Speeds within this share of the best count as the same (then power decides).
pub const SAME_SPEED: f64 = 0.01;

/// `vibrosim optimum`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Optimum {
    pub freq_hz: f64,
    pub mean_speed_m_s: f64,
    pub backslip_ratio: f64,
    pub electrical_power_w: f64,
    /// Ground distance per electrical energy, m/J.
    pub metres_per_joule: f64,
}

impl From<&Response> for Optimum {
    fn from(r: &Response) -> Optimum {
        Optimum {
            freq_hz: r.freq_hz,
            mean_speed_m_s: r.mean_speed_m_s,
            backslip_ratio: r.backslip_ratio,
            electrical_power_w: r.electrical_power_w,
            metres_per_joule: if r.electrical_power_w > 0.0 {
                r.mean_speed_m_s.max(0.0) / r.electrical_power_w
            } else {
                0.0
            },
        }
    }
}

/// Among `points`, the fastest within `backslip_limit`, the least power among those as
/// fast within [`SAME_SPEED`]; `None` if none moves forward within the limit.
pub fn best_of(points: &[Response], backslip_limit: f64) -> Option<Optimum> {
    let allowed = || {
        points
            .iter()
            .filter(|r| r.backslip_ratio <= backslip_limit && r.mean_speed_m_s > 0.0)
    };
    let fastest = allowed().map(|r| r.mean_speed_m_s).fold(0.0, f64::max);
    allowed()
        .filter(|r| r.mean_speed_m_s >= (1.0 - SAME_SPEED) * fastest)
        .min_by(|a, b| a.electrical_power_w.total_cmp(&b.electrical_power_w))
        .map(Optimum::from)
}

/// Measures the steady state at each of `freqs_hz`, then on a grid five times finer
/// around the best, and returns the best (see [`best_of`]); `progress(done, total)`.
pub fn optimum(
    config: &SimConfig,
    freqs_hz: &[f64],
    backslip_limit: f64,
    options: &MeasureOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Option<Optimum>, ParamError> {
    let step = match freqs_hz {
        [a, b, ..] => (b - a).abs(),
        _ => 0.0,
    };
    let total = freqs_hz.len() + 8;
    let mut points = Vec::with_capacity(total);
    for (i, &f) in freqs_hz.iter().enumerate() {
        points.push(response(config, f, false, options)?);
        progress(i + 1, total);
    }
    let Some(coarse) = best_of(&points, backslip_limit) else {
        return Ok(None);
    };
    if step > 0.0 {
        let fine = step / 5.0;
        for (i, k) in [-4.0, -3.0, -2.0, -1.0, 1.0, 2.0, 3.0, 4.0]
            .iter()
            .enumerate()
        {
            let f = coarse.freq_hz + k * fine;
            if f >= super::steady::MIN_DRIVE_FREQ_HZ {
                points.push(response(config, f, false, options)?);
            }
            progress(freqs_hz.len() + i + 1, total);
        }
    }
    Ok(best_of(&points, backslip_limit))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(freq_hz: f64, speed: f64, backslip: f64, power: f64) -> Response {
        Response {
            freq_hz,
            freq_ratio: 1.0,
            relative_amplitude_m: 0.0,
            phase_lag_rad: 0.0,
            transmitted_force_n: 0.0,
            mean_speed_m_s: speed,
            backslip_ratio: backslip,
            electrical_power_w: power,
        }
    }

    #[test]
    fn the_fastest_within_the_limit_wins_and_power_breaks_near_ties() {
        let points = [
            point(10.0, 0.050, 0.01, 2.0),
            point(11.0, 0.080, 0.05, 3.0), // fastest, but slips too much
            point(12.0, 0.070, 0.015, 4.0),
            point(13.0, 0.0695, 0.01, 3.5), // within 1 % of 0.070, less power
        ];
        let best = best_of(&points, 0.02).unwrap();
        assert_eq!(best.freq_hz, 13.0);
        assert!((best.metres_per_joule - 0.0695 / 3.5).abs() < 1e-12);
        assert_eq!(best_of(&points, 0.06).unwrap().freq_hz, 11.0);
        assert_eq!(best_of(&points, 0.001), None);
    }
}
