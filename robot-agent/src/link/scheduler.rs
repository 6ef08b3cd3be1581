//! The deadline scheduler: one thread steps a set of robots, each every control period,
//! earliest deadline first (tokio's timer has a 1 ms grain, too coarse for the period),
//! answering commands the moment they arrive. A single agent is a set of one on its own
//! thread; `--fleet N` spreads N robots over a fixed pool of these threads, their phases
//! staggered so that their ticks do not all fall at once.

use super::robot_loop::RobotLoop;
use super::{CommandRequest, LoopStats};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub(super) struct Scheduler {
    pub(super) robots: Vec<RobotLoop>,
    /// Commands for any of `robots`, by index.
    pub(super) commands: Receiver<(usize, CommandRequest)>,
    pub(super) period: Duration,
    pub(super) start: Instant,
    pub(super) stop: Arc<AtomicBool>,
    /// Robots due within this of the one a wake-up is for are stepped in the same
    /// wake-up, up to this early (see `Pools::gather`).
    pub(super) gather: Duration,
    pub(super) lateness_samples: usize,
}

impl Scheduler {
    pub(super) fn run(mut self) -> LoopStats {
        let n = self.robots.len().max(1) as u32;
        let mut due: BinaryHeap<Reverse<(Instant, usize)>> = (0..self.robots.len())
            .map(|i| Reverse((self.start + self.period + self.period * i as u32 / n, i)))
            .collect();
        // Never more than 5 % of the period early, whatever the period.
        let gather = self.gather.min(self.period / 20);
        let mut stats = LoopStats::default();
        while !self.stop.load(Ordering::SeqCst) {
            let Some(Reverse((deadline, robot))) = due.pop() else {
                break;
            };
            self.wait_until(deadline.checked_sub(gather).unwrap_or(deadline));
            // Zero for a robot stepped early: only late ticks count as lateness.
            let lateness = deadline.elapsed();
            if stats.lateness_us.len() < self.lateness_samples {
                stats
                    .lateness_us
                    .push(lateness.as_micros().min(u128::from(u32::MAX)) as u32);
            }
            stats.lateness.record_us(lateness.as_micros() as u64);
            stats.ticks += 1;
            // Commands first, so that one that arrived this period counts at once.
            while let Ok((to, request)) = self.commands.try_recv() {
                self.answer(to, request);
            }
            self.robots[robot].step(self.start.elapsed(), lateness);
            // Skip missed periods rather than bursting to catch up.
            let mut next = deadline + self.period;
            let now = Instant::now();
            while next < now {
                next += self.period;
            }
            due.push(Reverse((next, robot)));
        }
        let now = self.start.elapsed();
        for robot in &mut self.robots {
            robot.finish(now);
            stats.states_published += robot.states_published;
        }
        stats
    }

    fn answer(&mut self, to: usize, request: CommandRequest) {
        let now = self.start.elapsed();
        if let Some(robot) = self.robots.get_mut(to) {
            robot.answer(request, now);
        }
    }

    /// Sleeps until `deadline`, answering commands as they arrive (an operator should
    /// not wait for the period). It does not spin: with the thread's timer slack at
    /// 1 µs (`timer_slack.rs`) a sleep wakes ~0.1 ms late on the machines measured, and
    /// spinning through the last 0.2 ms had been over half of a single agent's CPU.
    fn wait_until(&mut self, deadline: Instant) {
        loop {
            let now = Instant::now();
            if deadline <= now {
                return;
            }
            match self.commands.recv_timeout(deadline - now) {
                Ok((to, request)) => self.answer(to, request),
                Err(RecvTimeoutError::Timeout) => return,
                Err(RecvTimeoutError::Disconnected) => {
                    std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
                    return;
                }
            }
        }
    }
}
