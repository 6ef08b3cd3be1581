//! The deadline scheduler: one thread steps a set of robots, each every control period,
//! earliest deadline first (tokio's timer has a 1 ms grain, too coarse for the period),
//! answering commands the moment they arrive. A single agent is a set of one on its own
//! thread; `--fleet N` spreads N robots over a fixed pool of these threads, their phases
//! staggered so that their ticks do not all fall at once.
//!
//! A fleet's threads share the machine's cores with everything else on it, and the
//! kernel may leave one of them waiting for a core for a whole slice (milliseconds)
//! while another runs. So each thread, before it sleeps, steps the robots of the other
//! threads that are overdue by more than `HELP_AFTER`, and answers their commands: a
//! robot is late only when every thread of the pool is.
//!
//! A thread under `SCHED_FIFO` (`--realtime-priority`) runs before every ordinary one,
//! the Zenoh threads that bring the stops included; one on a core more than
//! `REALTIME_MAX_DUTY` of the time returns to the normal scheduler (`duty.rs`).

use super::duty::{thread_cpu_time, DutyMeter, DutyReading, REALTIME_MAX_DUTY};
use super::robot_loop::RobotLoop;
use super::{lock, realtime, try_lock, CommandRequest, LoopStats};
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tracing::warn;

/// A robot this much past its deadline, still waiting in its thread's queue, is
/// stepped by whichever thread of the pool is awake. Its own thread wakes a batch up
/// to `Pools::gather` (0.5 ms) early: a robot that late means that thread is not
/// running, or cannot keep up.
pub(super) const HELP_AFTER: Duration = Duration::from_micros(500);

/// Commands for the robots of a lane, each with its robot's index in `Pool::robots`.
pub(super) type Commands = Receiver<(usize, CommandRequest)>;

/// When each robot of a lane is next due, earliest first (its index in `Pool::robots`).
type Deadlines = BinaryHeap<Reverse<(Instant, usize)>>;

/// One thread's share of the pool: its robots' deadlines and their commands.
pub(super) struct Lane {
    due: Mutex<Deadlines>,
    /// Commands for this lane's robots, by index in `Pool::robots`. Held by the lane's
    /// own thread while it sleeps (it wakes for each); a helper takes what is there
    /// only while that thread is away.
    commands: Mutex<Commands>,
}

/// Every robot of the process behind its own lock (uncontended but for a helper), and
/// one lane per thread.
pub(super) struct Pool {
    robots: Vec<Mutex<RobotLoop>>,
    lanes: Vec<Lane>,
    period: Duration,
    start: Instant,
    stop: Arc<AtomicBool>,
    /// Robots due within this of the one a wake-up is for are stepped in the same
    /// wake-up, up to this early (see `Pools::gather`); never more than 5 % of the
    /// period, whatever the period.
    gather: Duration,
    lateness_samples: usize,
}

impl Pool {
    /// `lanes[k]` holds the indices in `robots` of thread `k`'s robots and the
    /// receiver of their commands.
    pub(super) fn new(
        robots: Vec<RobotLoop>,
        lanes: Vec<(Vec<usize>, Commands)>,
        (period, start): (Duration, Instant),
        stop: Arc<AtomicBool>,
        gather: Duration,
        lateness_samples: usize,
    ) -> Pool {
        // Staggered from now, not from `start`: declaring a thousand robots' keys takes
        // a while, and from `start` every robot would be overdue at once, the threads'
        // first moments one burst of catching up.
        let first = Instant::now().max(start) + period;
        let lanes = lanes
            .into_iter()
            .map(|(members, commands)| {
                let n = members.len().max(1) as u32;
                let due = members
                    .iter()
                    .enumerate()
                    .map(|(k, &robot)| Reverse((first + period * k as u32 / n, robot)))
                    .collect();
                Lane {
                    due: Mutex::new(due),
                    commands: Mutex::new(commands),
                }
            })
            .collect();
        Pool {
            robots: robots.into_iter().map(Mutex::new).collect(),
            lanes,
            period,
            start,
            stop,
            gather: gather.min(period / 20),
            lateness_samples,
        }
    }

    pub(super) fn lanes(&self) -> usize {
        self.lanes.len()
    }

    /// Thread `lane`'s loop, until the stop flag is raised.
    pub(super) fn run(&self, lane: usize) -> LoopStats {
        let mut stats = LoopStats::default();
        let Some(own) = self.lanes.get(lane) else {
            return stats;
        };
        // Only a real-time thread can starve the others, so only it keeps count.
        let mut duty = realtime::is_realtime()
            .then(|| DutyMeter::new(Instant::now(), thread_cpu_time().unwrap_or_default()));
        while !self.stop.load(Ordering::SeqCst) {
            let next = lock(&own.due).pop();
            let Some(Reverse((deadline, robot))) = next else {
                // Every robot of the lane is in a helper's hands for a moment.
                stats.sleeps += 1;
                self.wait_until(own, Instant::now() + self.period / 100);
                continue;
            };
            // A robot due within the gather window is stepped now, early; past it, the
            // thread sleeps to the robot's deadline. So one wake-up steps every robot
            // due in the next `gather`, rather than one sleep per robot, each shifted
            // `gather` early.
            if deadline > Instant::now() + self.gather {
                stats.sleeps += 1;
                self.wait_until(own, deadline);
            }
            // Commands first, so that one that arrived this period counts at once.
            self.take_commands(&lock(&own.commands));
            let (ticked, lateness) = self.tick(own, (deadline, robot), &mut stats);
            let reading = duty
                .as_mut()
                .and_then(|meter| meter.at_tick(ticked, lateness > self.period, thread_cpu_time));
            if let Some(reading) = reading.filter(DutyReading::overloaded) {
                // Watched until it is back at the normal priority.
                if give_up_realtime(reading, &mut stats) {
                    duty = None;
                }
            }
            if self.lanes.len() > 1 && self.sleeps_next(own) {
                self.help(lane, &mut stats);
            }
        }
        stats
    }

    /// Motor first, then the goodbye, for every robot: once every thread has returned.
    pub(super) fn finish(&self) -> u64 {
        let now = self.start.elapsed();
        self.robots
            .iter()
            .map(|robot| {
                let mut robot = lock(robot);
                robot.finish(now);
                robot.states_published
            })
            .sum()
    }

    /// Steps `robot`, due at `deadline`, and queues its next deadline in `lane`. Returns
    /// the time it was stepped at, and how late.
    fn tick(
        &self,
        lane: &Lane,
        (deadline, robot): (Instant, usize),
        stats: &mut LoopStats,
    ) -> (Instant, Duration) {
        // One clock reading for the tick (the VM's clock is dear at 100,000 ticks a
        // second). Zero for a robot stepped early: only late ticks count as lateness.
        let now = Instant::now();
        let lateness = now.saturating_duration_since(deadline);
        if stats.lateness_us.len() < self.lateness_samples {
            stats
                .lateness_us
                .push(lateness.as_micros().min(u128::from(u32::MAX)) as u32);
        }
        stats.lateness.record_us(lateness.as_micros() as u64);
        stats.ticks += 1;
        if let Some(robot) = self.robots.get(robot) {
            lock(robot).step(now.saturating_duration_since(self.start), lateness);
        }
        // Skip missed periods rather than bursting to catch up.
        let mut next = deadline + self.period;
        while next < now {
            next += self.period;
        }
        lock(&lane.due).push(Reverse((next, robot)));
        (now, lateness)
    }

    /// Whether `lane`'s next robot is far enough off that its thread would sleep.
    fn sleeps_next(&self, lane: &Lane) -> bool {
        let next = lock(&lane.due)
            .peek()
            .map(|Reverse((deadline, _))| *deadline);
        next.is_some_and(|deadline| deadline > Instant::now() + self.gather)
    }

    /// Steps the other lanes' overdue robots, earliest first, until none is overdue or
    /// this thread's own next robot is due; and answers their waiting commands. Never
    /// waits for a lock: a lane whose thread holds it is being served.
    fn help(&self, lane: usize, stats: &mut LoopStats) {
        let Some(own) = self.lanes.get(lane) else {
            return;
        };
        for (k, other) in self.lanes.iter().enumerate() {
            if k == lane {
                continue;
            }
            if let Some(commands) = try_lock(&other.commands) {
                self.take_commands(&commands);
            }
            while self.sleeps_next(own) {
                let overdue = try_lock(&other.due).and_then(|mut due| match due.peek() {
                    Some(Reverse((deadline, _))) if deadline.elapsed() > HELP_AFTER => due.pop(),
                    _ => None,
                });
                let Some(Reverse(due)) = overdue else { break };
                self.tick(other, due, stats);
            }
        }
    }

    fn take_commands(&self, commands: &Commands) {
        while let Ok((to, request)) = commands.try_recv() {
            self.answer(to, request);
        }
    }

    fn answer(&self, to: usize, request: CommandRequest) {
        let now = self.start.elapsed();
        if let Some(robot) = self.robots.get(to) {
            lock(robot).answer(request, now);
        }
    }

    /// Sleeps until `deadline`, answering `lane`'s commands as they arrive (an operator
    /// should not wait for the period). It does not spin: with the thread's timer slack
    /// at 1 µs (`timer_slack.rs`) a sleep wakes ~0.1 ms late on the machines measured,
    /// and spinning through the last 0.2 ms had been over half of a single agent's CPU.
    fn wait_until(&self, lane: &Lane, deadline: Instant) {
        let commands = lock(&lane.commands);
        loop {
            let now = Instant::now();
            if deadline <= now {
                return;
            }
            match commands.recv_timeout(deadline - now) {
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

/// The calling control thread, overloaded under `SCHED_FIFO` by `reading`, returns to
/// the normal scheduler for the rest of the run: its robots fall late, but the stops
/// still come in. Whether it could (it is tried again each window if not).
fn give_up_realtime(reading: DutyReading, stats: &mut LoopStats) -> bool {
    match realtime::leave() {
        Ok(()) => {
            stats.realtime_given_up += 1;
            warn!(
                busy_percent = (reading.busy * 100.0).round(),
                late_percent = (reading.late * 100.0).round(),
                "a control thread under SCHED_FIFO took {:.0} % of a core (at most {:.0} %) \
                 and started {:.0} % of its ticks more than a period late (at most {:.0} \
                 %): it cannot keep real time, and its priority would leave the agent's \
                 own link too little; it is back at the normal priority for the rest of \
                 the run; run fewer robots a process, or leave --realtime-priority out",
                reading.busy * 100.0,
                REALTIME_MAX_DUTY * 100.0,
                reading.late * 100.0,
                super::duty::REALTIME_MAX_LATE_SHARE * 100.0
            );
            true
        }
        Err(e) => {
            warn!("{e}");
            false
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::link::{
        event_outbox::{EventOutbox, RobotEvents},
        AgentOptions, Watchdog,
    };
    use proto::{AckResult, Command, CommandKind};
    use std::sync::mpsc::Sender;
    use zenoh::Wait;

    const PERIOD: Duration = Duration::from_millis(10);
    /// How many ticks' lateness each thread keeps one by one.
    const LATENESS_SAMPLES: usize = 5;

    /// A pool of `robots` simulated robots over `lanes` lanes (robot `i` in lane
    /// `i % lanes`, as `run_robots` spreads them), with each lane's command sender.
    fn pool(robots: usize, lanes: usize) -> (Arc<Pool>, Vec<Sender<(usize, CommandRequest)>>) {
        pool_at(robots, lanes, (PERIOD, Instant::now()))
    }

    /// [`pool`] with a control period of `period`, its clock started at `start`.
    fn pool_at(
        robots: usize,
        lanes: usize,
        (period, start): (Duration, Instant),
    ) -> (Arc<Pool>, Vec<Sender<(usize, CommandRequest)>>) {
        let config = fleet_link::loopback::loopback_config(None, None).unwrap();
        let session = zenoh::open(config).wait().unwrap();
        let events = (0..robots)
            .map(|i| RobotEvents {
                robot_id: format!("r{i}"),
                publisher: session
                    .declare_publisher(format!("test/{i}/events"))
                    .wait()
                    .unwrap(),
            })
            .collect();
        let (outbox, _thread) = EventOutbox::start(events, None).unwrap();
        let loops = (0..robots)
            .map(|i| {
                let (controller, _sim) =
                    crate::sim_agent::sim_controller(Default::default()).unwrap();
                RobotLoop::new(
                    controller,
                    Arc::new(Mutex::new(Watchdog::new(Duration::from_millis(500)))),
                    session
                        .declare_publisher(format!("test/{i}/state"))
                        .wait()
                        .unwrap(),
                    (outbox.clone(), i),
                    AgentOptions::new(format!("r{}", i + 1)),
                )
            })
            .collect();
        let mut senders = Vec::new();
        let members = (0..lanes)
            .map(|lane| {
                let (tx, rx) = std::sync::mpsc::channel();
                senders.push(tx);
                ((lane..robots).step_by(lanes).collect(), rx)
            })
            .collect();
        let stop = Arc::new(AtomicBool::new(false));
        let pool = Pool::new(
            loops,
            members,
            (period, start),
            stop,
            Duration::from_micros(500),
            LATENESS_SAMPLES,
        );
        (Arc::new(pool), senders)
    }

    /// Runs the threads of `lanes` (the others stay away) for `how_long`.
    fn run_lanes(pool: &Arc<Pool>, lanes: &[usize], how_long: Duration) -> Vec<LoopStats> {
        let threads: Vec<_> = lanes
            .iter()
            .map(|&lane| {
                let pool = pool.clone();
                std::thread::spawn(move || pool.run(lane))
            })
            .collect();
        std::thread::sleep(how_long);
        pool.stop.store(true, Ordering::SeqCst);
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    }

    /// Runs lane 0's thread under `SCHED_FIFO` for `how_long`: its stats, whether it
    /// could enter real time, and whether it still was at the end.
    fn run_real_time(pool: &Arc<Pool>, how_long: Duration) -> (LoopStats, bool, bool) {
        let runner = pool.clone();
        let thread = std::thread::spawn(move || {
            let entered = realtime::enter(10).is_ok();
            let stats = runner.run(0);
            let still = realtime::is_realtime();
            // Whatever happened, the harness's thread goes back as it came.
            realtime::leave().unwrap();
            (stats, entered, still)
        });
        std::thread::sleep(how_long);
        pool.stop.store(true, Ordering::SeqCst);
        thread.join().unwrap()
    }

    /// Sends a stop (`command_id` `id`) from station gs1 to `robot` through `lane`'s
    /// sender; its ack comes on the receiver returned.
    fn send_stop(
        lane: &Sender<(usize, CommandRequest)>,
        robot: usize,
        id: u64,
    ) -> tokio::sync::oneshot::Receiver<proto::Ack> {
        let (reply, answer) = tokio::sync::oneshot::channel();
        let command = Command {
            command_id: id,
            station_id: "gs1".into(),
            kind: CommandKind::Stop,
            sent_unix_ns: 0,
        };
        lane.send((robot, CommandRequest { command, reply }))
            .unwrap();
        answer
    }

    fn states_of(pool: &Pool, robot: usize) -> u64 {
        lock(&pool.robots[robot]).states_published
    }

    #[test]
    fn the_robots_of_a_thread_that_does_not_run_are_stepped_by_another() {
        let (pool, _senders) = pool(4, 2);
        // Lane 0's thread never gets a core.
        let stats = run_lanes(&pool, &[1], Duration::from_millis(400));
        // Lane 0 holds robots 0 and 2: stepped all the same, late but not by much more
        // than the help threshold plus a wake-up.
        for robot in [0, 2] {
            assert!(
                states_of(&pool, robot) >= 5,
                "robot {robot} published {} states in 0.4 s",
                states_of(&pool, robot)
            );
        }
        for robot in [1, 3] {
            assert!(states_of(&pool, robot) >= 5);
        }
        assert!(stats[0].ticks >= 4 * 10, "{} ticks", stats[0].ticks);
    }

    #[test]
    fn the_commands_of_a_thread_that_does_not_run_are_answered_by_another() {
        let (pool, senders) = pool(2, 2);
        // For robot 0, in lane 0, whose thread never runs.
        let mut answer = send_stop(&senders[0], 0, 7);
        run_lanes(&pool, &[1], Duration::from_millis(200));
        let ack = answer.try_recv().expect("the stop was answered");
        assert_eq!((ack.command_id, ack.result), (7, AckResult::Accepted));
    }

    #[test]
    fn the_robots_and_stops_of_a_thread_that_panicked_are_still_served() {
        let (pool, senders) = pool(2, 2);
        // Lane 0's thread dies holding its lane's locks, which poisons them.
        let dying = pool.clone();
        let died = std::thread::spawn(move || {
            let _commands = dying.lanes[0].commands.lock().unwrap();
            let _due = dying.lanes[0].due.lock().unwrap();
            panic!("a control thread dies (this panic is the test's)");
        })
        .join();
        assert!(died.is_err());
        let mut answer = send_stop(&senders[0], 0, 9);
        run_lanes(&pool, &[1], Duration::from_millis(300));
        let ack = answer.try_recv().expect("the stop was answered");
        assert_eq!((ack.command_id, ack.result), (9, AckResult::Accepted));
        assert!(states_of(&pool, 0) >= 3, "{}", states_of(&pool, 0));
    }

    #[test]
    fn one_wake_up_steps_every_robot_due_within_the_gather_window() {
        // 100 robots on one thread: one due every 0.1 ms, five in each 0.5 ms window.
        let (pool, _senders) = pool(100, 1);
        let stats = run_lanes(&pool, &[0], Duration::from_millis(300));
        let ticks = stats[0].ticks;
        assert!(ticks >= 100, "{ticks} ticks");
        // Until 2026-12-24 the thread slept once a robot, to its deadline less the
        // window: every tick early, none gathered.
        assert!(
            2 * stats[0].sleeps <= ticks,
            "{} sleeps for {ticks} ticks",
            stats[0].sleeps
        );
    }

    #[test]
    fn with_every_thread_running_each_robot_ticks_once_a_period() {
        let (pool, _senders) = pool(6, 2);
        // The process stalls 0.2 s before its threads run: the periods missed are
        // skipped, not made up in a burst.
        std::thread::sleep(Duration::from_millis(200));
        let how_long = Duration::from_millis(500);
        let started = Instant::now();
        let stats = run_lanes(&pool, &[0, 1], how_long);
        let periods = started.elapsed().as_micros() / PERIOD.as_micros();
        let ticks: u64 = stats.iter().map(|s| s.ticks).sum();
        // A helper takes a robot out of its lane's queue: never two ticks of one
        // robot for one deadline, and a late tick skips the periods it missed. So each
        // robot ticks once late (the stall), then once a period (one more for a period
        // begun); a burst would add the 20 periods of the stall.
        assert!(
            u128::from(ticks) <= 6 * (periods + 2),
            "{ticks} ticks of 6 robots in {periods} periods"
        );
        assert!(u128::from(ticks) >= 6 * periods / 2, "{ticks} ticks");
        for thread in &stats {
            assert_eq!(thread.lateness_us.len(), LATENESS_SAMPLES);
        }
        // Once the threads are back: every robot's count, summed.
        let published: u64 = (0..6).map(|robot| states_of(&pool, robot)).sum();
        assert!(published > 6);
        assert_eq!(pool.finish(), published);
    }

    #[test]
    fn a_real_time_thread_busy_all_the_time_returns_to_the_normal_scheduler() {
        // 600 robots every 0.1 ms: 6 million ticks a second, three times what a core
        // steps (a parked robot's tick is some 0.5 µs).
        let (pool, _senders) = pool_at(600, 1, (Duration::from_micros(100), Instant::now()));
        let (stats, entered, still) = run_real_time(&pool, Duration::from_millis(800));
        if entered {
            assert!(
                !still,
                "still SCHED_FIFO after 0.8 s: {} ticks, {} sleeps",
                stats.ticks, stats.sleeps
            );
            assert_eq!(stats.realtime_given_up, 1);
        } else {
            // Where FIFO is refused (no CAP_SYS_NICE) there is nothing to give up.
            assert!(!still);
            assert_eq!(stats.realtime_given_up, 0);
        }
        assert!(stats.ticks > 300, "{} ticks", stats.ticks);
    }

    #[test]
    fn a_real_time_thread_that_keeps_up_keeps_its_priority() {
        let (pool, _senders) = pool(4, 1);
        let (stats, entered, still) = run_real_time(&pool, Duration::from_millis(800));
        assert_eq!(still, entered, "entered {entered}, FIFO at the end {still}");
        assert_eq!(stats.realtime_given_up, 0);
        assert!(stats.ticks >= 4 * 40, "{} ticks", stats.ticks);
    }

    #[test]
    fn a_pool_whose_clock_started_long_before_its_threads_does_not_start_late() {
        // Declaring a fleet's keys takes a while after the clock starts: here 1 s.
        let start = Instant::now() - Duration::from_secs(1);
        let (pool, _senders) = pool_at(20, 1, (PERIOD, start));
        let stats = run_lanes(&pool, &[0], Duration::from_millis(200));
        // The first ticks: due a period after the pool was made, not after `start`
        // (until 2026-12-24 every robot's first tick was 1 s late).
        let worst = stats[0]
            .lateness_us
            .iter()
            .max()
            .copied()
            .unwrap_or(u32::MAX);
        assert!(worst < 500_000, "first ticks up to {worst} µs late");
    }
}
