//! Lock-in demodulation of the stroke against the rotor angle: amplitude and phase lag
//! of its fundamental, robust to the harmonics stick-slip adds.

use std::f64::consts::PI;

/// Two cascaded exponential averages of x·sin θ and x·cos θ.
#[derive(Debug, Clone)]
pub struct LockIn {
    time_constant_s: f64,
    stage1: (f64, f64),
    stage2: (f64, f64),
    elapsed_s: f64,
}

impl LockIn {
    /// `time_constant_s` per stage; the estimate settles in about five of them.
    pub fn new(time_constant_s: f64) -> Self {
        LockIn {
            time_constant_s,
            stage1: (0.0, 0.0),
            stage2: (0.0, 0.0),
            elapsed_s: 0.0,
        }
    }

    pub fn reset(&mut self) {
        *self = LockIn::new(self.time_constant_s);
    }

    pub fn update(&mut self, stroke_m: f64, rotor_angle_rad: f64, dt_s: f64) {
        let alpha = (dt_s / self.time_constant_s).min(1.0);
        let (s, c) = rotor_angle_rad.sin_cos();
        self.stage1.0 += alpha * (stroke_m * s - self.stage1.0);
        self.stage1.1 += alpha * (stroke_m * c - self.stage1.1);
        self.stage2.0 += alpha * (self.stage1.0 - self.stage2.0);
        self.stage2.1 += alpha * (self.stage1.1 - self.stage2.1);
        self.elapsed_s += dt_s;
    }

    /// Whether enough time has passed since the last reset for the estimate to hold.
    pub fn settled(&self) -> bool {
        self.elapsed_s > 5.0 * self.time_constant_s
    }

    /// Amplitude of the stroke's fundamental.
    pub fn amplitude_m(&self) -> f64 {
        2.0 * self.stage2.0.hypot(self.stage2.1)
    }

    /// Lag of the stroke behind sin θ, in (−π/2, 3π/2]: 0 far below resonance, π/2 at
    /// it, towards π above.
    pub fn phase_lag_rad(&self) -> f64 {
        let (i, q) = self.stage2;
        let lag = (-q).atan2(i);
        if lag < -PI / 2.0 {
            lag + 2.0 * PI
        } else {
            lag
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_amplitude_and_lag_of_a_noisy_sinusoid_with_harmonics() {
        let mut lockin = LockIn::new(0.05);
        let (omega, amplitude, lag) = (2.0 * PI * 12.0, 0.004, 1.2);
        let dt = 0.002;
        for i in 0..2000 {
            let theta = omega * i as f64 * dt;
            let stroke = amplitude * (theta - lag).sin() + 0.001 * (3.0 * theta).sin();
            lockin.update(stroke, theta % (2.0 * PI), dt);
        }
        assert!(lockin.settled());
        assert!((lockin.amplitude_m() - amplitude).abs() < 0.02 * amplitude);
        assert!((lockin.phase_lag_rad() - lag).abs() < 0.02);
    }
}
