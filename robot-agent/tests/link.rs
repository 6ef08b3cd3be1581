//! The agent on real Zenoh sessions over loopback TCP, multicast scouting off.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proto::{
    keys, Ack, AckResult, Command, CommandKind, Direction, Event, EventKind, Heartbeat, Mode, State,
};
use robot_agent::backend::{SimBackend, SimHandle};
use robot_agent::control::{Controller, ControllerConfig};
use robot_agent::link::{self, AgentOptions, LoopStats, ZenohArgs, ZenohMode};
use sim_backend::{SimConfig, Simulator};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio::time::timeout;

const WAIT: Duration = Duration::from_secs(10);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn session(listen: Option<&str>, connect: Option<&str>) -> zenoh::Session {
    let args = ZenohArgs {
        mode: Some(ZenohMode::Peer),
        listen: listen.into_iter().map(str::to_owned).collect(),
        connect: connect.into_iter().map(str::to_owned).collect(),
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    timeout(WAIT, zenoh::open(args.to_config().unwrap()))
        .await
        .unwrap()
        .unwrap()
}

struct Agent {
    endpoint: String,
    sim: SimHandle,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<LoopStats, link::LinkError>>,
}

impl Agent {
    async fn start(ns: &str, id: &str) -> Agent {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let session = session(Some(&endpoint), None).await;
        let config = SimConfig::default();
        let controller_config =
            ControllerConfig::for_robot(&config.robot, &config.motor, &config.sensors);
        let backend = SimBackend::new(Simulator::new(config).unwrap());
        let sim = backend.handle();
        let controller = Controller::new(Box::new(backend), controller_config);
        let options = AgentOptions {
            namespace: ns.to_owned(),
            ..AgentOptions::new(id)
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let result = link::run(session.clone(), controller, options, async {
                let _ = stopped.await;
            })
            .await;
            let _ = session.close().await;
            result
        });
        Agent {
            endpoint,
            sim,
            stop: Some(stop),
            task,
        }
    }

    async fn shut_down(mut self) -> LoopStats {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        timeout(WAIT, self.task).await.unwrap().unwrap().unwrap()
    }
}

/// A minimal ground station: sends commands and heartbeats.
struct Station {
    session: zenoh::Session,
    ns: String,
    id: String,
    beating: Arc<AtomicBool>,
    next_command_id: u64,
}

impl Station {
    async fn connect(agent: &Agent, ns: &str, id: &str) -> Station {
        let session = session(None, Some(&agent.endpoint)).await;
        let beating = Arc::new(AtomicBool::new(true));
        let (s, flag, ns_owned, id_owned) = (
            session.clone(),
            beating.clone(),
            ns.to_owned(),
            id.to_owned(),
        );
        tokio::spawn(async move {
            let key = keys::station_heartbeat(&ns_owned, &id_owned);
            let publisher = s.declare_publisher(key).await.unwrap();
            let mut seq = 0;
            loop {
                if flag.load(Ordering::SeqCst) {
                    let beat = Heartbeat {
                        station_id: id_owned.clone(),
                        seq,
                        t_ns: 0,
                    };
                    if publisher.put(proto::encode(&beat).unwrap()).await.is_err() {
                        return;
                    }
                    seq += 1;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        Station {
            session,
            ns: ns.to_owned(),
            id: id.to_owned(),
            beating,
            next_command_id: 1,
        }
    }

    async fn send_raw(&self, robot: &str, payload: Vec<u8>) -> Ack {
        let replies = self
            .session
            .get(keys::robot_command(&self.ns, robot))
            .payload(payload)
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        let reply = timeout(WAIT, replies.recv_async()).await.unwrap().unwrap();
        proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap()
    }

    async fn command(&mut self, robot: &str, kind: CommandKind) -> Ack {
        let command = Command {
            command_id: self.next_command_id,
            station_id: self.id.clone(),
            kind,
        };
        self.next_command_id += 1;
        let ack = self.send_raw(robot, proto::encode(&command).unwrap()).await;
        assert_eq!(ack.command_id, command.command_id);
        ack
    }

    /// Sends commands until the agent's queryable answers (the link may still be forming).
    async fn command_when_ready(&mut self, robot: &str, kind: CommandKind) -> Ack {
        let deadline = Instant::now() + WAIT;
        loop {
            let command = Command {
                command_id: self.next_command_id,
                station_id: self.id.clone(),
                kind,
            };
            self.next_command_id += 1;
            let replies = self
                .session
                .get(keys::robot_command(&self.ns, robot))
                .payload(proto::encode(&command).unwrap())
                .timeout(Duration::from_millis(500))
                .await
                .unwrap();
            if let Ok(reply) = replies.recv_async().await {
                return proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
            }
            assert!(Instant::now() < deadline, "agent never answered");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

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
