//! Identification of the effective resonance from the stroke's response at the
//! frequencies the drive visits.
//!
//! Each lock-in reading (ω, X, ψ) gives the inverse receptance
//! D = m·e·ω²·e^{iψ}/X = K − M·ω² + i·C·ω. Whether the chassis is held (K = k) or rolls
//! freely (K = k·M/μ with μ the frames' reduced mass), M is the inner frame's mass, so
//! √(K/M) is the resonance that matters now and ζ = C/(2√(K·M)).

use std::collections::VecDeque;

/// A resonance estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resonance {
    pub natural_freq_hz: f64,
    pub damping_ratio: f64,
    /// The apparent oscillating mass (changes when a payload is added to the inner frame).
    pub oscillating_mass_kg: f64,
}

#[derive(Debug, Clone, Copy)]
struct Point {
    t_s: f64,
    omega_sq: f64,
    real: f64,
    damping: f64,
}

/// Sliding-window least squares over recent readings.
#[derive(Debug, Clone)]
pub struct Identifier {
    unbalance_kg_m: f64,
    mass_kg: f64,
    window_s: f64,
    points: VecDeque<Point>,
}

impl Identifier {
    /// `prior_mass_kg` is used until the readings span enough frequencies to fit it.
    pub fn new(unbalance_kg_m: f64, prior_mass_kg: f64, window_s: f64) -> Self {
        Identifier {
            unbalance_kg_m,
            mass_kg: prior_mass_kg,
            window_s,
            points: VecDeque::new(),
        }
    }

    pub fn clear(&mut self) {
        self.points.clear();
    }

    /// Adds a reading; readings outside the window are forgotten.
    pub fn add(&mut self, t_s: f64, omega: f64, amplitude_m: f64, phase_lag_rad: f64) {
        if !(amplitude_m > 0.0 && omega > 0.0) {
            return;
        }
        let magnitude = self.unbalance_kg_m * omega * omega / amplitude_m;
        self.points.push_back(Point {
            t_s,
            omega_sq: omega * omega,
            real: magnitude * phase_lag_rad.cos(),
            damping: magnitude * phase_lag_rad.sin() / omega,
        });
        while self
            .points
            .front()
            .is_some_and(|p| p.t_s < t_s - self.window_s)
        {
            self.points.pop_front();
        }
    }

    /// The current estimate, if the readings describe a resonance at all.
    pub fn estimate(&mut self) -> Option<Resonance> {
        let n = self.points.len() as f64;
        if n < 3.0 {
            return None;
        }
        let mean_w2 = self.points.iter().map(|p| p.omega_sq).sum::<f64>() / n;
        let mean_re = self.points.iter().map(|p| p.real).sum::<f64>() / n;
        let var_w2 = self
            .points
            .iter()
            .map(|p| (p.omega_sq - mean_w2).powi(2))
            .sum::<f64>()
            / n;
        // Fit M only when the readings span at least ±3 % in ω²; else keep the last M.
        if var_w2.sqrt() > 0.03 * mean_w2 {
            let cov = self
                .points
                .iter()
                .map(|p| (p.omega_sq - mean_w2) * (p.real - mean_re))
                .sum::<f64>()
                / n;
            let fitted = -cov / var_w2;
            if fitted > 0.2 * self.mass_kg && fitted < 5.0 * self.mass_kg {
                // Smooth: a single noisy window should not swing the mass.
                self.mass_kg += 0.2 * (fitted - self.mass_kg);
            }
        }
        let stiffness = mean_re + self.mass_kg * mean_w2;
        let damping = self.points.iter().map(|p| p.damping).sum::<f64>() / n;
        if !(stiffness > 0.0 && damping.is_finite()) {
            return None;
        }
        Some(Resonance {
            natural_freq_hz: (stiffness / self.mass_kg).sqrt() / std::f64::consts::TAU,
            damping_ratio: (damping / (2.0 * (stiffness * self.mass_kg).sqrt())).max(0.0),
            oscillating_mass_kg: self.mass_kg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_an_sdof_resonance_from_readings_below_it() {
        let (m, e, mass, k, zeta) = (0.12, 0.0125, 1.6f64, 7195.0f64, 0.1);
        let c = 2.0 * zeta * (k * mass).sqrt();
        let mut id = Identifier::new(m * e, 1.0, 10.0);
        for i in 0..20 {
            let omega = std::f64::consts::TAU * (6.0 + 0.3 * i as f64);
            let re = k - mass * omega * omega;
            let im = c * omega;
            let amplitude = m * e * omega * omega / re.hypot(im);
            id.add(i as f64 * 0.1, omega, amplitude, im.atan2(re));
        }
        let mut est = id.estimate().unwrap();
        for _ in 0..40 {
            est = id.estimate().unwrap();
        }
        let fn_hz = (k / mass).sqrt() / std::f64::consts::TAU;
        assert!(
            (est.natural_freq_hz - fn_hz).abs() < 0.01 * fn_hz,
            "{est:?}"
        );
        assert!((est.damping_ratio - zeta).abs() < 0.01, "{est:?}");
        assert!((est.oscillating_mass_kg - mass).abs() < 0.02, "{est:?}");
    }
}
