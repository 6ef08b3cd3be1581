//! Back-slip: how far the chassis slides back per distance it goes forward, from the
//! idler alone, resolved by the rotor's angle.
//!
//! Under stick-slip the chassis moves in one jerk forward per revolution and, past the
//! ground's limit, slides back at another angle of the same revolution. So the idler's
//! travel is summed into bins of rotor angle over a window: a bin that went backward
//! on balance is back-slip, one that went forward is progress. Noise averages out in a
//! bin (2 mm/s per sample is 0.02 mm in a second's bin), where the old measure, wheel
//! encoder minus idler, had the encoder's 0.5 mm count as its floor: at the 2–3 cm/s of
//! a loaded robot that is 2 % of a second's travel, the size of the limit (a true 1.4 %
//! read as 0.0 %, 5.7 % as 0.9 %).
//!
//! A window is a whole number of buckets, not of revolutions: 0.1 s at 14.5 Hz holds
//! 1.45 of them, so some angles are in it twice and others once. Each bin's travel is
//! therefore taken per sample it holds (as if every angle had been seen equally often):
//! summed as it came, the slide of one revolution against the progress of two read half
//! the back-slip, and that of two against one twice it, the short window's reading
//! swinging ±0.8 % around a true 2 % (docs/controller.md).

use std::collections::VecDeque;
use std::f64::consts::TAU;

/// Rotor-angle bins: a slide lasts about a twentieth of a revolution.
const BINS: usize = 24;
const BUCKET_S: f64 = 0.1;
const WINDOW_BUCKETS: usize = 10;
/// Below this forward distance per window the ratio uses it as the denominator, so that a
/// robot pushed back without going forward shows a large ratio rather than a division
/// by zero.
const MIN_FORWARD_M: f64 = 0.02;
/// A bin's backward balance counts, in full, only beyond this many standard deviations
/// of its noise: noise alone would otherwise read as back-slip in every bin where the
/// chassis stands. In full, because subtracting the noise from every bin that counts
/// (a dead band) read a true slip about a tenth low, and the guard then let it pass the
/// limit by as much.
const NOISE_THRESHOLD_SIGMAS: f64 = 2.0;

#[derive(Debug, Clone, Default)]
struct Bucket {
    /// Travel in the driving direction, per bin of rotor angle.
    travel_m: [f64; BINS],
    samples: [u32; BINS],
    duration_s: f64,
}

impl Bucket {
    /// The speed in the driving direction, each bin taken per sample it holds (as the
    /// ratio is): a bucket holding a fraction of a revolution more reads the same. Only
    /// the bins it swept share its samples: under 10 revolutions a second a bucket
    /// sweeps less than one. Of a completed bucket only, which lasted `BUCKET_S` or more.
    fn speed_m_s(&self) -> f64 {
        let held: u32 = self.samples.iter().sum();
        let swept = self.samples.iter().filter(|samples| **samples > 0).count();
        let samples_per_bin = f64::from(held) / swept.max(1) as f64;
        let travel: f64 = self
            .travel_m
            .iter()
            .zip(self.samples)
            .filter(|(_, samples)| *samples > 0)
            .map(|(travel, samples)| travel * samples_per_bin / f64::from(samples))
            .sum();
        travel / self.duration_s
    }
}

/// One completed bucket (0.1 s): its speed and its back-slip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketReading {
    pub speed_m_s: f64,
    pub ratio: f64,
}

#[derive(Debug, Clone)]
pub struct SlipMonitor {
    /// The idler's noise per sample (m/s).
    idler_noise_m_s: f64,
    last_velocity: Option<f64>,
    last_dt_s: f64,
    buckets: VecDeque<Bucket>,
    current: Bucket,
    /// `(second, recent)` as of the last completed bucket: they change only then, and
    /// a fleet asks for them every tick of every robot.
    ratios: (f64, f64),
}

impl SlipMonitor {
    pub fn new(idler_noise_m_s: f64) -> Self {
        SlipMonitor {
            idler_noise_m_s,
            last_velocity: None,
            last_dt_s: 0.0,
            buckets: VecDeque::with_capacity(WINDOW_BUCKETS + 1),
            current: Bucket::default(),
            ratios: (0.0, 0.0),
        }
    }

    /// Feeds one sample; `direction` is +1 driving forward, −1 in reverse. What the
    /// bucket saw, when this sample completed one.
    pub fn update(
        &mut self,
        rotor_angle_rad: f64,
        idler_velocity_m_s: f64,
        dt_s: f64,
        direction: f64,
    ) -> Option<BucketReading> {
        // Trapezoids: the chassis speed has kinks at every stick and release.
        let previous = self
            .last_velocity
            .replace(idler_velocity_m_s)
            .unwrap_or(idler_velocity_m_s);
        let bin = ((rotor_angle_rad.rem_euclid(TAU) / TAU) * BINS as f64) as usize % BINS;
        self.current.travel_m[bin] += direction * 0.5 * (previous + idler_velocity_m_s) * dt_s;
        self.current.samples[bin] += 1;
        self.current.duration_s += dt_s;
        self.last_dt_s = dt_s;
        if self.current.duration_s >= BUCKET_S {
            self.buckets.push_back(std::mem::take(&mut self.current));
            if self.buckets.len() > WINDOW_BUCKETS {
                self.buckets.pop_front();
            }
            self.ratios = (self.ratio_over(WINDOW_BUCKETS), self.ratio_over(1));
            return self.buckets.back().map(|bucket| BucketReading {
                speed_m_s: bucket.speed_m_s(),
                ratio: self.ratios.1,
            });
        }
        None
    }

    pub fn reset(&mut self) {
        self.buckets.clear();
        self.current = Bucket::default();
        self.ratios = (0.0, 0.0);
    }

    /// Backward slide per distance forward over the last second, 0..1.
    pub fn ratio(&self) -> f64 {
        self.ratios.0
    }

    /// The same over the last 0.1 s (a revolution or two): quick to show a slip begin
    /// and end.
    pub fn recent_ratio(&self) -> f64 {
        self.ratios.1
    }

    fn ratio_over(&self, buckets: usize) -> f64 {
        let mut travel = [0.0; BINS];
        let mut samples = [0u32; BINS];
        for bucket in self.buckets.iter().rev().take(buckets) {
            for bin in 0..BINS {
                travel[bin] += bucket.travel_m[bin];
                samples[bin] += bucket.samples[bin];
            }
        }
        // Each bin weighs as if it held its share of the window's samples.
        let samples_per_bin = f64::from(samples.iter().sum::<u32>()) / BINS as f64;
        let (mut forward, mut backward) = (0.0, 0.0);
        for (travel, samples) in travel.iter().zip(samples) {
            if samples == 0 {
                continue;
            }
            let weight = samples_per_bin / f64::from(samples);
            let noise = self.idler_noise_m_s * self.last_dt_s * f64::from(samples).sqrt();
            if *travel > 0.0 {
                forward += weight * travel;
            } else if -travel > NOISE_THRESHOLD_SIGMAS * noise {
                backward += weight * -travel;
            }
        }
        let share = buckets as f64 / WINDOW_BUCKETS as f64;
        (backward / forward.max(share * MIN_FORWARD_M)).min(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chassis at `turns` revolutions of the rotor: forward at `forward` m/s over the
    /// first half of each, then standing, backward at `back` m/s over `slide` of it
    /// from 0.6, standing again.
    fn stick_slip_velocity(turns: f64, forward: f64, back: f64, slide: f64) -> f64 {
        match turns.fract() {
            f if f < 0.5 => forward,
            f if (0.6..0.6 + slide).contains(&f) => -back,
            _ => 0.0,
        }
    }

    /// `seconds` of that at 10 revolutions a second, sliding over a twentieth, sampled
    /// every 2 ms.
    fn drive(m: &mut SlipMonitor, seconds: f64, forward: f64, back: f64) {
        let dt = 0.002;
        for i in 0..(seconds / dt) as usize {
            let turns = i as f64 * dt * 10.0;
            let angle = TAU * turns.fract();
            m.update(
                angle,
                stick_slip_velocity(turns, forward, back, 0.05),
                dt,
                1.0,
            );
        }
    }

    /// Gaussian enough (a sum of twelve uniforms), deterministic.
    fn standard_noise(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            (0..12)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                    (state >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        }
    }

    #[test]
    fn a_window_holding_a_fraction_of_a_revolution_more_reads_the_same_slip() {
        // At 14.5 revolutions a second the 0.1 s window holds 1.45 of them: the slide
        // of one against the progress of two, or the other way round. 10 % back-slip,
        // sliding over a fifth of a revolution (seven samples).
        let mut m = SlipMonitor::new(0.0);
        let dt = 0.002;
        let mut readings = Vec::new();
        let mut speeds = Vec::new();
        let mut completed = 0.0;
        for i in 0..1500 {
            let turns = i as f64 * dt * 14.5;
            let bucket = m.update(
                TAU * turns.fract(),
                stick_slip_velocity(turns, 0.1, 0.025, 0.2),
                dt,
                1.0,
            );
            speeds.extend(bucket.map(|b| b.speed_m_s));
            if m.recent_ratio() != completed && i > 600 {
                completed = m.recent_ratio();
                readings.push(completed);
            }
        }
        assert!(readings.len() >= 15, "{readings:?}");
        let (low, high) = readings
            .iter()
            .fold((1.0f64, 0.0f64), |(l, h), r| (l.min(*r), h.max(*r)));
        assert!(
            low > 0.085 && high < 0.115,
            "0.1 s windows read {:.1}–{:.1} %",
            100.0 * low,
            100.0 * high
        );
        assert!((m.ratio() - 0.1).abs() < 0.01, "{}", m.ratio());
        // And each bucket's speed reads the mean: forward at 0.1 m/s half the time,
        // back at 0.025 a fifth of it, 0.045 m/s.
        assert_eq!(speeds.len(), 30);
        for speed in &speeds[1..] {
            assert!((speed - 0.045).abs() < 0.002, "{speeds:?}");
        }
    }

    #[test]
    fn a_bucket_the_rotor_swept_only_part_of_reads_its_speed() {
        // At 3 revolutions a second a bucket sweeps 0.3 of one: most bins stay empty.
        let mut m = SlipMonitor::new(0.0);
        let dt = 0.002;
        let mut speeds = Vec::new();
        for i in 0..200 {
            let angle = TAU * (i as f64 * dt * 3.0).fract();
            speeds.extend(m.update(angle, 0.03, dt, 1.0).map(|b| b.speed_m_s));
        }
        assert_eq!(speeds.len(), 4);
        for speed in &speeds {
            assert!((speed - 0.03).abs() < 0.001, "{speeds:?}");
        }
    }

    #[test]
    fn noise_adds_no_bias_to_a_slip_it_does_not_hide() {
        // 2 % back-slip at 4 cm/s, sliding over a fifth of a revolution. With the
        // idler's 2 mm/s of noise a second's slide bins hold a few times their noise,
        // and over 16 draws they read, on average, what they read without it.
        let dt = 0.002;
        let reading = |noise_m_s: f64, seed: u64| {
            let mut m = SlipMonitor::new(noise_m_s);
            let mut noise = standard_noise(seed);
            for i in 0..600 {
                let turns = i as f64 * dt * 10.0;
                let v = stick_slip_velocity(turns, 0.04, 0.002, 0.2) + noise_m_s * noise();
                m.update(TAU * turns.fract(), v, dt, 1.0);
            }
            m.ratio()
        };
        let clean = reading(0.0, 0);
        assert!((clean - 0.02).abs() < 0.001, "{clean}");
        let noisy = (0..16).map(|seed| reading(0.002, seed)).sum::<f64>() / 16.0;
        assert!(
            (noisy - clean).abs() < 0.002,
            "{:.2} % with noise, {:.2} % without",
            100.0 * noisy,
            100.0 * clean
        );
    }

    #[test]
    fn going_forward_without_slip_is_zero_and_sliding_back_shows() {
        let mut m = SlipMonitor::new(0.0);
        drive(&mut m, 1.2, 0.1, 0.0);
        assert!(m.ratio() < 1e-9, "{}", m.ratio());
        // Back as fast for a tenth as long as forward: 10 % back-slip.
        drive(&mut m, 1.2, 0.1, 0.1);
        assert!((m.ratio() - 0.1).abs() < 0.01, "{}", m.ratio());
        // A tenth as fast again: 1 %, which the encoder's counts could not resolve
        // (to within the 2 ms samples' share of the slide's edges).
        drive(&mut m, 1.2, 0.1, 0.01);
        assert!((m.ratio() - 0.01).abs() < 0.003, "{}", m.ratio());
        assert!(
            (m.recent_ratio() - 0.01).abs() < 0.003,
            "{}",
            m.recent_ratio()
        );
    }

    #[test]
    fn noise_while_the_chassis_stands_is_not_slip_and_in_reverse_back_is_forward() {
        let mut m = SlipMonitor::new(0.002);
        let mut noise = standard_noise(1);
        // Forward over half of each revolution, standing over the other half.
        for i in 0..600 {
            let turns = (i as f64 * 0.02).fract();
            let v = if turns < 0.5 { 0.04 } else { 0.0 };
            m.update(TAU * turns, v + 0.002 * noise(), 0.002, 1.0);
        }
        assert!(m.ratio() < 0.002, "{}", m.ratio());
        // Reversing, the chassis going backward is progress.
        let mut m = SlipMonitor::new(0.0);
        for i in 0..600 {
            let angle = TAU * (i as f64 * 0.02).fract();
            m.update(angle, -0.05, 0.002, -1.0);
        }
        assert!(m.ratio() < 1e-9, "{}", m.ratio());
    }
}
