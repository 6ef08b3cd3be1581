//! Free vibration of the inner frame with the chassis held and the rotor at rest, and
//! the logarithmic-decrement fit of eqs. (7) and (7a).

use crate::model::{MotorKind, State};
use crate::sim::{SimConfig, Simulator};
use robot_model::closed_form::damping_ratio_from_log_decrement;
use robot_model::params::RobotParams;
use robot_model::ParamError;
use serde::Serialize;

/// Damping and natural frequency recovered from successive positive peaks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DecayFit {
    /// δ = ln(X_0 / X_n) / n.
    pub log_decrement: f64,
    pub damping_ratio: f64,
    pub damped_freq_hz: f64,
    /// f_n = f_d / √(1 − ζ²).
    pub natural_freq_hz: f64,
    pub cycles: usize,
}

/// Fits eq. (7a) to peaks `(time_s, amplitude)` of one sign, in time order. Needs two.
pub fn fit_log_decrement(peaks: &[(f64, f64)]) -> Option<DecayFit> {
    let (&(t0, x0), &(tn, xn)) = (peaks.first()?, peaks.last()?);
    let cycles = peaks.len() - 1;
    if cycles == 0 || x0 <= 0.0 || xn <= 0.0 || tn <= t0 {
        return None;
    }
    let log_decrement = (x0 / xn).ln() / cycles as f64;
    let damping_ratio = damping_ratio_from_log_decrement(log_decrement);
    let damped_freq_hz = cycles as f64 / (tn - t0);
    Some(DecayFit {
        log_decrement,
        damping_ratio,
        damped_freq_hz,
        natural_freq_hz: damped_freq_hz / (1.0 - damping_ratio * damping_ratio).sqrt(),
        cycles,
    })
}

/// Local maxima of uniformly sampled `values` (spacing `dt`, first at `t0`), refined by a
/// parabola through each maximum and its neighbours.
pub fn refined_maxima(t0: f64, dt: f64, values: &[f64]) -> Vec<(f64, f64)> {
    values
        .windows(3)
        .enumerate()
        .filter(|(_, w)| w[1] > w[0] && w[1] >= w[2])
        .map(|(i, w)| {
            let curvature = w[0] - 2.0 * w[1] + w[2];
            let offset = if curvature != 0.0 {
                0.5 * (w[0] - w[2]) / curvature
            } else {
                0.0
            };
            let peak = w[1] - 0.25 * (w[0] - w[2]) * offset;
            (t0 + (i as f64 + 1.0 + offset) * dt, peak)
        })
        .collect()
}

/// Releases the inner frame from `initial_stroke_m` with the chassis held and the rotor
/// locked at rest, and fits the first `cycles` decaying oscillations.
pub fn free_decay(
    robot: &RobotParams,
    initial_stroke_m: f64,
    cycles: usize,
) -> Result<Option<DecayFit>, ParamError> {
    let period = 1.0 / robot.natural_freq_hz();
    let dt = period / 200.0;
    let config = SimConfig {
        robot: *robot,
        motor_kind: MotorKind::Ideal,
        hold_chassis: true,
        max_step_s: dt,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(config)?;
    sim.set_state(State {
        xr: initial_stroke_m,
        ..State::default()
    });
    let samples = ((cycles as f64 + 1.5) * 200.0).ceil() as usize;
    let mut strokes = Vec::with_capacity(samples + 1);
    strokes.push(sim.state().xr);
    for _ in 0..samples {
        sim.advance(dt);
        strokes.push(sim.state().xr);
    }
    let peaks = refined_maxima(0.0, dt, &strokes);
    // The release point is the first maximum (t = 0); windows never report the edge.
    let mut all = vec![(0.0, initial_stroke_m)];
    all.extend(peaks.into_iter().take(cycles));
    Ok(fit_log_decrement(&all))
}
