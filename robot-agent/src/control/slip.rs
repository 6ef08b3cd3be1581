//! Back-slip: the wheel encoder counts only what the wheels roll, the idler sees where the
//! chassis really goes. Rolled minus travelled, over the last second, is the back-slip.

use std::collections::VecDeque;

const BUCKET_S: f64 = 0.1;
const WINDOW_BUCKETS: usize = 10;
/// Below this rolled distance per window the ratio uses it as the denominator, so that a
/// robot pushed back without rolling shows a large ratio rather than a division by zero.
const MIN_ROLLED_M: f64 = 0.02;
const SLIP_DEADBAND_M: f64 = 0.001;

#[derive(Debug, Clone, Default)]
struct Bucket {
    rolled_m: f64,
    travelled_m: f64,
    duration_s: f64,
}

#[derive(Debug, Clone)]
pub struct SlipMonitor {
    counts_per_m: f64,
    last_count: Option<i32>,
    last_velocity: Option<f64>,
    buckets: VecDeque<Bucket>,
    current: Bucket,
}

impl SlipMonitor {
    pub fn new(counts_per_m: f64) -> Self {
        SlipMonitor {
            counts_per_m,
            last_count: None,
            last_velocity: None,
            buckets: VecDeque::with_capacity(WINDOW_BUCKETS + 1),
            current: Bucket::default(),
        }
    }

    /// Feeds one sample; `direction` is +1 driving forward, −1 in reverse.
    pub fn update(
        &mut self,
        encoder_count: i32,
        idler_velocity_m_s: f64,
        dt_s: f64,
        direction: f64,
    ) {
        let rolled_counts = match self.last_count.replace(encoder_count) {
            Some(last) => f64::from(encoder_count.wrapping_sub(last)),
            None => 0.0,
        };
        self.current.rolled_m += direction * rolled_counts / self.counts_per_m;
        // Trapezoids: the chassis speed has kinks at every stick and release.
        let previous = self
            .last_velocity
            .replace(idler_velocity_m_s)
            .unwrap_or(idler_velocity_m_s);
        self.current.travelled_m += direction * 0.5 * (previous + idler_velocity_m_s) * dt_s;
        self.current.duration_s += dt_s;
        if self.current.duration_s >= BUCKET_S {
            self.buckets.push_back(std::mem::take(&mut self.current));
            if self.buckets.len() > WINDOW_BUCKETS {
                self.buckets.pop_front();
            }
        }
    }

    pub fn reset(&mut self) {
        self.buckets.clear();
        self.current = Bucket::default();
    }

    /// Backward slip per distance rolled over the last second, 0..1.
    pub fn ratio(&self) -> f64 {
        self.ratio_over(WINDOW_BUCKETS)
    }

    /// The same over the last 0.3 s: quicker to show that slip has stopped.
    pub fn recent_ratio(&self) -> f64 {
        self.ratio_over(3)
    }

    fn ratio_over(&self, buckets: usize) -> f64 {
        let recent = || self.buckets.iter().rev().take(buckets);
        let rolled: f64 = recent().map(|b| b.rolled_m).sum();
        let travelled: f64 = recent().map(|b| b.travelled_m).sum();
        let share = buckets as f64 / WINDOW_BUCKETS as f64;
        // Encoder quantisation and idler noise amount to well under a millimetre a second.
        let slipped = (rolled - travelled - share * SLIP_DEADBAND_M).max(0.0);
        (slipped / rolled.max(share * MIN_ROLLED_M)).min(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rolling_without_slip_is_zero_and_sliding_back_shows() {
        let mut m = SlipMonitor::new(1000.0);
        // 0.1 m/s rolling for 1.2 s: encoder and idler agree.
        for i in 0..600 {
            m.update((i as f64 * 0.2) as i32, 0.1, 0.002, 1.0);
        }
        assert!(m.ratio() < 0.02, "{}", m.ratio());
        // Now every second sample slides back as far as the wheels rolled.
        let mut count = 120;
        for i in 0..600 {
            if i % 2 == 0 {
                count += 1;
                m.update(count, 0.5, 0.002, 1.0);
            } else {
                m.update(count, -0.25, 0.002, 1.0);
            }
        }
        assert!((m.ratio() - 0.5).abs() < 0.05, "{}", m.ratio());
    }
}
