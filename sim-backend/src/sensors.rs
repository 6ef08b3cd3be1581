//! The motor board's sensors simulated: true values plus seeded Gaussian noise, then
//! quantised as [`robot_model::SensorConfig`] says.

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
