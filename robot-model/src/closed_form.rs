//! Section II of the paper with its slips mended: the excitation is F0 = m·e·ω² (eqs. 10,
//! 14, 16 and 17 drop `e`), and the phase (eq. 4) is taken with atan2 so that it runs
//! continuously from 0 through π/2 at resonance to π above it.

use crate::params::RobotParams;

/// F0 = m·e·ω².
pub fn excitation_amplitude_n(robot: &RobotParams, omega: f64) -> f64 {
    robot.unbalance_kg_m() * omega * omega
}

/// Eq. (3): X_r = m·e·ω² / √((k − M·ω²)² + (c·ω)²), chassis held.
pub fn relative_amplitude_m(robot: &RobotParams, omega: f64) -> f64 {
    let k = robot.spring_stiffness_n_m;
    let c = robot.damping_n_s_m();
    let m = robot.oscillating_mass_kg;
    excitation_amplitude_n(robot, omega)
        / ((k - m * omega * omega).powi(2) + (c * omega).powi(2)).sqrt()
}

/// Eq. (4) in atan2 form: ψ = atan2(c·ω, k − M·ω²) ∈ [0, π], the stroke's lag behind the
/// excitation.
pub fn phase_lag_rad(robot: &RobotParams, omega: f64) -> f64 {
    let k = robot.spring_stiffness_n_m;
    let m = robot.oscillating_mass_kg;
    (robot.damping_n_s_m() * omega).atan2(k - m * omega * omega)
}

/// Eq. (6): F_T = X_r·√(k² + (c·ω)²), the amplitude pushed into a held chassis.
pub fn transmitted_force_n(robot: &RobotParams, omega: f64) -> f64 {
    let k = robot.spring_stiffness_n_m;
    let c = robot.damping_n_s_m();
    relative_amplitude_m(robot, omega) * (k * k + (c * omega).powi(2)).sqrt()
}

/// Eq. (8): TR = F_T / F0 at frequency ratio r = ω/ω_n.
pub fn transmissibility(damping_ratio: f64, freq_ratio: f64) -> f64 {
    let two_zeta_r = 2.0 * damping_ratio * freq_ratio;
    ((1.0 + two_zeta_r.powi(2)) / ((1.0 - freq_ratio.powi(2)).powi(2) + two_zeta_r.powi(2))).sqrt()
}

/// Eq. (7): ζ = δ / √(4π² + δ²) from the logarithmic decrement δ.
pub fn damping_ratio_from_log_decrement(log_decrement: f64) -> f64 {
    log_decrement / (4.0 * std::f64::consts::PI.powi(2) + log_decrement.powi(2)).sqrt()
}

/// The frequency ratio r < 1 at which the held-chassis stroke lags the excitation by
/// `phase_rad` (inverse of eq. 4): tan ψ = 2ζr / (1 − r²).
pub fn freq_ratio_for_phase(damping_ratio: f64, phase_rad: f64) -> f64 {
    let t = phase_rad.tan();
    if t.abs() < 1e-12 {
        return 0.0;
    }
    // r² + (2ζ/t)·r − 1 = 0, positive root.
    let b = 2.0 * damping_ratio / t;
    (-b + (b * b + 4.0).sqrt()) / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq6_equals_eq8_times_f0() {
        let robot = RobotParams::default();
        for r in [0.3, 0.9, 1.0, 1.4] {
            let omega = r * robot.natural_freq_rad_s();
            let via_tr =
                transmissibility(robot.damping_ratio, r) * excitation_amplitude_n(&robot, omega);
            let direct = transmitted_force_n(&robot, omega);
            assert!((via_tr - direct).abs() < 1e-9 * direct, "r={r}");
        }
    }

    #[test]
    fn phase_is_continuous_through_resonance() {
        let robot = RobotParams::default();
        let wn = robot.natural_freq_rad_s();
        assert!((phase_lag_rad(&robot, wn) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Above resonance the plain arctan of eq. (4) would turn negative.
        let above = phase_lag_rad(&robot, 1.5 * wn);
        assert!(above > std::f64::consts::FRAC_PI_2 && above < std::f64::consts::PI);
    }

    #[test]
    fn resonance_magnification_is_beta() {
        // Eq. (10) mended: at r = 1, F_T = m·e·ω²·√(1 + 4ζ²)/(2ζ).
        let robot = RobotParams::default();
        let wn = robot.natural_freq_rad_s();
        let z = robot.damping_ratio;
        let beta = (1.0 + 4.0 * z * z).sqrt() / (2.0 * z);
        let expected = robot.unbalance_kg_m() * wn * wn * beta;
        assert!((transmitted_force_n(&robot, wn) - expected).abs() < 1e-9 * expected);
    }

    #[test]
    fn phase_inversion_round_trips() {
        for zeta in [0.05f64, 0.1, 0.3] {
            for r in [0.5, 0.8, 0.95] {
                let psi = (2.0 * zeta * r).atan2(1.0 - r * r);
                assert!((freq_ratio_for_phase(zeta, psi) - r).abs() < 1e-12);
            }
        }
    }
}
