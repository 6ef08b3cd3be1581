//! How much of a core a control thread takes, and how many of its ticks start late,
//! window by window. A thread under `SCHED_FIFO` runs before every ordinary thread of
//! the machine, the agent's own Zenoh threads included, which bring the stops: one on a
//! core nearly all the time (a fleet too big for its cores, or a fault) would starve
//! them. So a real-time thread measures itself, and past `REALTIME_MAX_DUTY` of a core,
//! or with more than `REALTIME_MAX_LATE_SHARE` of its ticks a period late (it cannot
//! keep real time anyway), it returns to the normal scheduler (`scheduler.rs`), as the
//! kernel's real-time throttling would, were it on (it is off on some machines).
//!
//! The share is of CPU time, not of time awake: a thread waiting inside a publisher for
//! Zenoh's sending thread is awake but takes nothing from anyone.

use std::time::{Duration, Instant};

/// The share of a window past which a real-time control thread gives up its priority.
/// A thousand driving robots keep each of two pool threads on a core about 40 % of the
/// time, and up to 80 % for a quarter second while they start driving.
pub(super) const REALTIME_MAX_DUTY: f64 = 0.9;

/// The window the share is measured over: short enough that the threads it would
/// starve wait at most about this long (a failsafe timeout's worth), long enough that a
/// burst (a thousand robots starting to drive, a stop for every robot at once) does not
/// count as overload.
pub(super) const DUTY_WINDOW: Duration = Duration::from_millis(500);

/// The share of a window's ticks more than a control period late past which a
/// real-time control thread gives up its priority: it cannot keep real time, so its
/// priority only takes the cores from the rest (two such threads at 85 % each leave two
/// cores' Zenoh and station threads a third of one). One that keeps up has none: a
/// thousand robots under `SCHED_FIFO` start 100.00 % of their ticks within 5 ms.
pub(super) const REALTIME_MAX_LATE_SHARE: f64 = 0.05;

/// One window's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct DutyReading {
    /// The share of the window the thread spent on a core.
    pub(super) busy: f64,
    /// The share of the window's ticks that started more than a control period late.
    pub(super) late: f64,
}

impl DutyReading {
    /// Whether a real-time thread reading this should return to the normal scheduler.
    pub(super) fn overloaded(&self) -> bool {
        self.busy > REALTIME_MAX_DUTY || self.late > REALTIME_MAX_LATE_SHARE
    }
}

/// A control thread's CPU time and late ticks over windows of `DUTY_WINDOW` of the
/// wall clock.
#[derive(Debug, Clone)]
pub(super) struct DutyMeter {
    window_start: Instant,
    cpu_at_start: Duration,
    ticks: u32,
    late_ticks: u32,
}

impl DutyMeter {
    /// Starts the first window at `now`, the thread having used `cpu` so far.
    pub(super) fn new(now: Instant, cpu: Duration) -> DutyMeter {
        DutyMeter {
            window_start: now,
            cpu_at_start: cpu,
            ticks: 0,
            late_ticks: 0,
        }
    }

    /// The thread ticks at `now`, `late` by more than a control period or not. If that
    /// closes a window, returns its reading, taking the thread's CPU time so far from
    /// `cpu` (only then: the reading is a system call). A thread that cannot tell its
    /// CPU time reads as wholly busy, so that it cannot stay real-time unwatched.
    pub(super) fn at_tick(
        &mut self,
        now: Instant,
        late: bool,
        cpu: impl FnOnce() -> Option<Duration>,
    ) -> Option<DutyReading> {
        self.ticks = self.ticks.saturating_add(1);
        self.late_ticks = self.late_ticks.saturating_add(u32::from(late));
        let elapsed = now.saturating_duration_since(self.window_start);
        if elapsed < DUTY_WINDOW {
            return None;
        }
        let busy = match cpu() {
            Some(cpu) => {
                let used = cpu.saturating_sub(self.cpu_at_start);
                self.cpu_at_start = cpu;
                used.as_secs_f64() / elapsed.as_secs_f64()
            }
            None => 1.0,
        };
        let late = f64::from(self.late_ticks) / f64::from(self.ticks);
        self.window_start = now;
        self.ticks = 0;
        self.late_ticks = 0;
        Some(DutyReading { busy, late })
    }
}

/// The calling thread's time on a CPU so far: the first field of
/// `/proc/thread-self/schedstat`, in nanoseconds (no system call of its own in std).
pub(super) fn thread_cpu_time() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    parse_schedstat(&text)
}

fn parse_schedstat(text: &str) -> Option<Duration> {
    let ns = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    /// Ticks every millisecond for `windows` windows, the thread on a core `share` of
    /// the time; every closed window's reading.
    fn readings(share: f64, windows: u32) -> Vec<f64> {
        let start = Instant::now();
        let mut meter = DutyMeter::new(start, Duration::from_secs(7));
        let mut closed = Vec::new();
        let ticks = windows * DUTY_WINDOW.as_millis() as u32;
        for k in 1..=ticks {
            let cpu = Duration::from_secs(7) + (k * MS).mul_f64(share);
            closed.extend(meter.at_tick(start + k * MS, false, || Some(cpu)));
        }
        closed.iter().map(|reading| reading.busy).collect()
    }

    #[test]
    fn each_window_reads_the_share_of_it_spent_on_a_core() {
        for share in [0.0, 0.2, 0.45, 0.97] {
            let closed = readings(share, 4);
            assert_eq!(closed.len(), 4, "{closed:?}");
            for reading in closed {
                assert!((reading - share).abs() < 1e-6, "{reading} for {share}");
            }
        }
    }

    #[test]
    fn the_cpu_time_is_read_only_when_a_window_closes() {
        let start = Instant::now();
        let mut meter = DutyMeter::new(start, Duration::ZERO);
        let mut reads = 0;
        for k in 1..=1000u32 {
            meter.at_tick(start + k * MS, false, || {
                reads += 1;
                Some(k * MS / 2)
            });
        }
        assert_eq!(reads, 1000 / DUTY_WINDOW.as_millis() as u32);
    }

    #[test]
    fn a_thread_that_cannot_tell_its_cpu_time_reads_as_busy() {
        let start = Instant::now();
        let mut meter = DutyMeter::new(start, Duration::ZERO);
        assert_eq!(meter.at_tick(start + DUTY_WINDOW / 2, false, || None), None);
        let reading = meter.at_tick(start + DUTY_WINDOW, false, || None);
        assert_eq!(reading.map(|r| r.busy), Some(1.0));
        assert!(reading.is_some_and(|r| r.overloaded()));
    }

    #[test]
    fn a_thread_mostly_late_is_overloaded_however_little_cpu_it_takes() {
        let start = Instant::now();
        let mut meter = DutyMeter::new(start, Duration::ZERO);
        let ticks = DUTY_WINDOW.as_millis() as u32;
        let mut window = |late_every: u32| {
            let mut reading = None;
            for k in 1..=ticks {
                let cpu = Some(k * MS / 10);
                let late = k % late_every == 0;
                reading = reading.or(meter.at_tick(start + k * MS, late, || cpu));
            }
            reading.unwrap()
        };
        // Every tick late: 100 %, and 10 % of a core.
        let all_late = window(1);
        assert_eq!(all_late.late, 1.0);
        assert!(all_late.busy < 0.2 && all_late.overloaded(), "{all_late:?}");
        // One in thirty late: keeps its priority.
        let start = start + DUTY_WINDOW;
        let mut meter = DutyMeter::new(start, Duration::ZERO);
        let mut some_late = None;
        for k in 1..=ticks {
            let reading = meter.at_tick(start + k * MS, k % 30 == 0, || Some(Duration::ZERO));
            some_late = some_late.or(reading);
        }
        let some_late = some_late.unwrap();
        assert!((some_late.late - 1.0 / 30.0).abs() < 0.01, "{some_late:?}");
        assert!(!some_late.overloaded());
    }

    #[test]
    fn this_thread_s_cpu_time_is_read_and_grows_with_work() {
        let before = thread_cpu_time().expect("/proc/thread-self/schedstat");
        let spin = Instant::now();
        let mut x = 0u64;
        while spin.elapsed() < 20 * MS {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        let after = thread_cpu_time().unwrap();
        assert!(after >= before + 5 * MS, "{before:?} → {after:?}");
        assert_eq!(
            parse_schedstat("123456789 42 7\n"),
            Some(Duration::from_nanos(123_456_789))
        );
        assert_eq!(parse_schedstat(""), None);
    }
}
