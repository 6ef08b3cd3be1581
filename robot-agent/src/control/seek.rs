//! Extremum seeking at full speed: the phase target that drives fastest on this ground,
//! under this load, found by trying.
//!
//! The fixed full-speed phase (a little under π/2) is within a few per cent of the best
//! constant frequency on a free run, but under a load the speed curve changes shape and
//! its top moves (configuration B towing 40 % of its stall force on tarmac: best at
//! 13.25–14 Hz, the fixed phase holds 13 Hz, 7 % slower). So at speed 1.0 the
//! controller perturbs and observes: it moves the phase target by a step, waits for the
//! drive to settle, measures the chassis speed (idler) over whole rotor revolutions,
//! and keeps going the same way while the speed improves, turns back when it gets worse.
//!
//! - Whole revolutions, because under stick-slip the chassis moves in one jerk per
//!   revolution: a window of a fractional number of them reads ±6 % from the same
//!   drive, a window of whole ones reads the same speed twice.
//! - Steps that keep paying grow (0.2, 0.4, 0.6 Hz): after a step of load or mass the top
//!   can be a hertz away, and single steps of 0.2 Hz take some four seconds to get there.
//! - The energy rule: a step that changes the speed by less than [`SAME_SPEED`] counts
//!   as "the same speed", and then the cheaper of the two points wins (a step that drew
//!   more power is undone, one that drew less is kept going).
//! - It steps in hertz (converted into the phase target by the loop's slope, and fed
//!   forward into the drive so it moves at once instead of through the slow phase loop),
//!   within [`MAX_OFFSET_RAD`] of the fixed phase either way: the phase keeps it on the
//!   near side of resonance whatever it measures.
//! - The back-slip ceiling stays the constraint: while it holds the drive down the
//!   seeker waits (a step up there would only be cut).

/// A change of speed smaller than this is "the same speed": less power wins.
pub const SAME_SPEED: f64 = 0.01;
/// One step of the drive frequency.
const STEP_HZ: f64 = 0.2;
/// After a step: time for the drive and the stroke to settle before measuring.
const SETTLE_S: f64 = 0.25;
/// A measurement spans whole revolutions covering at least this long.
const MEASURE_S: f64 = 0.4;
/// How far the seeker may move the phase target from the fixed one.
const MAX_OFFSET_RAD: f64 = 0.5;
/// A window whose drive moved by more than a step measured the phase loop on its way
/// somewhere (the resonance moved: 0.6 kg added under a heavy load takes the drive down
/// a hertz in half a second), not the last step: it is void. Half a step voided the
/// windows of the phase loop's own settling after spin-up and cost two points there.
const STILL_HZ: f64 = STEP_HZ;
/// Steps in one direction that keep paying grow, one step at a time, up to this many
/// (a load or mass step can move the top a hertz from where the phase loop leaves the
/// drive, five single steps away).
const MAX_STRIDE: f64 = 3.0;
/// A step pays, and the next grows, when it gained at least this much. Twice the "same
/// speed": a free robot still gathering speed after spin-up gains a per cent a window
/// whatever the step, and growing on that took it past resonance (18.5 Hz, 1.9 rad).
const GROW_GAIN: f64 = 2.0 * SAME_SPEED;

/// What one measurement window saw.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reading {
    speed_m_s: f64,
    power_w: f64,
}

/// A window being measured: where it began (at a revolution's start).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Window {
    t_s: f64,
    travelled_m: f64,
    energy_j: f64,
    /// The lowest and highest drive frequency seen since it began.
    low_hz: f64,
    high_hz: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Seeker {
    /// Phase target offset, rad.
    offset_rad: f64,
    /// +1 seeking upwards in frequency, −1 downwards.
    heading: f64,
    /// The next step, in steps: grows while the speed keeps improving.
    stride: f64,
    /// The last finished window; `None` after a reset or a disturbance.
    previous: Option<Reading>,
    /// Measuring starts at the first revolution after this.
    settle_until_s: f64,
    window: Option<Window>,
    last_angle_rad: Option<f64>,
    /// Travelled in the driven direction, and electrical energy, since the reset.
    travelled_m: f64,
    energy_j: f64,
    /// A step decided and not yet taken, Hz.
    pending_hz: f64,
    /// Steps taken, not yet fed forward into the drive (which ramps), Hz.
    feed_hz: f64,
    /// Whether the seeker runs (full speed, phase loop settled).
    engaged: bool,
}

impl Default for Seeker {
    fn default() -> Self {
        Seeker {
            offset_rad: 0.0,
            heading: 1.0,
            stride: 1.0,
            previous: None,
            settle_until_s: 0.0,
            window: None,
            last_angle_rad: None,
            travelled_m: 0.0,
            energy_j: 0.0,
            pending_hz: 0.0,
            feed_hz: 0.0,
            engaged: false,
        }
    }
}

impl Seeker {
    /// The phase target's offset from the fixed full-speed phase.
    pub fn offset_rad(&self) -> f64 {
        self.offset_rad
    }

    #[cfg(test)]
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// Starts seeking from the fixed phase (full speed reached, the loop settled).
    pub fn engage(&mut self, now_s: f64) {
        if !self.engaged {
            *self = Seeker {
                engaged: true,
                settle_until_s: now_s + SETTLE_S,
                ..Seeker::default()
            };
        }
    }

    /// Stops seeking and forgets what it found (not at full speed, a stop, a reversal).
    pub fn disengage(&mut self) {
        if self.engaged {
            *self = Seeker::default();
        }
    }

    /// Something the seeker did not do changed the drive (the back-slip ceiling, the
    /// motor's limit): the window under way measures that, not the last step.
    pub fn disturbed(&mut self, now_s: f64) {
        self.previous = None;
        self.window = None;
        self.settle_until_s = self.settle_until_s.max(now_s + SETTLE_S);
    }

    /// One sensor sample: time, rotor angle, the step travelled in the driven
    /// direction, the electrical power, and the drive frequency commanded meanwhile.
    pub fn sample(
        &mut self,
        t_s: f64,
        angle_rad: f64,
        travelled_m: f64,
        power_w: f64,
        dt: f64,
        drive_hz: f64,
    ) {
        if !self.engaged {
            return;
        }
        if let Some(window) = &mut self.window {
            window.low_hz = window.low_hz.min(drive_hz);
            window.high_hz = window.high_hz.max(drive_hz);
        }
        self.travelled_m += travelled_m;
        self.energy_j += power_w * dt;
        let wrapped = self
            .last_angle_rad
            .replace(angle_rad)
            .is_some_and(|last| angle_rad < last - std::f64::consts::PI);
        if !wrapped || t_s < self.settle_until_s {
            return;
        }
        let here = Window {
            t_s,
            travelled_m: self.travelled_m,
            energy_j: self.energy_j,
            low_hz: drive_hz,
            high_hz: drive_hz,
        };
        let Some(start) = self.window else {
            self.window = Some(here);
            return;
        };
        let span = t_s - start.t_s;
        if span < MEASURE_S {
            return;
        }
        self.window = None;
        if start.high_hz - start.low_hz > STILL_HZ {
            // The phase loop moved the drive (the resonance moved, the ground changed):
            // this window compares with nothing, and the next starts the comparison.
            self.previous = None;
            return;
        }
        let reading = Reading {
            speed_m_s: (here.travelled_m - start.travelled_m) / span,
            power_w: (here.energy_j - start.energy_j) / span,
        };
        self.decide(reading);
        self.settle_until_s = t_s + SETTLE_S;
    }

    /// Perturb and observe, with the energy rule for "the same speed".
    fn decide(&mut self, now: Reading) {
        if let Some(before) = self.previous {
            let scale = before.speed_m_s.abs().max(1e-4);
            let gain = (now.speed_m_s - before.speed_m_s) / scale;
            let worse = if gain.abs() < SAME_SPEED {
                now.power_w > before.power_w
            } else {
                gain < 0.0
            };
            if worse {
                self.heading = -self.heading;
            }
            self.stride = if !worse && gain >= GROW_GAIN {
                (self.stride + 1.0).min(MAX_STRIDE)
            } else {
                1.0
            };
        } else {
            self.stride = 1.0;
        }
        self.previous = Some(now);
        self.pending_hz = self.heading * STEP_HZ * self.stride;
    }

    /// The step to take now, in hertz, with the loop's phase slope (rad/Hz) to turn it
    /// into the phase target; 0 when none is due. A step past the offset's bounds turns
    /// the heading round instead.
    pub fn take_step(&mut self, slope_rad_per_hz: f64) -> f64 {
        let step = std::mem::take(&mut self.pending_hz);
        if step == 0.0 {
            return 0.0;
        }
        let offset = self.offset_rad + step * slope_rad_per_hz;
        if offset.abs() > MAX_OFFSET_RAD {
            self.heading = -offset.signum();
            self.previous = None;
            return 0.0;
        }
        self.offset_rad = offset;
        self.feed_hz += step;
        step
    }

    /// The drive's change this tick: the phase loop's `step` plus as much of the
    /// seeker's steps as the `ramp` (Hz per tick) leaves room for.
    pub fn feed_forward(&mut self, step: f64, ramp: f64) -> f64 {
        let total = (step + self.feed_hz).clamp(-ramp, ramp);
        // Between `step` and `step + feed_hz`: what of the feed fits.
        self.feed_hz -= total - step;
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loop's phase slope in these tests, rad/Hz: the bounds are 2.5 Hz either way.
    const SLOPE: f64 = 0.2;

    /// Drives the seeker over a speed curve (speed and power as functions of the drive
    /// frequency), revolution by revolution; returns it and the drive frequency from
    /// `from_s` on: where it ended and the lowest and highest it visited.
    fn seek(
        curve: impl Fn(f64) -> (f64, f64),
        start_hz: f64,
        seconds: f64,
        from_s: f64,
    ) -> (Seeker, f64, (f64, f64)) {
        let mut seeker = Seeker::default();
        seeker.engage(0.0);
        let (mut t, mut f, dt) = (0.0, start_hz, 0.001);
        let mut angle: f64 = 0.0;
        let mut visited = (f64::INFINITY, f64::NEG_INFINITY);
        while t < seconds {
            t += dt;
            angle = (angle + std::f64::consts::TAU * f * dt) % std::f64::consts::TAU;
            let (speed, power) = curve(f);
            seeker.sample(t, angle, speed * dt, power, dt, f);
            f += seeker.take_step(SLOPE);
            if t >= from_s {
                visited = (visited.0.min(f), visited.1.max(f));
            }
        }
        (seeker, f, visited)
    }

    #[test]
    fn it_climbs_to_the_top_of_the_curve_and_stays_there() {
        // Peak at 14 Hz, 10 % per hertz² around it; the same power everywhere, so on the
        // top (steps within 1 % of each other) it walks until a step loses 1 %.
        let curve = |f: f64| (0.1 * (1.0 - 0.1 * (f - 14.0).powi(2)), 1.0);
        let (seeker, _, (low, high)) = seek(curve, 12.6, 12.0, 5.0);
        let near = MAX_STRIDE * STEP_HZ + 1e-9;
        assert!(
            14.0 - low <= near && high - 14.0 <= near,
            "from 5 s on between {low} and {high} Hz"
        );
        assert!(seeker.offset_rad() > 0.0);
    }

    #[test]
    fn steps_that_keep_paying_grow_so_a_far_top_is_reached_sooner() {
        // The top 2.4 Hz above the start (a step of load or mass moved it): a step of
        // 0.2 Hz a window would need some nine seconds; growing steps need under five.
        let curve = |f: f64| (0.1 * (1.0 - 0.04 * (f - 14.0).powi(2)), 1.0);
        let (_, f, _) = seek(curve, 11.6, 5.0, 5.0);
        assert!(
            (f - 14.0).abs() <= MAX_STRIDE * STEP_HZ + 1e-9,
            "at {f} Hz after 5 s"
        );
    }

    #[test]
    fn of_two_frequencies_with_the_same_speed_it_takes_the_cheaper() {
        // Flat from 13 Hz up, power rising with frequency: it settles at the flat's foot,
        // not anywhere along it.
        let curve = |f: f64| (0.1 * (1.0 - 0.1 * (13.0 - f).max(0.0)), 0.2 * f);
        let (_, f, _) = seek(curve, 14.6, 12.0, 12.0);
        assert!((f - 13.0).abs() <= 2.0 * STEP_HZ + 1e-9, "ended at {f} Hz");
    }

    #[test]
    fn a_window_in_which_the_phase_loop_moved_the_drive_compares_with_nothing() {
        // The speed follows the drive; during the first window the phase loop takes the
        // drive down 0.6 Hz (the resonance moved): that window is no baseline, and the
        // seeker takes no step on it.
        let mut seeker = Seeker::default();
        seeker.engage(0.0);
        let (dt, f0) = (0.001, 10.0);
        let mut angle: f64 = 0.0;
        let mut t: f64 = 0.0;
        let mut decided_at = None;
        while t < 2.0 {
            t += dt;
            let f = if t < 1.0 {
                f0 - 0.6 * t.min(0.8) / 0.8
            } else {
                f0 - 0.6
            };
            angle = (angle + std::f64::consts::TAU * f * dt) % std::f64::consts::TAU;
            seeker.sample(t, angle, 0.01 * f * dt, 1.0, dt, f);
            if decided_at.is_none() && seeker.take_step(SLOPE) != 0.0 {
                decided_at = Some(t);
            }
        }
        // Settling 0.25 s, a void window to ~0.7 s, a still one of ≥ 0.4 s after it.
        let decided_at = decided_at.expect("a still window is a baseline");
        assert!(
            decided_at > 1.0,
            "stepped at {decided_at} s on a moving window"
        );
    }

    #[test]
    fn it_stays_within_its_bounds_and_a_disturbance_voids_the_window() {
        // Speed that rises for ever: the offset stops at its bound.
        let (seeker, _, _) = seek(|f| (0.01 * f, 1.0), 10.0, 20.0, 20.0);
        assert!(seeker.offset_rad() <= MAX_OFFSET_RAD + 1e-9);
        assert!(seeker.offset_rad() > MAX_OFFSET_RAD - 2.0 * SLOPE * STEP_HZ);
        let mut seeker = Seeker::default();
        seeker.engage(0.0);
        seeker.disturbed(1.0);
        assert_eq!(seeker.window, None);
        assert!(seeker.settle_until_s >= 1.0 + SETTLE_S);
        seeker.disengage();
        assert!(!seeker.engaged());
        assert_eq!(seeker.offset_rad(), 0.0);
    }
}
