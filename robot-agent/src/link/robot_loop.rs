//! One robot's control loop, one tick at a time: commands in, the controller ticked,
//! the watchdog checked, events and (at `telemetry_hz`) the state out. The scheduler
//! (`scheduler.rs`) decides when each robot ticks; this knows nothing of threads.

use super::event_outbox::EventOutbox;
use super::{apply_command, lock, publish, AgentOptions, CommandRequest, Watchdog};
use crate::control::Controller;
use proto::{CommandKind, Mode};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tracing::warn;

pub(super) struct RobotLoop {
    pub(super) controller: Controller,
    pub(super) watchdog: Arc<Mutex<Watchdog>>,
    pub(super) state_pub: zenoh::pubsub::Publisher<'static>,
    /// Where this robot's events leave, as robot `index` of the process.
    events: EventOutbox,
    index: usize,
    pub(super) options: AgentOptions,
    telemetry_period: Duration,
    next_state: Duration,
    seq: u64,
    pub(super) states_published: u64,
}

impl RobotLoop {
    pub(super) fn new(
        controller: Controller,
        watchdog: Arc<Mutex<Watchdog>>,
        state_pub: zenoh::pubsub::Publisher<'static>,
        (events, index): (EventOutbox, usize),
        options: AgentOptions,
    ) -> RobotLoop {
        // The program refuses a slower rate (`main.rs`); a library caller gets the floor.
        let hz = options.telemetry_hz.max(super::MIN_TELEMETRY_HZ);
        let telemetry_period = Duration::from_secs_f64(1.0 / hz);
        RobotLoop {
            controller,
            watchdog,
            state_pub,
            events,
            index,
            options,
            telemetry_period,
            next_state: Duration::ZERO,
            seq: 0,
            states_published: 0,
        }
    }

    /// One control period at `now` (agent time), begun `lateness` after its deadline.
    pub(super) fn step(&mut self, now: Duration, lateness: Duration) {
        if let Some(metrics) = &self.options.metrics {
            metrics.tick(lateness);
        }
        self.controller.tick(now);
        self.watch(now);
        let events = self.controller.drain_events();
        if let Some(metrics) = &self.options.metrics {
            metrics.events(self.index, &events);
        }
        self.events.post(self.index, events);
        if now >= self.next_state {
            // A fixed schedule, so that the rate does not drift down to the control
            // period's multiples; after a stall, start afresh.
            self.next_state += self.telemetry_period;
            if self.next_state < now {
                self.next_state = now + self.telemetry_period;
            }
            let state = self.controller.state(self.seq);
            publish(&self.state_pub, &state);
            if let Some(metrics) = &self.options.metrics {
                metrics.state(self.index, &state);
                metrics.heartbeat(self.index, lock(&self.watchdog).commander_heard(), now);
            }
            self.seq += 1;
            self.states_published += 1;
        }
    }

    pub(super) fn answer(&mut self, request: CommandRequest, now: Duration) {
        // Its query gave up waiting and told the station it was not carried out: so it
        // is not, unless it is a stop, which is welcome however late.
        if request.reply.is_closed() && !request.command.kind.is_stop() {
            return;
        }
        let ack = apply_command(
            &self.options.robot_id,
            &mut self.controller,
            &mut lock(&self.watchdog),
            &request.command,
            now,
        );
        // The queryable side may have given up meanwhile (a stop); nothing to do then.
        let _ = request.reply.send(ack);
    }

    /// Motor first, then the goodbye. Stop is always accepted.
    pub(super) fn finish(&mut self, now: Duration) {
        let _ = self.controller.command(&CommandKind::Stop);
        self.controller.tick(now);
        self.events.post(self.index, self.controller.drain_events());
        publish(&self.state_pub, &self.controller.state(self.seq));
    }

    /// Failsafe when the commanding station has gone silent while the robot drives.
    fn watch(&mut self, now: Duration) {
        if matches!(
            self.controller.mode(),
            Mode::Idle | Mode::Failsafe | Mode::Fault
        ) {
            return;
        }
        let silent = lock(&self.watchdog)
            .silent_commander(now)
            .map(|(station, silence)| (station.to_owned(), silence));
        if let Some((station, silence)) = silent {
            let reason = format!(
                "station {station} silent for {} ms (failsafe after {} ms)",
                silence.as_millis(),
                self.options.failsafe_timeout.as_millis()
            );
            warn!(robot = %self.options.robot_id, "{reason}: stopping the motor");
            self.controller.enter_failsafe(reason);
            self.controller.tick(now);
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::link::event_outbox::RobotEvents;
    use zenoh::Wait;

    /// Ticks `robot` every 10 ms from `from_ms` up to `to_ms`; the states it published.
    fn states_between(robot: &mut RobotLoop, from_ms: u64, to_ms: u64) -> u64 {
        let before = robot.states_published;
        for t in (from_ms..to_ms).step_by(10) {
            robot.step(Duration::from_millis(t), Duration::ZERO);
        }
        robot.states_published - before
    }

    /// Robot `id`'s loop on a loopback session, with the session and the simulator,
    /// which the test keeps for as long as it uses the loop.
    fn robot_loop(id: &str) -> (RobotLoop, zenoh::Session, crate::backend::SimHandle) {
        let config = fleet_link::loopback::loopback_config(None, None).unwrap();
        let session = zenoh::open(config).wait().unwrap();
        let (controller, sim) = crate::sim_agent::sim_controller(Default::default()).unwrap();
        let watchdog = Watchdog::new(Duration::from_millis(500));
        let events = RobotEvents {
            robot_id: id.into(),
            publisher: session.declare_publisher("test/events").wait().unwrap(),
        };
        let (outbox, _sender) = EventOutbox::start(vec![events], None).unwrap();
        let robot = RobotLoop::new(
            controller,
            Arc::new(Mutex::new(watchdog)),
            session.declare_publisher("test/state").wait().unwrap(),
            (outbox, 0),
            AgentOptions::new(id),
        );
        (robot, session, sim)
    }

    #[test]
    fn a_command_is_logged_under_the_robot_s_id() {
        let (mut robot, _session, _sim) = robot_loop("r7");
        let (reply, answered) = tokio::sync::oneshot::channel();
        let command = proto::Command {
            command_id: 3,
            station_id: "gs-a".into(),
            kind: CommandKind::Stop,
            sent_unix_ns: 0,
        };
        let log = crate::log_capture::logged(|| {
            robot.answer(CommandRequest { command, reply }, Duration::ZERO);
        });
        assert_eq!(answered.blocking_recv().unwrap(), proto::Ack::accepted(3));
        let line = log
            .lines()
            .find(|l| l.contains("command Stop accepted"))
            .unwrap_or_else(|| panic!("not logged: {log}"));
        assert!(line.contains("robot=r7"), "{line}");
    }

    #[test]
    fn after_a_stall_telemetry_starts_afresh_at_its_rate() {
        let (mut robot, _session, _sim) = robot_loop("r1");
        assert_eq!(states_between(&mut robot, 0, 1000), 50);
        // Two seconds without a tick (a suspended process, a starved machine): the
        // states missed are not sent in a burst, and the rate stays 50 Hz.
        assert_eq!(states_between(&mut robot, 3000, 4000), 50);
    }
}
