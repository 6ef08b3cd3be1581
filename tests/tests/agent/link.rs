//! The agent on real Zenoh sessions over loopback TCP, multicast scouting off.

use proto::{keys, Ack, AckResult, CommandKind, Direction, Event, EventKind, Mode, State};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio::time::timeout;
use vibrobot_tests::agent::{Agent, Station, WAIT};

fn drive(speed: f64) -> CommandKind {
    CommandKind::Drive {
        direction: Direction::Forward,
        speed,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn commands_are_acked_and_the_robot_reports_its_state() {
    let agent = Agent::start("t-ack", "r1").await;
    let mut station = Station::connect(&agent, "t-ack", "gs1").await;
    let states = station
        .session
        .declare_subscriber(keys::robot_state("t-ack", "r1"))
        .await
        .unwrap();

    let ack = station.command_when_ready("r1", drive(0.8)).await;
    assert_eq!(ack.result, AckResult::Accepted, "{ack:?}");

    let rejected = station.command("r1", drive(2.0)).await;
    assert_eq!(rejected.result, AckResult::Rejected);
    assert!(rejected.reason.unwrap().contains("between 0.0 and 1.0"));
    let malformed = station.send_raw("r1", vec![0xff, 0xff, 0xff]).await;
    assert_eq!(malformed.result, AckResult::Rejected);
    assert!(malformed.reason.unwrap().contains("malformed"));

    // 3 s of 50 Hz state: count them, and see the robot drive.
    let start = Instant::now();
    let mut received: Vec<State> = Vec::new();
    while start.elapsed() < Duration::from_secs(3) {
        let sample = timeout(WAIT, states.recv_async()).await.unwrap().unwrap();
        received.push(proto::decode(&sample.payload().to_bytes()).unwrap());
    }
    assert!(received.len() >= 130, "{} states in 3 s", received.len());
    assert!(received.windows(2).all(|w| w[1].seq > w[0].seq));
    let last = received.last().unwrap();
    assert_ne!(last.mode, Mode::Idle);
    assert_eq!(last.direction, Direction::Forward);
    assert!(
        last.drive_freq_hz > 10.0 && last.odometry_m > 0.05,
        "{last:?}"
    );
    assert!(agent.sim.lock().state().x > 0.05);

    let stop = station.command("r1", CommandKind::Stop).await;
    assert_eq!(stop.result, AckResult::Accepted);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    agent.shut_down().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn liveliness_comes_and_goes_with_the_agent() {
    let agent = Agent::start("t-live", "r7").await;
    let mut station = Station::connect(&agent, "t-live", "gs1").await;
    let presence = station
        .session
        .liveliness()
        .declare_subscriber(keys::all_robots_presence("t-live"))
        .history(true)
        .await
        .unwrap();
    let appeared = timeout(WAIT, presence.recv_async()).await.unwrap().unwrap();
    assert_eq!(appeared.key_expr().as_str(), "t-live/robots/r7");
    assert_eq!(appeared.kind(), zenoh::sample::SampleKind::Put);

    // Shutting down stops the motor first.
    assert_eq!(
        station.command_when_ready("r7", drive(1.0)).await.result,
        AckResult::Accepted
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    let sim = agent.sim.clone();
    agent.shut_down().await;
    assert_eq!(sim.lock().rotor_setpoint_hz(), 0.0, "motor left running");
    let gone = timeout(WAIT, presence.recv_async()).await.unwrap().unwrap();
    assert_eq!(gone.key_expr().as_str(), "t-live/robots/r7");
    assert_eq!(gone.kind(), zenoh::sample::SampleKind::Delete);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_motor_stops_within_600_ms_of_the_last_heartbeat() {
    let agent = Agent::start("t-fs", "r1").await;
    let mut station = Station::connect(&agent, "t-fs", "gs1").await;
    let events = station
        .session
        .declare_subscriber(keys::robot_events("t-fs", "r1"))
        .await
        .unwrap();
    assert_eq!(
        station.command_when_ready("r1", drive(0.5)).await.result,
        AckResult::Accepted
    );
    let mut worst = Duration::ZERO;
    for _ in 0..10 {
        station.beating.store(true, Ordering::SeqCst);
        assert_eq!(
            station.command("r1", drive(0.5)).await.result,
            AckResult::Accepted
        );
        tokio::time::sleep(Duration::from_millis(400)).await;
        // Let the beat in flight land, then fall silent.
        station.beating.store(false, Ordering::SeqCst);
        let silent_from = Instant::now();
        loop {
            let sample = timeout(WAIT, events.recv_async()).await.unwrap().unwrap();
            let event: Event = proto::decode(&sample.payload().to_bytes()).unwrap();
            if event.kind == EventKind::Failsafe {
                break;
            }
        }
        // Measured from when the station stopped beating; the last beat may have left
        // up to 100 ms earlier, which only makes this stricter.
        worst = worst.max(silent_from.elapsed());
        assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    }
    eprintln!("failsafe, worst of 10: {} ms", worst.as_millis());
    assert!(
        worst <= Duration::from_millis(600),
        "worst {} ms",
        worst.as_millis()
    );
    agent.shut_down().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_second_agent_under_a_taken_id_refuses_to_start() {
    use robot_agent::link::{self, AgentOptions, LinkError};
    use robot_agent::sim_agent::sim_controller;
    let first = Agent::start("t-dup-robot", "r1").await;
    let mut station = Station::connect(&first, "t-dup-robot", "gs1").await;
    assert_eq!(
        station.command_when_ready("r1", drive(0.5)).await.result,
        AckResult::Accepted
    );

    let (controller, copy_sim) = sim_controller(Default::default()).unwrap();
    let copy = vibrobot_tests::agent::session(None, Some(&first.endpoint)).await;
    let options = AgentOptions {
        namespace: "t-dup-robot".into(),
        ..AgentOptions::new("r1")
    };
    let outcome = timeout(
        WAIT,
        link::run(copy.clone(), controller, options, std::future::pending()),
    )
    .await
    .expect("the second r1 neither refused nor stopped");
    match outcome {
        Err(e @ LinkError::DuplicateRobotId(_)) => {
            assert!(e.to_string().contains("\"r1\""), "{e}");
        }
        other => panic!("a second r1 started: {other:?}"),
    }
    // The first r1 still answers, and only it drives.
    assert_eq!(
        station.command("r1", drive(0.8)).await.result,
        AckResult::Accepted
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(first.sim.lock().rotor_setpoint_hz() > 0.0);
    assert_eq!(copy_sim.lock().rotor_setpoint_hz(), 0.0);
    copy.close().await.unwrap();
    first.shut_down().await;
}

/// A heartbeat says who beats by its key, not its payload: beats published under
/// `stations/gs-b` that claim to be gs-ops must not keep alive a robot gs-ops commanded.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_heartbeat_claiming_another_station_in_its_payload_does_not_keep_a_robot_alive() {
    let ns = "t-forged-beat";
    let agent = Agent::start(ns, "r1").await;
    let mut ops = Station::connect(&agent, ns, "gs-ops").await;
    let events = ops
        .session
        .declare_subscriber(keys::robot_events(ns, "r1"))
        .await
        .unwrap();
    // gs-b beats on its own key, with a payload that names gs-ops.
    let forger = vibrobot_tests::agent::session(None, Some(&agent.endpoint)).await;
    let forged = forger
        .declare_publisher(keys::station_heartbeat(ns, "gs-b"))
        .await
        .unwrap();
    let beats = tokio::spawn(async move {
        for seq in 0.. {
            let beat = proto::Heartbeat {
                station_id: "gs-ops".into(),
                seq,
                t_ns: 0,
            };
            forged.put(proto::encode(&beat).unwrap()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    assert_eq!(
        ops.command_when_ready("r1", drive(0.5)).await.result,
        AckResult::Accepted
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    ops.beating.store(false, Ordering::SeqCst);
    let message = failsafe_within_3_s(&events, "the robot kept driving on forged heartbeats").await;
    assert!(message.contains("gs-ops"), "{message}");
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    beats.abort();
    agent.shut_down().await;
}

/// The commanding station is the one the command's key names, as the router's access
/// control vouches for it; the payload's `station_id` is not trusted (the robot took it,
/// and followed the heartbeats of whichever station a command's payload named). A key
/// naming no station is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_commanding_station_is_the_one_the_command_key_names() {
    let ns = "t-command-key-station";
    let agent = Agent::start(ns, "r1").await;
    let mut gs1 = Station::connect(&agent, ns, "gs1").await;
    let gs_b = Station::connect(&agent, ns, "gs-b").await;
    let events = gs1
        .session
        .declare_subscriber(keys::robot_events(ns, "r1"))
        .await
        .unwrap();
    assert_eq!(
        gs1.command_when_ready("r1", CommandKind::Stop).await.result,
        AckResult::Accepted
    );
    // On gs1's key, a payload naming gs-b, which goes on beating, or no id at all.
    for named in ["gs-b", "gs\nFAKE LOG LINE"] {
        let command = proto::Command {
            command_id: 77,
            station_id: named.to_owned(),
            kind: drive(0.5),
            sent_unix_ns: 0,
        };
        let ack = gs1.send_raw("r1", proto::encode(&command).unwrap()).await;
        assert_eq!(ack.result, AckResult::Accepted, "{named:?}: {ack:?}");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    gs1.beating.store(false, Ordering::SeqCst);
    let message = failsafe_within_3_s(
        &events,
        "the robot followed the station its command's payload named",
    )
    .await;
    assert!(message.contains("gs1"), "{message}");
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    // A query on every station's key at once names none.
    let command = proto::Command {
        command_id: 78,
        station_id: "gs-b".into(),
        kind: drive(0.5),
        sent_unix_ns: 0,
    };
    let replies = gs_b
        .session
        .get(format!("{ns}/robots/r1/cmd/*"))
        .payload(proto::encode(&command).unwrap())
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let reply = timeout(WAIT, replies.recv_async()).await.unwrap().unwrap();
    let ack: Ack = proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
    assert_eq!(ack.result, AckResult::Rejected, "{ack:?}");
    assert!(ack.reason.unwrap().contains("station id"));
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    agent.shut_down().await;
}

/// The message of the next failsafe event on `events`; fails with `otherwise` after 3 s.
async fn failsafe_within_3_s(
    events: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    otherwise: &str,
) -> String {
    let deadline = Instant::now() + Duration::from_secs(3);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let sample = timeout(left, events.recv_async())
            .await
            .unwrap_or_else(|_| panic!("{otherwise}"))
            .unwrap();
        let event: Event = proto::decode(&sample.payload().to_bytes()).unwrap();
        if event.kind == EventKind::Failsafe {
            return event.message;
        }
    }
}

/// `file` of this process's thread named `name` (`/proc/<tid>/`: `task/<tid>/` lacks
/// some, `timerslack_ns` among them), if it runs.
fn thread_file(name: &str, file: &str) -> Option<String> {
    for task in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if comm.trim_end() == name {
            let tid = task.file_name();
            return std::fs::read_to_string(std::path::Path::new("/proc").join(tid).join(file))
                .ok();
        }
    }
    None
}

/// The scheduling policy of this process's thread named `name`, if it runs.
fn thread_policy(name: &str) -> Option<u32> {
    vibrobot_tests::stats::scheduling_policy(&thread_file(name, "stat")?)
}

/// The control thread sleeps to each deadline rather than spinning to it; with the
/// kernel's default 50 µs timer slack those sleeps would wake late.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_control_thread_sleeps_with_a_one_microsecond_timer_slack() {
    use robot_agent::link::{self, AgentOptions};
    use robot_agent::sim_agent::sim_controller;
    let (controller, _sim) = sim_controller(Default::default()).unwrap();
    let session = vibrobot_tests::agent::session(None, None).await;
    let options = AgentOptions {
        namespace: "t-timer-slack".into(),
        ..AgentOptions::new("slack1")
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let agent = tokio::spawn(link::run(session.clone(), controller, options, async {
        let _ = stopped.await;
    }));
    let slack_ns = |text: String| text.trim().parse::<u64>().ok();
    let started = Instant::now();
    // The thread sets it first thing; give it the moment it needs.
    let slack = loop {
        let slack = thread_file("control-slack1", "timerslack_ns").and_then(slack_ns);
        if slack == Some(1_000) || started.elapsed() > WAIT {
            break slack;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(slack, Some(1_000), "the control thread's timer slack in ns");
    let own = std::fs::read_to_string("/proc/self/timerslack_ns").unwrap();
    assert_ne!(
        slack_ns(own),
        Some(1_000),
        "only the control thread's changes"
    );
    let _ = stop.send(());
    timeout(WAIT, agent).await.unwrap().unwrap().unwrap();
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_control_thread_runs_under_sched_fifo_when_asked_and_allowed() {
    use robot_agent::link::{self, realtime, AgentOptions};
    use robot_agent::sim_agent::sim_controller;
    // Whether this machine lets the process (root, CAP_SYS_NICE, RLIMIT_RTPRIO) do it.
    let allowed = std::thread::spawn(|| realtime::enter(10).is_ok())
        .join()
        .unwrap();
    let (controller, _sim) = sim_controller(Default::default()).unwrap();
    let session = vibrobot_tests::agent::session(None, None).await;
    let options = AgentOptions {
        namespace: "t-realtime".into(),
        realtime_priority: Some(10),
        ..AgentOptions::new("rt1")
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let agent = tokio::spawn(link::run(session.clone(), controller, options, async {
        let _ = stopped.await;
    }));
    let started = Instant::now();
    let policy = loop {
        if let Some(policy) = thread_policy("control-rt1") {
            break policy;
        }
        assert!(started.elapsed() < WAIT, "no control thread");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    const SCHED_OTHER: u32 = 0;
    const SCHED_FIFO: u32 = 1;
    // Allowed: FIFO; not allowed: the agent runs on at the normal priority.
    let expected = if allowed { SCHED_FIFO } else { SCHED_OTHER };
    // The thread sets its policy first thing; give it the moment it needs.
    let mut policy = policy;
    while policy != expected && started.elapsed() < WAIT {
        tokio::time::sleep(Duration::from_millis(20)).await;
        policy = thread_policy("control-rt1").unwrap_or(policy);
    }
    assert_eq!(policy, expected, "allowed: {allowed}");
    let _ = stop.send(());
    timeout(WAIT, agent).await.unwrap().unwrap().unwrap();
    session.close().await.unwrap();
}

/// `count` simulated robots for `link::run_robots`, ids `{prefix}1..`, in `namespace`.
fn simulated_fleet(
    count: u64,
    namespace: &str,
    prefix: &str,
) -> Vec<(
    robot_agent::control::Controller,
    robot_agent::link::AgentOptions,
)> {
    (1..=count)
        .map(|i| {
            let (controller, _sim) =
                robot_agent::sim_agent::sim_controller(Default::default()).unwrap();
            let options = robot_agent::link::AgentOptions {
                namespace: namespace.into(),
                ..robot_agent::link::AgentOptions::new(format!("{prefix}{i}"))
            };
            (controller, options)
        })
        .collect()
}

/// A fleet's pool takes `--realtime-priority` too: every thread of it runs under
/// `SCHED_FIFO` where the machine allows it (a thread that cannot keep up gives it up:
/// the scheduler's own tests).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_pool_runs_under_sched_fifo_when_asked_and_allowed() {
    use robot_agent::link::{self, realtime, Pools};
    let allowed = std::thread::spawn(|| realtime::enter(10).is_ok())
        .join()
        .unwrap();
    let session = vibrobot_tests::agent::session(None, None).await;
    let robots = simulated_fleet(4, "t-pool-realtime", "q");
    let pools = Pools {
        name: "rt-pool".into(),
        realtime_priority: Some(10),
        ..Pools::fleet(2)
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let fleet = tokio::spawn(link::run_robots(session.clone(), robots, pools, async {
        let _ = stopped.await;
    }));
    const SCHED_OTHER: u32 = 0;
    const SCHED_FIFO: u32 = 1;
    let expected = if allowed { SCHED_FIFO } else { SCHED_OTHER };
    let started = Instant::now();
    for thread in ["rt-pool-0", "rt-pool-1"] {
        let mut policy = thread_policy(thread);
        while policy != Some(expected) && started.elapsed() < WAIT {
            tokio::time::sleep(Duration::from_millis(20)).await;
            policy = thread_policy(thread);
        }
        assert_eq!(policy, Some(expected), "{thread}, allowed: {allowed}");
    }
    let _ = stop.send(());
    let stats = timeout(WAIT, fleet).await.unwrap().unwrap().unwrap();
    assert_eq!(stats.realtime_given_up, 0);
    session.close().await.unwrap();
}

/// A fleet's pool steps the robots due close together in one wake-up, early by up to
/// `FLEET_GATHER`: still once a period each, never more.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_pool_steps_each_robot_once_a_period() {
    use robot_agent::link::{self, AgentOptions, Pools};
    const ROBOTS: u64 = 40;
    let session = vibrobot_tests::agent::session(None, None).await;
    let robots = simulated_fleet(ROBOTS, "t-pool-period", "p");
    let period = AgentOptions::new("x").control_period;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let started = Instant::now();
    let fleet = tokio::spawn(link::run_robots(
        session.clone(),
        robots,
        Pools::fleet(2),
        async {
            let _ = stopped.await;
        },
    ));
    tokio::time::sleep(Duration::from_secs(1)).await;
    let _ = stop.send(());
    let stats = timeout(WAIT, fleet).await.unwrap().unwrap().unwrap();
    let periods = started.elapsed().as_secs_f64() / period.as_secs_f64();
    let most = ROBOTS * (periods.ceil() as u64 + 1);
    assert!(
        stats.ticks <= most,
        "{} ticks for {ROBOTS} robots in {periods:.0} periods (at most {most})",
        stats.ticks
    );
    // A loaded machine may skip periods; none stepping at all would be a broken pool.
    assert!(stats.ticks >= ROBOTS * 10, "{} ticks", stats.ticks);
    session.close().await.unwrap();
}

/// Holds `agent`'s simulator for `stall` (or until released) on a thread of its own,
/// and returns once the control loop waits for it (past the loop's next tick): until
/// then the loop ticks and answers nothing.
async fn hold_the_loop(agent: &Agent, stall: Duration) -> Held {
    let sim = agent.sim.clone();
    let (held, is_held) = std::sync::mpsc::channel();
    let (release, released) = std::sync::mpsc::channel::<()>();
    let thread = std::thread::spawn(move || {
        let _sim = sim.lock();
        held.send(()).unwrap();
        let _ = released.recv_timeout(stall);
    });
    is_held.recv().unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    Held { thread, release }
}

/// A control loop held up by [`hold_the_loop`].
struct Held {
    thread: std::thread::JoinHandle<()>,
    release: std::sync::mpsc::Sender<()>,
}

impl Held {
    /// Lets the loop go now, before the end of its stall.
    fn release(&self) {
        let _ = self.release.send(());
    }

    /// Waits for the end of the stall (or of the release).
    fn join(self) {
        self.thread.join().unwrap();
    }
}

/// Commands arriving faster than the robot answers them (here: its control loop held up
/// while a station sends 600) must not hold up the Zenoh thread that takes them in: the
/// station's heartbeats, on the same link, still land, so the robot does not fail safe,
/// and a stop gets through. Zenoh's default handler waited, once 256 were waiting, on
/// that thread; the heartbeats stopped landing and the robot failed safe.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn commands_faster_than_the_robot_answers_do_not_stall_its_link() {
    const STALL: Duration = Duration::from_millis(2500);
    let (agent, metrics) = Agent::start_metered("t-flood", "f1").await;
    let mut station = Station::connect(&agent, "t-flood", "gs").await;
    let events = station
        .session
        .declare_subscriber(keys::robot_events("t-flood", "f1"))
        .await
        .unwrap();
    assert_eq!(
        station.command_when_ready("f1", drive(0.5)).await.result,
        AckResult::Accepted
    );
    let holder = hold_the_loop(&agent, STALL).await;
    // Refused drives (speed 2), on the heartbeats' own session: none is a sign of life.
    let key = keys::robot_command("t-flood", "f1", "gs");
    let mut pending = Vec::new();
    for i in 0..600 {
        let command = proto::Command {
            command_id: 1000 + i,
            station_id: String::new(),
            kind: drive(2.0),
            sent_unix_ns: 0,
        };
        let replies = station
            .session
            .get(key.clone())
            .payload(proto::encode(&command).unwrap())
            .timeout(Duration::from_secs(30))
            .await
            .unwrap();
        pending.push(replies);
    }
    // A stop behind them is never one too many.
    let stop_behind = station
        .session
        .get(key.clone())
        .payload(
            proto::encode(&proto::Command {
                command_id: 5000,
                station_id: String::new(),
                kind: CommandKind::Stop,
                sent_unix_ns: 0,
            })
            .unwrap(),
        )
        .timeout(Duration::from_secs(30))
        .await
        .unwrap();
    tokio::task::spawn_blocking(move || holder.join())
        .await
        .unwrap();
    // A failsafe would come within a tick or two of the loop's return.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let stop = station.command("f1", CommandKind::Stop).await;
    assert_eq!(stop.result, AckResult::Accepted, "{stop:?}");
    let mut seen = Vec::new();
    while let Ok(Some(sample)) = events.try_recv() {
        let event: Event = proto::decode(&sample.payload().to_bytes()).unwrap();
        seen.push((event.kind, event.message));
    }
    assert!(
        !seen.iter().any(|(kind, _)| *kind == EventKind::Failsafe),
        "the heartbeats stopped landing: {seen:?}"
    );
    let reply = timeout(WAIT, stop_behind.recv_async())
        .await
        .unwrap()
        .unwrap();
    let ack: Ack = proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
    // Taken at once (the drives ahead of it are refused), it reached the loop while the
    // loop was still held: answered in time or not, the loop carries it out.
    assert_eq!(ack.command_id, 5000, "{ack:?}");
    assert!(
        ack.result == AckResult::Accepted
            || ack.reason.as_deref()
                == Some("the control loop did not answer in time: the stop is carried out as soon as it runs"),
        "{ack:?}"
    );
    let deadline = Instant::now() + WAIT;
    while agent.sim.lock().rotor_setpoint_hz() != 0.0 {
        assert!(Instant::now() < deadline, "the stop was not carried out");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // What the robot could not keep waiting was dropped unanswered: 256 wait, and a
    // few more are answered before the loop's tick reaches the simulator, or given up
    // on after 1 s, each freeing a place.
    let mut answered = 0;
    for replies in &pending {
        if let Ok(Ok(reply)) = timeout(WAIT, replies.recv_async()).await {
            let ack: Ack = proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
            assert_eq!(ack.result, AckResult::Rejected, "{ack:?}");
            answered += 1;
        }
    }
    assert!((256..400).contains(&answered), "{answered} of 600 answered");
    let samples = vibrobot_tests::exposition_samples(&metrics.encode().unwrap());
    assert_eq!(
        samples["vibrobot_agent_commands_dropped_total"],
        f64::from(600 - answered)
    );
    // Every answered command gave its place back: the robot takes commands again.
    let again = station.command("f1", drive(0.5)).await;
    assert_eq!(again.result, AckResult::Accepted, "{again:?}");
    let stop = station.command("f1", CommandKind::Stop).await;
    assert_eq!(stop.result, AckResult::Accepted, "{stop:?}");
    agent.shut_down().await;
}

/// A station beating far faster than its 10 Hz (here its id's beats from a second
/// session, as fast as Zenoh takes them) has its beats gated before they are decoded:
/// counted, the robot still hears its commander and takes a stop.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeats_far_faster_than_their_rate_are_dropped_and_counted() {
    let (agent, metrics) = Agent::start_metered("t-beats", "b1").await;
    let mut station = Station::connect(&agent, "t-beats", "gs").await;
    let events = station
        .session
        .declare_subscriber(keys::robot_events("t-beats", "b1"))
        .await
        .unwrap();
    assert_eq!(
        station.command_when_ready("b1", drive(0.5)).await.result,
        AckResult::Accepted
    );
    let flooder = vibrobot_tests::agent::session(None, Some(&agent.endpoint)).await;
    let beats = flooder
        .declare_publisher(keys::station_heartbeat("t-beats", "gs"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let started = Instant::now();
    for seq in 0..5000 {
        let beat = proto::Heartbeat {
            station_id: "gs".into(),
            seq,
            t_ns: 0,
        };
        beats.put(proto::encode(&beat).unwrap()).await.unwrap();
    }
    let flood_s = started.elapsed().as_secs_f64();
    // At most one beat of the station's id in 20 ms is taken (its own ten a second
    // among them), however many come; the count grows as the beats land.
    let dropped = || {
        vibrobot_tests::exposition_samples(&metrics.encode().unwrap())
            ["vibrobot_agent_heartbeats_dropped_total"]
    };
    let deadline = Instant::now() + WAIT;
    loop {
        let most_taken = 1.0 + started.elapsed().as_secs_f64() / 0.02;
        if dropped() >= 5000.0 - most_taken {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{} of 5000 beats sent in {flood_s:.2} s dropped",
            dropped()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stop = station.command("b1", CommandKind::Stop).await;
    assert_eq!(stop.result, AckResult::Accepted, "{stop:?}");
    let mut seen = Vec::new();
    while let Ok(Some(sample)) = events.try_recv() {
        let event: Event = proto::decode(&sample.payload().to_bytes()).unwrap();
        seen.push(event.kind);
    }
    assert!(!seen.contains(&EventKind::Failsafe), "{seen:?}");
    agent.shut_down().await;
}

/// A stop never waits for the drives queued ahead of it: those that its robot has not
/// begun on when the stop comes are refused, not carried out after it or before it.
/// Until 2026-12-24 each was carried out in turn, the stop last (here, with the control
/// loop held up, one drive a second).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn drives_queued_ahead_of_a_stop_are_not_carried_out() {
    // The loop is let go once the drives are answered, so the stop, handed to the loop
    // after them, meets a running loop. (A stall of fixed length lost the race on a
    // loaded machine: the robot's task took in all eleven only after they had come, the
    // stop went to the held loop at once and waited out its 1 s there.) The cap only
    // bounds the test if the drives are not answered, as before the stop came first.
    const MOST: Duration = Duration::from_secs(15);
    let agent = Agent::start("t-ahead", "a1").await;
    let mut station = Station::connect(&agent, "t-ahead", "gs").await;
    assert_eq!(
        station.command_when_ready("a1", drive(0.5)).await.result,
        AckResult::Accepted
    );
    let holder = hold_the_loop(&agent, MOST).await;
    let key = keys::robot_command("t-ahead", "a1", "gs");
    let send = |id: u64, kind: CommandKind| {
        let command = proto::Command {
            command_id: id,
            station_id: String::new(),
            kind,
            sent_unix_ns: 0,
        };
        let session = station.session.clone();
        let key = key.clone();
        async move {
            session
                .get(key)
                .payload(proto::encode(&command).unwrap())
                .timeout(Duration::from_secs(30))
                .await
                .unwrap()
        }
    };
    let mut drives = Vec::new();
    for id in 100..110 {
        drives.push(send(id, drive(1.0)).await);
    }
    let stop = send(200, CommandKind::Stop).await;
    let ack_of = |replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>| async move {
        let reply = timeout(WAIT, replies.recv_async()).await.unwrap().unwrap();
        proto::decode::<Ack>(&reply.result().unwrap().payload().to_bytes()).unwrap()
    };
    let mut acks = Vec::new();
    for replies in drives {
        acks.push(ack_of(replies).await);
    }
    holder.release();
    let stop = ack_of(stop).await;
    assert_eq!(
        (stop.command_id, stop.result),
        (200, AckResult::Accepted),
        "{stop:?}"
    );
    // The first was in hand when the loop stalled, unless the stop had come before the
    // robot's task took it; every later one waited behind the stop. None moved the robot.
    for ack in &acks[1..] {
        assert_eq!(ack.result, AckResult::Rejected, "{ack:?}");
        assert_eq!(ack.refusal, Some(proto::Refusal::Stale), "{ack:?}");
        assert!(
            ack.reason.as_deref().unwrap().contains("a stop sent after"),
            "{ack:?}"
        );
    }
    assert_eq!(acks[0].result, AckResult::Rejected, "{:?}", acks[0]);
    tokio::task::spawn_blocking(move || holder.join())
        .await
        .unwrap();
    // The stop had the last word: the motor is off, and stays off.
    let deadline = Instant::now() + WAIT;
    while agent.sim.lock().rotor_setpoint_hz() != 0.0 {
        assert!(Instant::now() < deadline, "the motor never stopped");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    agent.shut_down().await;
}

/// A drive its robot did not answer in time is reported as not carried out, and so it
/// must not be carried out later. Until 2026-12-24 it stayed queued for the control loop,
/// which, once it ran again, set off the robot the station had been told stayed put.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_drive_reported_as_not_answered_in_time_is_not_carried_out_later() {
    let agent = Agent::start("t-late", "l1").await;
    let mut station = Station::connect(&agent, "t-late", "gs").await;
    assert_eq!(
        station
            .command_when_ready("l1", CommandKind::Stop)
            .await
            .result,
        AckResult::Accepted
    );
    // Held until the drive is answered, however slowly the robot's task takes it up.
    let holder = hold_the_loop(&agent, Duration::from_secs(15)).await;
    let ack = station.command("l1", drive(1.0)).await;
    holder.release();
    assert_eq!(ack.result, AckResult::Rejected, "{ack:?}");
    assert!(
        ack.reason.as_deref().unwrap().contains("not carried out"),
        "{ack:?}"
    );
    tokio::task::spawn_blocking(move || holder.join())
        .await
        .unwrap();
    // The loop runs again; the robot stays put.
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(agent.sim.lock().rotor_setpoint_hz(), 0.0);
    let states = station
        .session
        .declare_subscriber(keys::robot_state("t-late", "l1"))
        .await
        .unwrap();
    let sample = timeout(WAIT, states.recv_async()).await.unwrap().unwrap();
    let state: State = proto::decode(&sample.payload().to_bytes()).unwrap();
    assert_eq!(state.mode, Mode::Idle, "{state:?}");
    // A stop late in the same way is still carried out (covered with a flood above).
    agent.shut_down().await;
}
