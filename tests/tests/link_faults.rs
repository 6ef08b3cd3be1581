//! Agent and station over a fault-injecting relay (the only path between them): stalls
//! shorter than the failsafe timeout change nothing, longer ones stop the robot in time,
//! telemetry comes back with the link, a command the station gave up on is never
//! carried out late, and a hundred cuts leak nothing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use fleet_link::loopback::{loopback_config, loopback_session};
use ground_station::server::{self, StationHandle, StationOptions};
use robot_agent::sim_agent::SimAgent;
use sim_backend::SimConfig;
use std::time::{Duration, Instant};
use vibrobot_tests::relay::Relay;

const TOKEN: &str = "link-fault-token-0123456789";
const WAIT: Duration = Duration::from_secs(15);
const FAILSAFE: Duration = Duration::from_millis(500);

struct Link {
    relay: Relay,
    agent: SimAgent,
    station: StationHandle,
    base: String,
    http: reqwest::Client,
    _stop: tokio::sync::oneshot::Sender<()>,
}

async fn start(ns: &str) -> Link {
    let agent_port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let agent_endpoint = format!("tcp/127.0.0.1:{agent_port}");
    let agent_session = loopback_session(Some(&agent_endpoint), None).await.unwrap();
    let agent = SimAgent::spawn_on(agent_session, ns, "r1", SimConfig::default()).unwrap();
    let relay = Relay::start(([127, 0, 0, 1], agent_port).into())
        .await
        .unwrap();
    // The station listens nowhere and learns no other path: the relay is the link.
    let mut config = loopback_config(None, Some(&relay.endpoint())).unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config
        .insert_json5("scouting/gossip/enabled", "false")
        .unwrap();
    let session = zenoh::open(config).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let options = StationOptions {
        namespace: ns.to_owned(),
        ..StationOptions::new("gs-link", TOKEN)
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let (ready, handle) = tokio::sync::oneshot::channel();
    tokio::spawn(server::run(
        listener,
        session,
        options,
        async {
            let _ = stopped.await;
        },
        Some(ready),
    ));
    let station = tokio::time::timeout(WAIT, handle).await.unwrap().unwrap();
    let link = Link {
        base: format!("http://{}/api/v1", station.local_addr),
        relay,
        agent,
        station,
        http: reqwest::Client::new(),
        _stop: stop,
    };
    let deadline = Instant::now() + WAIT;
    while link.station.fleet.online("r1") != Some(true) {
        assert!(Instant::now() < deadline, "r1 never came online");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    link
}

impl Link {
    async fn command(&self, body: &str) -> reqwest::StatusCode {
        self.http
            .post(format!("{}/robots/r1/command", self.base))
            .bearer_auth(TOKEN)
            .body(body.to_owned())
            .send()
            .await
            .unwrap()
            .status()
    }

    fn setpoint(&self) -> f64 {
        self.agent.sim.lock().rotor_setpoint_hz()
    }

    async fn drive(&self) {
        let deadline = Instant::now() + WAIT;
        while self.command(r#"{"direction":"forward","speed":0.6}"#).await != 200 {
            assert!(Instant::now() < deadline, "r1 never took a command");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        while self.setpoint() == 0.0 {
            assert!(Instant::now() < deadline, "r1 never started its motor");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    fn mode(&self) -> String {
        self.station
            .fleet
            .get("r1")
            .and_then(|r| r.state)
            .map(|s| format!("{:?}", s.mode).to_lowercase())
            .unwrap_or_default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn stalls_failsafe_only_past_the_timeout_and_nothing_is_replayed() {
    let link = start("t-link-stall").await;
    link.drive().await;
    tokio::time::sleep(Duration::from_secs(1)).await;

    // 300 ms: shorter than the failsafe timeout, so the robot keeps driving.
    link.relay.stall(true);
    let stalled = Instant::now();
    while stalled.elapsed() < Duration::from_millis(300) {
        assert!(link.setpoint() > 0.0, "failsafe during a 300 ms stall");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    link.relay.stall(false);
    let back = Instant::now();
    while back.elapsed() < Duration::from_millis(700) {
        assert!(link.setpoint() > 0.0, "failsafe after a 300 ms stall");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }

    // 2 s: the robot stops within the timeout (+50 ms) of the stall's start.
    link.relay.stall(true);
    let stalled = Instant::now();
    while link.setpoint() > 0.0 {
        assert!(
            stalled.elapsed() < Duration::from_secs(2),
            "no failsafe in 2 s"
        );
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let stopped_after = stalled.elapsed();
    eprintln!("failsafe {} ms into the stall", stopped_after.as_millis());
    assert!(
        stopped_after <= FAILSAFE + Duration::from_millis(50),
        "{} ms",
        stopped_after.as_millis()
    );
    // A command sent into the stall: the station gives up on it (504) ...
    let status = link.command(r#"{"direction":"forward","speed":0.9}"#).await;
    assert_eq!(status, 504);
    while stalled.elapsed() < Duration::from_secs(2) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    link.relay.stall(false);
    let back = Instant::now();
    // ... and the robot never carries it out when it finally arrives.
    let mut telemetry_back = None;
    while back.elapsed() < Duration::from_secs(2) {
        assert_eq!(link.setpoint(), 0.0, "a stale command drove the robot");
        if telemetry_back.is_none() && link.mode() == "failsafe" {
            telemetry_back = Some(back.elapsed());
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let telemetry_back = telemetry_back.expect("no telemetry within 2 s of the link's return");
    eprintln!(
        "telemetry back {} ms after the link",
        telemetry_back.as_millis()
    );
    // The operator drives again as usual.
    link.drive().await;
}

#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_hundred_cuts_leave_memory_flat_and_the_link_usable() {
    let link = start("t-link-cuts").await;
    link.drive().await;
    // Each cut falls on an established link: wait until states flow again after it.
    let cut_and_wait = |rounds: usize| {
        let link = &link;
        async move {
            for _ in 0..rounds {
                link.relay.cut();
                let states = link.station.fleet.states_received("r1");
                let deadline = Instant::now() + WAIT;
                while link.station.fleet.states_received("r1") < states + 3 {
                    assert!(Instant::now() < deadline, "no states after a cut");
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
            }
        }
    };
    cut_and_wait(10).await;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let warm = vibrobot_tests::stats::memory_mib("self", "VmRSS:").unwrap();
    cut_and_wait(100).await;
    tokio::time::sleep(Duration::from_secs(1)).await;
    let after = vibrobot_tests::stats::memory_mib("self", "VmRSS:").unwrap();
    eprintln!("RSS after 10 cuts {warm:.1} MiB, after 110 {after:.1} MiB");
    assert!(
        after - warm < 24.0,
        "{warm:.1} -> {after:.1} MiB over 100 cuts"
    );
    // Still a working link: the station sees r1 and can drive it.
    link.drive().await;
}
