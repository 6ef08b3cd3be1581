//! The motor board's sensors: true values plus seeded Gaussian noise, then quantised.

use serde::{Deserialize, Serialize};

/// Noise (standard deviations) and resolutions of each sensor. A resolution of 0 means
/// unquantised; a noise of 0 means exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub seed: u64,
    pub rotor_angle_noise_rad: f64,
    /// An absolute encoder on the rotor: 2π / 4096 by default.
    pub rotor_angle_resolution_rad: f64,
    pub rotor_speed_noise_hz: f64,
    pub stroke_noise_m: f64,
    pub stroke_resolution_m: f64,
    pub chassis_accel_noise_m_s2: f64,
    pub chassis_accel_resolution_m_s2: f64,
    /// Wheel encoder counts per metre rolled.
    pub wheel_encoder_counts_per_m: f64,
    pub idler_velocity_noise_m_s: f64,
    pub motor_current_noise_a: f64,
    pub motor_current_resolution_a: f64,
}

impl Default for SensorConfig {
    /// Typical hobby-grade sensors: a 12-bit rotor encoder, a 10 µm stroke sensor, a
    /// ±16 g accelerometer and a 2000 count/m wheel encoder.
    fn default() -> Self {
        SensorConfig {
            seed: 0,
            rotor_angle_noise_rad: 0.0,
            rotor_angle_resolution_rad: std::f64::consts::TAU / 4096.0,
            rotor_speed_noise_hz: 0.02,
            stroke_noise_m: 2e-5,
            stroke_resolution_m: 1e-5,
            chassis_accel_noise_m_s2: 0.05,
            chassis_accel_resolution_m_s2: 16.0 * 9.81 / 32768.0,
            wheel_encoder_counts_per_m: 2000.0,
            idler_velocity_noise_m_s: 0.002,
            motor_current_noise_a: 0.01,
            motor_current_resolution_a: 0.001,
        }
    }
}

impl SensorConfig {
    /// Noise-free and unquantised (encoder counts stay integral).
    pub fn exact() -> Self {
        SensorConfig {
            seed: 0,
            rotor_angle_noise_rad: 0.0,
            rotor_angle_resolution_rad: 0.0,
            rotor_speed_noise_hz: 0.0,
            stroke_noise_m: 0.0,
            stroke_resolution_m: 0.0,
            chassis_accel_noise_m_s2: 0.0,
            chassis_accel_resolution_m_s2: 0.0,
            wheel_encoder_counts_per_m: 2000.0,
            idler_velocity_noise_m_s: 0.0,
            motor_current_noise_a: 0.0,
            motor_current_resolution_a: 0.0,
        }
    }
}

/// Deterministic noise source (xoshiro256++ seeded through SplitMix64), so that a seed
/// reproduces a run bit for bit on every platform.
#[derive(Debug, Clone)]
pub struct NoiseSource {
    s: [u64; 4],
    spare_normal: Option<f64>,
}

impl NoiseSource {
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        NoiseSource {
            s: [next(), next(), next(), next()],
            spare_normal: None,
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in (0, 1].
    fn next_unit(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal deviate (Box–Muller).
    pub fn next_normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let radius = (-2.0 * self.next_unit().ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * self.next_unit()).sin_cos();
        self.spare_normal = Some(radius * s);
        radius * c
    }

    /// `value` plus noise of standard deviation `sigma`, rounded to `resolution`.
    pub fn measure(&mut self, value: f64, sigma: f64, resolution: f64) -> f64 {
        let noisy = if sigma > 0.0 {
            value + sigma * self.next_normal()
        } else {
            value
        };
        quantise(noisy, resolution)
    }
}

/// Rounds to the nearest multiple of `resolution` (unchanged when it is 0).
pub fn quantise(value: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (value / resolution).round() * resolution
    } else {
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_noise_other_seed_other_noise() {
        let draw = |seed| {
            let mut n = NoiseSource::new(seed);
            (0..8).map(|_| n.next_normal()).collect::<Vec<_>>()
        };
        assert_eq!(draw(7), draw(7));
        assert_ne!(draw(7), draw(8));
    }

    #[test]
    fn normal_deviates_have_unit_variance() {
        let mut n = NoiseSource::new(1);
        let draws: Vec<f64> = (0..200_000).map(|_| n.next_normal()).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / draws.len() as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "variance {var}");
    }

    #[test]
    fn quantisation_rounds_to_the_resolution() {
        assert_eq!(quantise(0.123_456, 0.01), 0.12);
        assert_eq!(quantise(-0.126, 0.01), -0.13);
        assert_eq!(quantise(0.123_456, 0.0), 0.123_456);
    }
}
