//! Periodic steady states at a fixed drive frequency: the stroke's amplitude and phase,
//! the transmitted force, the mean speed, and the towing force in the paper's soft
//! dynamometer.

use crate::model::Load;
use crate::sim::{SimConfig, Simulator};
use robot_model::ParamError;
use serde::Serialize;
use std::f64::consts::TAU;

/// How long to let transients die and how long to average.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasureOptions {
    /// Time before measuring; `None` picks ≥ 12 time constants of the spring's decay.
    pub settle_s: Option<f64>,
    /// Averaging time (rounded up to whole drive cycles).
    pub measure_s: f64,
    /// Longest a towing run may take to reach equilibrium.
    pub max_tow_s: f64,
}

impl Default for MeasureOptions {
    fn default() -> Self {
        MeasureOptions {
            settle_s: None,
            measure_s: 2.0,
            max_tow_s: 60.0,
        }
    }
}

/// `vibrosim response`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Response {
    /// Mean rotor frequency over the measurement (the set frequency for the ideal drive).
    pub freq_hz: f64,
    /// freq_hz / f_n with f_n = √(k/M)/2π.
    pub freq_ratio: f64,
    /// Fundamental amplitude of the stroke x_r.
    pub relative_amplitude_m: f64,
    /// Lag of the stroke's fundamental behind the excitation m·e·ω²·sin θ.
    pub phase_lag_rad: f64,
    /// Fundamental amplitude of k·x_r + c·ẋ_r.
    pub transmitted_force_n: f64,
    pub mean_speed_m_s: f64,
    /// Backward skid per distance the wheels rolled (0 with the chassis held).
    pub backslip_ratio: f64,
    /// Mean electrical power of the motor, k_t·I·ω + R·I² with I = τ/k_t, W.
    pub electrical_power_w: f64,
}

/// `vibrosim tow`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tow {
    pub freq_hz: f64,
    /// Mean pull on the dynamometer at equilibrium, positive when the robot pulls forward.
    pub towing_force_n: f64,
}

/// Lock-in sums of a signal against sin θ and cos θ, sampled uniformly in time.
#[derive(Debug, Default, Clone, Copy)]
struct LockIn {
    in_phase: f64,
    quadrature: f64,
    samples: usize,
}

impl LockIn {
    fn add(&mut self, value: f64, sin_t: f64, cos_t: f64) {
        self.in_phase += value * sin_t;
        self.quadrature += value * cos_t;
        self.samples += 1;
    }

    /// For value = A·sin(θ − ψ): (A, ψ).
    fn amplitude_phase(&self) -> (f64, f64) {
        let n = self.samples.max(1) as f64;
        let i = 2.0 * self.in_phase / n;
        let q = 2.0 * self.quadrature / n;
        ((i * i + q * q).sqrt(), (-q).atan2(i))
    }
}

fn settle_time(config: &SimConfig, options: &MeasureOptions) -> f64 {
    options.settle_s.unwrap_or_else(|| {
        let decay_rate = config.robot.damping_ratio * config.robot.natural_freq_rad_s();
        (12.0 / decay_rate.max(1e-3)).clamp(2.0, 60.0)
    })
}

/// Steps per drive cycle so that the step divides the cycle and is ≤ `max_step_s`.
fn cycle_steps(config: &SimConfig, freq_hz: f64) -> (usize, f64) {
    let period = 1.0 / freq_hz;
    let steps = (period / config.max_step_s).ceil().max(8.0) as usize;
    (steps, period / steps as f64)
}

/// Drive frequencies the analyses accept: far beyond any eccentric motor at the top, and
/// at the bottom where one cycle still takes a bounded number of steps. (1e308 Hz made
/// `vibrosim response` run forever.)
pub const MIN_DRIVE_FREQ_HZ: f64 = 0.1;
pub const MAX_DRIVE_FREQ_HZ: f64 = 500.0;

fn check_frequency(freq_hz: f64) -> Result<(), ParamError> {
    drive_frequency("drive frequency (Hz)", freq_hz).map(|_| ())
}

/// `freq_hz` if the analyses accept it, else its refusal, said as `name` (a program's
/// flag: `--freq-hz`).
pub fn drive_frequency(name: &'static str, freq_hz: f64) -> Result<f64, ParamError> {
    if (MIN_DRIVE_FREQ_HZ..=MAX_DRIVE_FREQ_HZ).contains(&freq_hz) {
        Ok(freq_hz)
    } else {
        Err(ParamError::OutOfRange {
            name,
            value: freq_hz,
            min: MIN_DRIVE_FREQ_HZ,
            max: MAX_DRIVE_FREQ_HZ,
        })
    }
}

/// The periodic steady state at `freq_hz`, chassis free or held.
pub fn response(
    config: &SimConfig,
    freq_hz: f64,
    hold_chassis: bool,
    options: &MeasureOptions,
) -> Result<Response, ParamError> {
    check_frequency(freq_hz)?;
    let mut config = config.clone();
    config.hold_chassis = hold_chassis;
    let (steps, h) = cycle_steps(&config, freq_hz);
    let settle_cycles = (settle_time(&config, options) * freq_hz).ceil() as usize;
    let measure_cycles = (options.measure_s * freq_hz).ceil().max(1.0) as usize;
    let mut sim = Simulator::new(config)?;
    sim.set_rotor_speed_hz(freq_hz);
    for _ in 0..settle_cycles * steps {
        sim.advance(h);
    }
    let start = *sim.state();
    let (x_start, t_start) = (start.x, sim.time_s());
    let motor = sim.config().motor;
    let mut energy_j = 0.0;
    let mut rotor_turns = 0.0;
    let mut stroke = LockIn::default();
    let mut force = LockIn::default();
    for _ in 0..measure_cycles * steps {
        let before = sim.state().theta;
        sim.advance(h);
        let y = *sim.state();
        rotor_turns += (y.theta - before).rem_euclid(TAU) / TAU;
        let (s, c) = y.theta.sin_cos();
        stroke.add(y.xr, s, c);
        let derived = sim.derived();
        force.add(derived.transmitted_force_n, s, c);
        let current = derived.motor_torque_nm / motor.torque_constant_nm_a;
        let power =
            derived.motor_torque_nm * y.omega + motor.winding_resistance_ohm * current * current;
        energy_j += power.max(0.0) * h;
    }
    let end = *sim.state();
    let rolled = end.wheel_travel - start.wheel_travel;
    let skidded = end.skid_travel - start.skid_travel;
    let elapsed = sim.time_s() - t_start;
    let (amplitude, phase) = stroke.amplitude_phase();
    let (force_amplitude, _) = force.amplitude_phase();
    let measured_freq = rotor_turns / elapsed;
    let response = Response {
        freq_hz: measured_freq,
        freq_ratio: measured_freq / sim.config().robot.natural_freq_hz(),
        relative_amplitude_m: amplitude,
        phase_lag_rad: phase.rem_euclid(TAU),
        transmitted_force_n: force_amplitude,
        mean_speed_m_s: if hold_chassis {
            0.0
        } else {
            (end.x - x_start) / elapsed
        },
        backslip_ratio: if rolled.abs() > 1e-9 {
            skidded / rolled.abs()
        } else {
            0.0
        },
        electrical_power_w: energy_j / elapsed,
    };
    stayed_finite(
        freq_hz,
        &[
            response.freq_hz,
            response.relative_amplitude_m,
            response.phase_lag_rad,
            response.transmitted_force_n,
            response.mean_speed_m_s,
            response.backslip_ratio,
            response.electrical_power_w,
        ],
    )?;
    Ok(response)
}

/// The last check on what an analysis reports: a figure that is not finite is the
/// simulation diverging (parameters the step check let pass), never a result to print.
fn stayed_finite(freq_hz: f64, figures: &[f64]) -> Result<(), ParamError> {
    if figures.iter().all(|f| f.is_finite()) {
        Ok(())
    } else {
        Err(ParamError::Inconsistent(format!(
            "the simulation at {freq_hz} Hz did not stay finite: these parameters are too \
             far from a real robot's for the integration step (try a smaller --max-step-s)"
        )))
    }
}

/// The mean towing force at `freq_hz` with the chassis tied to the soft dynamometer of
/// `Load::towing_dynamometer()` (unless `config.load` already is a dynamometer). Runs
/// one-second windows until two in a row agree within 0.1 % (or `max_tow_s`).
pub fn tow(config: &SimConfig, freq_hz: f64, options: &MeasureOptions) -> Result<Tow, ParamError> {
    check_frequency(freq_hz)?;
    let mut config = config.clone();
    config.hold_chassis = false;
    if !matches!(config.load, Load::Dynamometer { .. }) {
        config.load = Load::towing_dynamometer();
    }
    let load = config.load;
    let (steps, h) = cycle_steps(&config, freq_hz);
    let window_cycles = freq_hz.ceil().max(1.0) as usize;
    let settle_s = settle_time(&config, options);
    let mut sim = Simulator::new(config)?;
    sim.set_rotor_speed_hz(freq_hz);
    let mut previous: Option<f64> = None;
    let mut latest = 0.0;
    while sim.time_s() < options.max_tow_s {
        let mut pull = 0.0;
        let n = window_cycles * steps;
        for _ in 0..n {
            sim.advance(h);
            let y = sim.state();
            pull -= load.force(y.x, y.v);
        }
        latest = pull / n as f64;
        if sim.time_s() >= settle_s {
            if let Some(prev) = previous {
                if (latest - prev).abs() <= 1e-3 * latest.abs().max(0.01) {
                    latest = 0.5 * (latest + prev);
                    break;
                }
            }
            previous = Some(latest);
        }
    }
    stayed_finite(freq_hz, &[latest])?;
    Ok(Tow {
        freq_hz,
        towing_force_n: latest,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_figure_that_is_not_finite_is_an_error_not_a_result() {
        assert!(stayed_finite(12.0, &[1.0, -2.0, 0.0]).is_ok());
        for diverged in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let message = stayed_finite(12.0, &[1.0, diverged])
                .unwrap_err()
                .to_string();
            assert!(message.contains("did not stay finite"), "{message}");
            assert!(message.contains("--max-step-s"), "{message}");
        }
    }
}
