//! The back-slip guard: the highest drive frequency the ground allows now.
//!
//! Under a load the speed rises with the drive frequency until the backward stroke plus
//! the load overcome static friction; past that the robot slides back and loses more
//! than it gains, so the best drive sits just under that frequency. The guard keeps a
//! ceiling there, in hertz: when the back-slip (`slip.rs`) exceeds the limit it puts the
//! ceiling under the frequency the drive had when the slip began, keeps lowering it
//! while the ground still gives way (faster the longer it does: a heavier load), then
//! probes upwards: slowly just after a slip (the boundary is near), faster once the
//! ground has held for a while, has room to spare or holds past the old boundary (it
//! may have improved: a better surface, a lighter load), and lifts the ceiling once the
//! ground holds well past it. In hertz rather than as a share of the operator's speed,
//! because the boundary is a frequency whatever the phase, and a share cut through the
//! phase loop overshot it by whole hertz.

use std::collections::VecDeque;

/// How far under the slip's starting frequency the ceiling goes.
const BACKOFF_HZ: f64 = 0.1;
/// How fast the ceiling drops while the ground still gives way. The slip outlasts the
/// cut by a bucket or two of the short window's lag, so part of that drop overshoots
/// into ground that holds: at 0.8 Hz/s rather than 1 the ceiling ends nearer the
/// boundary (docs/controller.md; 0.7 and under let the heavier loads pass the limit).
const RECOVER_HZ_PER_S: f64 = 0.8;
/// A slip that outlasts its cut by more than the short window's lag and a bucket or
/// two is no overshoot past a boundary just above: the ground gives way far below (a
/// load picked up). From then on the ceiling drops twice as fast every
/// `FALL_DOUBLING_S`, up to `FALL_FASTEST_HZ_PER_S`: a load of 80 % of the stall force
/// picked up at 12.9 Hz needs the ceiling at 10.6 Hz, three seconds away at 0.8 Hz/s.
const FALL_AFTER_S: f64 = 0.3;
const FALL_DOUBLING_S: f64 = 0.25;
/// At 4 Hz/s the ceiling overshot under the new boundary by more than the probe then
/// made good within the three seconds (docs/controller.md, load steps).
const FALL_FASTEST_HZ_PER_S: f64 = 3.0;
/// The short window reads the end of a slip this late: once the ground holds after a
/// fast drop, the ceiling takes back what the drop beyond `RECOVER_HZ_PER_S` covered in
/// that time, and never more than it covered since the ground last held (taking back
/// more let a slip that the short window reads on and off raise the ceiling; with that
/// bound, 0.2 s put fewer load steps short than 0.15 or 0.25: docs/controller.md).
const FALL_LAG_S: f64 = 0.2;
/// Probing upwards starts at this rate after a slip and doubles every `DOUBLING_S`
/// the ground holds, up to the fastest: slow next to the boundary, quick to find
/// better ground.
const PROBE_NEAR_HZ_PER_S: f64 = 0.12;
const PROBE_FAR_HZ_PER_S: f64 = 1.5;
const DOUBLING_S: f64 = 1.0;
/// Once the ceiling is this far past where the last slip began and the ground still
/// holds, the ground has changed: the probe doubles every `PAST_DOUBLING_S` instead.
const PAST_BOUNDARY_HZ: f64 = 0.15;
const PAST_DOUBLING_S: f64 = 0.25;
/// Once the ceiling is this far past where the last slip began and the ground has room
/// to spare there (`CLEAN_SHARE`), the last boundary says nothing of this ground (a load
/// dropped): the ceiling is lifted, the drive goes where the phase loop takes it, and
/// the next slip sets a new one. Probing on at 1.5 Hz/s, dropping 80 % of the stall
/// force left the robot at a quarter of its free speed three seconds later. A limit
/// cycle's probe passes its boundary by 0.2–0.3 Hz before the slip shows.
const RELEASE_PAST_HZ: f64 = 0.5;
/// While the last second's back-slip is under `CLEAN_SHARE` of the limit the ground has
/// room to spare: the probe doubles every `CLEAN_DOUBLING_S` as well.
pub(super) const CLEAN_SHARE: f64 = 0.25;
const CLEAN_DOUBLING_S: f64 = 0.25;
/// A slip counts from this share of the limit over a second, or from `RECENT_TRIGGER`
/// times the limit over the last 0.1 s.
const TRIGGER: f64 = 1.0;
/// The short window reads a revolution or two, noisier than the second-long one, but a
/// slip shows there first. Since its bins are taken per sample (`slip.rs`), a true 2 %
/// reads 1.8 ± 0.15 % there rather than ± 0.8 %, so it counts from 1.1 times the limit:
/// at 1.5 times, as while it was noisy, loads of 40 % sat past the limit (2.2 %), the
/// second-long window's lag letting the probe through; at 1.0, noise cut the heaviest
/// loads short (docs/controller.md).
const RECENT_TRIGGER: f64 = 1.1;
/// After a slip the ceiling holds while the last second's back-slip is over half the
/// limit (the slip itself is still in that window), but no longer than that window
/// once the ground holds: where the back-slip sits between half the limit and the limit
/// over a wide band of frequencies (towing 40 % on tarmac it is 1.8–2.0 % from 14.5 to
/// 16.25 Hz, while the speed still rises 50 %), holding until it fell under half
/// the limit kept the ceiling down for good.
const HELD_S: f64 = 1.0;
/// The first slip after the ceiling was lifted is the drive's 8 Hz/s ramp running past
/// the new ground's boundary, not a limit cycle next to it: holding the full second
/// kept a robot towing 80 % from PV onto tarmac at 89 % of the new optimum through the
/// third second after the step (docs/controller.md).
const HELD_AFTER_LIFT_S: f64 = 0.3;
/// The drive frequencies remembered, to find where a slip began: the short window's
/// length (ticks of 10 ms).
const HISTORY: usize = 10;

/// What the guard decided this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuardStep {
    /// A new slip: the ceiling came down; `ratio` is the back-slip that caused it.
    Slipped {
        ratio: f64,
    },
    Steady,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct BackslipGuard {
    /// The drive's ceiling; `None` while the ground has never given way (or the probe
    /// has passed the motor's limit).
    ceiling_hz: Option<f64>,
    slipping: bool,
    since_slip_s: f64,
    /// Where the last slip began, and how long the ceiling has been past it.
    boundary_hz: Option<f64>,
    past_boundary_s: f64,
    /// How long the back-slip has been under `CLEAN_SHARE` of the limit since the last slip.
    clean_s: f64,
    /// How long the ground has held under the ceiling since the slip.
    held_s: f64,
    /// How long the ground has given way since the slip, how fast the ceiling last
    /// dropped, and how far beyond `RECOVER_HZ_PER_S` it did since the ground last held.
    giving_way_s: f64,
    fall_hz_per_s: f64,
    fast_fall_hz: f64,
    /// Whether the ceiling was lifted since the last slip, and whether the last slip
    /// came after a lift.
    lifted: bool,
    after_lift: bool,
    history: VecDeque<f64>,
}

impl BackslipGuard {
    /// The highest drive frequency allowed now.
    pub fn ceiling_hz(&self) -> Option<f64> {
        self.ceiling_hz
    }

    /// The load got lighter (`lighter.rs`): the last boundary says nothing of this
    /// ground, so the ceiling is lifted as if the probe had passed it well. Whether
    /// there was one.
    pub fn lift(&mut self) -> bool {
        if self.ceiling_hz.is_none() {
            return false;
        }
        self.ceiling_hz = None;
        self.slipping = false;
        self.lifted = true;
        true
    }

    /// One tick of `dt` seconds: the back-slip `ratio` over the last second and the
    /// `recent` one against `limit`, with the drive at `drive_hz`, never cutting below
    /// `floor_hz` nor keeping a ceiling above `max_hz`.
    pub fn step(
        &mut self,
        ratio: f64,
        recent: f64,
        limit: f64,
        drive_hz: f64,
        (floor_hz, max_hz): (f64, f64),
        dt: f64,
    ) -> GuardStep {
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back(drive_hz);
        self.since_slip_s += dt;
        // A slip shows first in the short window; a strong one there need not wait for
        // the second-long one.
        if !self.slipping && (ratio > TRIGGER * limit || recent > RECENT_TRIGGER * limit) {
            self.slipping = true;
            self.since_slip_s = 0.0;
            let began_at = self
                .history
                .front()
                .copied()
                .unwrap_or(drive_hz)
                .min(drive_hz);
            self.boundary_hz = Some(began_at);
            self.past_boundary_s = 0.0;
            self.clean_s = 0.0;
            self.held_s = 0.0;
            self.giving_way_s = 0.0;
            self.fall_hz_per_s = 0.0;
            self.fast_fall_hz = 0.0;
            self.after_lift = std::mem::take(&mut self.lifted);
            let ceiling = (began_at - BACKOFF_HZ).max(floor_hz);
            self.ceiling_hz = Some(self.ceiling_hz.map_or(ceiling, |c| c.min(ceiling)));
            return GuardStep::Slipped {
                ratio: ratio.max(recent),
            };
        }
        if self.slipping {
            self.since_slip_s = 0.0;
            if recent > limit {
                // Still giving way under the new ceiling: keep lowering it.
                let doublings = (self.giving_way_s - FALL_AFTER_S).max(0.0) / FALL_DOUBLING_S;
                self.fall_hz_per_s =
                    (RECOVER_HZ_PER_S * doublings.exp2()).min(FALL_FASTEST_HZ_PER_S);
                self.giving_way_s += dt;
                self.fast_fall_hz += (self.fall_hz_per_s - RECOVER_HZ_PER_S) * dt;
                if let Some(c) = &mut self.ceiling_hz {
                    *c = (*c - self.fall_hz_per_s * dt).max(floor_hz);
                }
                self.held_s = 0.0;
                return GuardStep::Steady;
            }
            if self.held_s == 0.0 {
                // The ground holds again: what a fast drop covered while the short
                // window still read the slip went under the boundary.
                let overshoot = ((self.fall_hz_per_s - RECOVER_HZ_PER_S).max(0.0) * FALL_LAG_S)
                    .min(std::mem::take(&mut self.fast_fall_hz));
                if let Some(c) = &mut self.ceiling_hz {
                    *c += overshoot;
                }
            }
            self.held_s += dt;
            let held_for = if self.after_lift {
                HELD_AFTER_LIFT_S
            } else {
                HELD_S
            };
            if ratio > 0.5 * limit && (self.held_s < held_for || ratio > TRIGGER * limit) {
                return GuardStep::Steady;
            }
            self.slipping = false;
        }
        if let Some(c) = self.ceiling_hz {
            if ratio < CLEAN_SHARE * limit
                && self.boundary_hz.is_some_and(|b| c > b + RELEASE_PAST_HZ)
            {
                self.ceiling_hz = None;
                self.lifted = true;
                return GuardStep::Steady;
            }
            if self.boundary_hz.is_some_and(|b| c > b + PAST_BOUNDARY_HZ) {
                self.past_boundary_s += dt;
            }
            if ratio < CLEAN_SHARE * limit {
                self.clean_s += dt;
            }
            let doublings = self.since_slip_s / DOUBLING_S
                + self.past_boundary_s / PAST_DOUBLING_S
                + self.clean_s / CLEAN_DOUBLING_S;
            let rate = (PROBE_NEAR_HZ_PER_S * doublings.exp2()).min(PROBE_FAR_HZ_PER_S);
            let raised = c + rate * dt;
            self.ceiling_hz = (raised < max_hz).then_some(raised);
        }
        GuardStep::Steady
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: (f64, f64) = (3.0, 20.0);
    /// A ground that holds but has no room to spare: 0.3 of the 2 % limit.
    const HELD: f64 = 0.006;

    /// A guard whose drive held at `hz` for the short window's length, then slipped.
    fn slipped_at(hz: f64) -> BackslipGuard {
        let mut guard = BackslipGuard::default();
        for _ in 0..HISTORY {
            guard.step(0.0, 0.0, 0.02, hz, LIMITS, 0.01);
        }
        guard.step(0.05, 0.05, 0.02, hz, LIMITS, 0.01);
        guard
    }

    #[test]
    fn a_lighter_load_lifts_the_ceiling_and_the_next_slip_is_held_briefly() {
        let mut guard = BackslipGuard::default();
        assert!(!guard.lift(), "lifted a ceiling it never had");
        let mut guard = slipped_at(10.5);
        assert!(guard.ceiling_hz().is_some());
        assert!(guard.lift());
        assert_eq!(guard.ceiling_hz(), None);
        // Free, the drive climbs to where the new ground gives way: a slip there is the
        // ramp's overshoot, held only `HELD_AFTER_LIFT_S`.
        for _ in 0..HISTORY {
            guard.step(0.0, 0.0, 0.02, 16.0, LIMITS, 0.01);
        }
        guard.step(0.05, 0.05, 0.02, 16.0, LIMITS, 0.01);
        assert!(guard.after_lift);
    }

    #[test]
    fn a_slip_puts_the_ceiling_under_where_it_began_then_it_probes_up() {
        let mut guard = BackslipGuard::default();
        let dt = 0.01;
        // The drive climbs through 12 Hz without slip: no ceiling.
        for i in 0..50 {
            let f = 11.0 + 0.02 * f64::from(i);
            assert_eq!(guard.step(0.0, 0.0, 0.02, f, LIMITS, dt), GuardStep::Steady);
        }
        assert_eq!(guard.ceiling_hz(), None);
        // Slip at 12 Hz: the ceiling goes under where the drive was 0.1 s before.
        assert_eq!(
            guard.step(0.05, 0.05, 0.02, 12.0, LIMITS, dt),
            GuardStep::Slipped { ratio: 0.05 }
        );
        let first = guard.ceiling_hz().unwrap();
        assert!((first - (11.8 - BACKOFF_HZ)).abs() < 0.03, "{first}");
        // Still slipping: it keeps lowering, never below the floor.
        for _ in 0..2000 {
            guard.step(0.05, 0.05, 0.02, 5.0, LIMITS, dt);
        }
        assert_eq!(guard.ceiling_hz(), Some(3.0));
        // The ground holds, slipping a little (0.3 of the limit): slow probing first,
        // then faster, until it no longer binds.
        for _ in 0..100 {
            guard.step(HELD, HELD, 0.02, 3.0, LIMITS, dt);
        }
        // It takes back what the fast drop went past while the slip still showed, then
        // ∫ 0.12·2^t dt over the first second: 0.12/ln 2.
        let after_1_s = guard.ceiling_hz().unwrap();
        let expected = 3.0
            + (FALL_FASTEST_HZ_PER_S - RECOVER_HZ_PER_S) * FALL_LAG_S
            + PROBE_NEAR_HZ_PER_S / std::f64::consts::LN_2;
        assert!((after_1_s - expected).abs() < 0.01, "{after_1_s}");
        for _ in 0..3000 {
            guard.step(HELD, HELD, 0.02, 3.0, LIMITS, dt);
        }
        assert_eq!(
            guard.ceiling_hz(),
            None,
            "the probe passed the motor's limit"
        );
    }

    #[test]
    fn past_where_the_last_slip_began_the_ground_has_changed_and_the_probe_hurries() {
        let mut guard = slipped_at(12.0);
        let dt = 0.01;
        // The ground holds from now on (better ground, slipping a little): the probe
        // climbs slowly up to where the slip began, then quickly.
        let mut seconds = 0.0;
        while guard.ceiling_hz().unwrap() < 12.0 + PAST_BOUNDARY_HZ {
            guard.step(HELD, HELD, 0.02, 12.0, LIMITS, dt);
            seconds += dt;
        }
        assert!(seconds > 1.0, "back to the old boundary in {seconds:.2} s");
        let there = guard.ceiling_hz().unwrap();
        for _ in 0..100 {
            guard.step(HELD, HELD, 0.02, 12.0, LIMITS, dt);
        }
        // Doubling only every second from there, it would rise 0.4 Hz in the next.
        let risen = guard.ceiling_hz().unwrap() - there;
        assert!(
            risen > 1.0,
            "rose {risen:.2} Hz in the second past the boundary"
        );
    }

    #[test]
    fn a_ground_with_room_to_spare_is_probed_quickly() {
        let rise_in_a_second = |ratio: f64| {
            let mut guard = BackslipGuard::default();
            let dt = 0.01;
            guard.step(0.05, 0.05, 0.02, 12.0, LIMITS, dt);
            let start = guard.ceiling_hz().unwrap();
            for _ in 0..100 {
                guard.step(ratio, ratio, 0.02, 12.0, LIMITS, dt);
            }
            // Lifted (0.5 Hz past the slip) counts as quick.
            guard.ceiling_hz().map_or(f64::INFINITY, |c| c - start)
        };
        let held = rise_in_a_second(HELD);
        let clean = rise_in_a_second(0.0);
        // 0.12 Hz/s doubling every second: 0.12/ln 2 in the first.
        assert!(
            (held - PROBE_NEAR_HZ_PER_S / std::f64::consts::LN_2).abs() < 0.01,
            "{held}"
        );
        assert!(clean > 4.0 * held, "{clean} against {held}");
    }

    #[test]
    fn well_past_where_the_last_slip_began_with_room_to_spare_the_ceiling_is_lifted() {
        let run = |ratio: f64| {
            let mut guard = slipped_at(12.0);
            let dt = 0.01;
            // The last ceiling the probe reached, then whether it is still there.
            let mut highest: f64 = 0.0;
            for _ in 0..1000 {
                guard.step(ratio, ratio, 0.02, 12.0, LIMITS, dt);
                match guard.ceiling_hz() {
                    Some(c) => highest = highest.max(c),
                    None => break,
                }
            }
            (highest, guard.ceiling_hz())
        };
        // A load dropped: no slip at all. Lifted once 0.5 Hz past 12 Hz.
        let (highest, now) = run(0.0);
        assert_eq!(now, None);
        assert!(
            (highest - (12.0 + RELEASE_PAST_HZ)).abs() < 0.05,
            "lifted from {highest:.2} Hz"
        );
        // Ground that holds without room to spare keeps its ceiling past there, up to
        // the motor's limit (20 Hz).
        let (highest, _) = run(HELD);
        assert!(highest > 19.0, "probed only to {highest:.2} Hz");
    }

    #[test]
    fn the_first_slip_after_a_lift_holds_the_ceiling_only_briefly() {
        // The ceiling held near the limit (0.7 of it over the last second) after a slip,
        // `held` seconds later: does it probe again yet?
        let probes_after = |lifted: bool, held: f64| {
            let mut guard = slipped_at(12.0);
            let dt = 0.01;
            if lifted {
                // A load dropped: clean ground lifts the ceiling, then the drive's ramp
                // slips at 14 Hz.
                while guard.ceiling_hz().is_some() {
                    guard.step(0.0, 0.0, 0.02, 12.0, LIMITS, dt);
                }
                for _ in 0..HISTORY {
                    guard.step(0.0, 0.0, 0.02, 14.0, LIMITS, dt);
                }
                guard.step(0.05, 0.05, 0.02, 14.0, LIMITS, dt);
            }
            let cut = guard.ceiling_hz().unwrap();
            for _ in 0..(held / dt).round() as usize {
                guard.step(0.014, 0.0, 0.02, cut, LIMITS, dt);
            }
            guard.ceiling_hz().unwrap() > cut
        };
        assert!(
            probes_after(true, 0.5),
            "still held 0.5 s after a lift's slip"
        );
        assert!(!probes_after(false, 0.5), "probed 0.5 s after a plain slip");
        assert!(
            probes_after(false, 1.2),
            "still held 1.2 s after a plain slip"
        );
    }

    #[test]
    fn a_slip_that_outlasts_its_cut_lowers_the_ceiling_faster_and_takes_back_the_lag() {
        // The ceiling after slipping for `seconds`, and once the ground holds again.
        let slip_for = |seconds: f64| {
            let mut guard = slipped_at(16.0);
            let dt = 0.01;
            let cut = guard.ceiling_hz().unwrap();
            for _ in 0..(seconds / dt).round() as usize {
                guard.step(0.05, 0.05, 0.02, 16.0, LIMITS, dt);
            }
            let fell = cut - guard.ceiling_hz().unwrap();
            guard.step(0.05, 0.0, 0.02, 16.0, LIMITS, dt);
            let took_back = guard.ceiling_hz().unwrap() - (cut - fell);
            (fell, took_back)
        };
        // A knife-edge overshoot: the slip ends within 0.3 s, at 0.8 Hz/s.
        let (fell, took_back) = slip_for(0.2);
        assert!((fell - 0.2 * RECOVER_HZ_PER_S).abs() < 0.02, "{fell}");
        assert_eq!(took_back, 0.0);
        // A load picked up: after 0.3 s it doubles every 0.25 s, up to 3 Hz/s.
        let (fell, took_back) = slip_for(2.0);
        let doubling_s = FALL_DOUBLING_S * (FALL_FASTEST_HZ_PER_S / RECOVER_HZ_PER_S).log2();
        let at_fastest_s = 2.0 - FALL_AFTER_S - doubling_s;
        assert!(
            fell > FALL_AFTER_S * RECOVER_HZ_PER_S + at_fastest_s * FALL_FASTEST_HZ_PER_S,
            "fell {fell:.2} Hz in 2 s"
        );
        assert!(
            fell < 2.0 * FALL_FASTEST_HZ_PER_S,
            "fell {fell:.2} Hz in 2 s"
        );
        let lag = (FALL_FASTEST_HZ_PER_S - RECOVER_HZ_PER_S) * FALL_LAG_S;
        assert!(
            (took_back - lag).abs() < 1e-9,
            "took back {took_back:.3} Hz"
        );
    }

    #[test]
    fn ground_that_gives_way_bucket_by_bucket_still_lowers_the_ceiling() {
        // A load picked up: the slip lasts, but the short window reads it on and off,
        // one 0.1 s bucket giving way, the next holding (the last second still over the
        // limit). What the ceiling takes back when the ground holds is never more than
        // the fast drop before it covered.
        let mut guard = slipped_at(16.0);
        let dt = 0.01;
        for _ in 0..100 {
            guard.step(0.05, 0.05, 0.02, 16.0, LIMITS, dt);
        }
        let mut on_and_off = |buckets: usize| {
            for bucket in 0..buckets {
                let recent = if bucket % 2 == 0 { 0.05 } else { 0.0 };
                for _ in 0..10 {
                    guard.step(0.05, recent, 0.02, 16.0, LIMITS, dt);
                }
            }
            guard.ceiling_hz().unwrap()
        };
        // The first hold takes back the lag of the second-long fall before it.
        let before = on_and_off(2);
        let after = on_and_off(18);
        // Nine buckets giving way: at least 0.9 s at 0.8 Hz/s.
        assert!(
            after < before - 0.9 * RECOVER_HZ_PER_S + 1e-9,
            "{before:.2} → {after:.2} Hz over 1.8 s of a slip read on and off"
        );
    }

    #[test]
    fn a_slip_just_over_the_limit_in_the_short_window_counts_at_once() {
        // 1.2 times the 2 % limit over the last 0.1 s, the last second still clean.
        let mut guard = BackslipGuard::default();
        assert!(matches!(
            guard.step(0.005, 0.024, 0.02, 12.0, LIMITS, 0.01),
            GuardStep::Slipped { .. }
        ));
        // At the limit it waits for the second-long window.
        let mut guard = BackslipGuard::default();
        assert_eq!(
            guard.step(0.005, 0.02, 0.02, 12.0, LIMITS, 0.01),
            GuardStep::Steady
        );
    }

    #[test]
    fn a_strong_slip_in_the_short_window_counts_at_once() {
        let mut guard = BackslipGuard::default();
        assert!(matches!(
            guard.step(0.01, 0.05, 0.02, 12.0, LIMITS, 0.01),
            GuardStep::Slipped { .. }
        ));
        assert!(guard.ceiling_hz().unwrap() < 12.0);
    }

    #[test]
    fn a_ground_that_holds_at_most_of_the_limit_is_probed_again_after_a_second() {
        // Slip at 15 Hz, then the ground holds at 0.7 of the limit over the last second
        // and under the limit in the short window: a band where the back-slip stays
        // near the limit while the speed still rises.
        let mut guard = slipped_at(15.0);
        let dt = 0.01;
        let cut = guard.ceiling_hz().unwrap();
        for _ in 0..90 {
            guard.step(0.014, 0.015, 0.02, 15.0, LIMITS, dt);
        }
        assert_eq!(
            guard.ceiling_hz(),
            Some(cut),
            "held for the window's second"
        );
        for _ in 0..200 {
            guard.step(0.014, 0.015, 0.02, 15.0, LIMITS, dt);
        }
        let probed = guard.ceiling_hz().unwrap() - cut;
        assert!(
            probed > 0.1,
            "probed {probed:.3} Hz in the two seconds after"
        );
        // Over the limit over the last second, it still holds however long, the drive
        // at the ceiling (a slip counted anew would cut under where the drive is now).
        let mut guard = BackslipGuard::default();
        guard.step(0.05, 0.05, 0.02, 15.0, LIMITS, dt);
        let cut = guard.ceiling_hz().unwrap();
        for _ in 0..300 {
            guard.step(0.021, 0.015, 0.02, cut, LIMITS, dt);
        }
        assert_eq!(guard.ceiling_hz(), Some(cut));
    }
}
