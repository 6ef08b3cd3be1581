//! How late control ticks start, counted for every tick in fixed memory: a log-linear
//! histogram of microseconds (exact below 128 µs, then 64 buckets per doubling, so
//! within 1.6 %). A fleet of a thousand robots ticks 100,000 times a second; keeping
//! samples would grow without bound.

/// Exact buckets below this many microseconds.
const LINEAR: u64 = 128;
/// Buckets per doubling above [`LINEAR`].
const PER_DOUBLING: u64 = 64;
/// Enough buckets for any `u32` microseconds (71 minutes late).
const BUCKETS: usize = 128 + 25 * 64;

/// Tick counts by lateness.
#[derive(Debug, Clone)]
pub struct LatenessHistogram {
    counts: Vec<u64>,
    max_us: u64,
}

impl Default for LatenessHistogram {
    fn default() -> Self {
        LatenessHistogram {
            counts: vec![0; BUCKETS],
            max_us: 0,
        }
    }
}

fn bucket_of(us: u64) -> usize {
    if us < LINEAR {
        return us as usize;
    }
    let top_bit = 63 - u64::from(us.leading_zeros());
    let shift = top_bit - 6;
    let mantissa = us >> shift; // 64..=127
    let index = LINEAR + (shift - 1) * PER_DOUBLING + (mantissa - PER_DOUBLING);
    (index as usize).min(BUCKETS - 1)
}

/// The largest lateness that falls into `index`, in microseconds.
fn upper_bound_of(index: usize) -> u64 {
    let index = index as u64;
    if index < LINEAR {
        return index;
    }
    let k = index - LINEAR;
    let shift = k / PER_DOUBLING + 1;
    let mantissa = k % PER_DOUBLING + PER_DOUBLING;
    ((mantissa + 1) << shift) - 1
}

impl LatenessHistogram {
    pub fn record_us(&mut self, us: u64) {
        let us = us.min(u64::from(u32::MAX));
        self.counts[bucket_of(us)] += 1;
        self.max_us = self.max_us.max(us);
    }

    pub fn merge(&mut self, other: &LatenessHistogram) {
        for (mine, theirs) in self.counts.iter_mut().zip(&other.counts) {
            *mine += theirs;
        }
        self.max_us = self.max_us.max(other.max_us);
    }

    pub fn count(&self) -> u64 {
        self.counts.iter().sum()
    }

    pub fn max_us(&self) -> u64 {
        self.max_us
    }

    /// The lateness `q` (0..=1) of the ticks are at or under, in microseconds (the upper
    /// edge of its bucket, never above the largest seen); `None` before any tick.
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        let total = self.count();
        if total == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (index, count) in self.counts.iter().enumerate() {
            seen += count;
            if seen >= rank {
                return Some(upper_bound_of(index).min(self.max_us));
            }
        }
        Some(self.max_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_bound_their_values() {
        let mut previous = 0;
        for us in [
            0u64,
            1,
            127,
            128,
            129,
            255,
            256,
            1000,
            65_535,
            1 << 20,
            u32::MAX as u64,
        ] {
            let index = bucket_of(us);
            assert!(index >= previous, "{us} went backwards");
            previous = index;
            assert!(upper_bound_of(index) >= us, "{us} above its bucket");
            if index > 0 {
                assert!(upper_bound_of(index - 1) < us, "{us} belongs lower");
            }
        }
        for index in 1..BUCKETS {
            assert_eq!(bucket_of(upper_bound_of(index - 1) + 1), index);
        }
    }

    #[test]
    fn quantiles_within_the_bucket_precision() {
        let mut histogram = LatenessHistogram::default();
        for us in 1..=10_000u64 {
            histogram.record_us(us);
        }
        assert_eq!(histogram.count(), 10_000);
        for (q, exact) in [(0.5, 5_000.0), (0.99, 9_900.0), (1.0, 10_000.0)] {
            let got = histogram.quantile_us(q).unwrap() as f64;
            assert!(
                (got - exact).abs() / exact < 0.016,
                "q{q}: {got}, not {exact}"
            );
        }
        assert_eq!(histogram.quantile_us(0.0), Some(1));
        assert_eq!(LatenessHistogram::default().quantile_us(0.5), None);
    }

    #[test]
    fn merging_adds_counts_and_keeps_the_largest() {
        let (mut a, mut b) = (LatenessHistogram::default(), LatenessHistogram::default());
        a.record_us(10);
        b.record_us(3_000);
        b.record_us(20);
        a.merge(&b);
        assert_eq!(a.count(), 3);
        assert_eq!(a.max_us(), 3_000);
        assert_eq!(a.quantile_us(0.5), Some(20));
    }
}
