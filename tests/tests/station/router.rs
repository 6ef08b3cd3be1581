//! A site router between the fleet and its stations: two stations and three agents in
//! client mode; the router goes away and comes back.

use fleet_link::loopback::free_loopback_endpoint;
use proto::Mode;
use robot_agent::sim_agent::SimAgent;
use sim_backend::SimConfig;
use std::time::{Duration, Instant};
use vibrobot_tests::station::*;

fn mode_of(station: &TestStation, robot: &str) -> Option<Mode> {
    station
        .handle
        .fleet
        .get(robot)
        .and_then(|view| view.state)
        .map(|state| state.mode)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_fleet_survives_a_router_restart_without_replaying_commands() {
    let ns = "router-restart";
    let endpoint = free_loopback_endpoint().unwrap();
    let router = start_router(&endpoint, |_| {}, None).await;
    let mut agents = Vec::new();
    for id in ["r1", "r2", "r3"] {
        let session = client_session(&endpoint, |_| {}).await.unwrap();
        agents.push(SimAgent::spawn_on(session, ns, id, SimConfig::default()).unwrap());
    }
    let station_a = TestStation::start_on(
        client_session(&endpoint, |_| {}).await.unwrap(),
        ns,
        "gs-a",
        |_| {},
    )
    .await;
    let station_b = TestStation::start_on(
        client_session(&endpoint, |_| {}).await.unwrap(),
        ns,
        "gs-b",
        |_| {},
    )
    .await;
    for station in [&station_a, &station_b] {
        for id in ["r1", "r2", "r3"] {
            station.wait_online(id).await;
        }
    }
    let http = reqwest::Client::new();
    let forward = r#"{"direction":"forward","speed":0.8}"#;
    let (status, ack) = post(
        &http,
        &format!("{}/robots/r1/command", station_a.base),
        forward,
    )
    .await;
    assert_eq!(status, 200, "{ack}");
    assert_eq!(ack["result"], "accepted");
    let (status, ack) = post(
        &http,
        &format!("{}/robots/r2/command", station_b.base),
        forward,
    )
    .await;
    assert_eq!(status, 200, "{ack}");
    // Each station sees the robot the other one drives.
    wait_until("r1 driving, seen by gs-b", WAIT, || {
        station_b
            .handle
            .fleet
            .get("r1")
            .and_then(|v| v.state)
            .is_some_and(|s| s.drive_freq_hz > 5.0)
    })
    .await;
    wait_until("r2 driving, seen by gs-a", WAIT, || {
        station_a
            .handle
            .fleet
            .get("r2")
            .and_then(|v| v.state)
            .is_some_and(|s| s.drive_freq_hz > 5.0)
    })
    .await;

    let (status, network) = get(&http, &format!("{}/network", station_a.base)).await;
    assert_eq!(status, 200, "{network}");
    let router_zid = router.zid().to_string();
    assert_eq!(
        network["routers"],
        serde_json::json!([router_zid]),
        "{network}"
    );
    assert_eq!(network["station_id"], "gs-a");

    router.close().await.unwrap();
    let lost = Instant::now();
    // No heartbeat reaches the robots: both commanded ones stop their motors on their own.
    wait_until(
        "r1 and r2 stop without the router",
        Duration::from_secs(5),
        || {
            agents[0].sim.lock().rotor_setpoint_hz() == 0.0
                && agents[1].sim.lock().rotor_setpoint_hz() == 0.0
        },
    )
    .await;
    let stopped_after = lost.elapsed();
    assert!(
        stopped_after >= Duration::from_millis(300),
        "stopped after {stopped_after:?}, before the failsafe timeout"
    );
    // A command given while the router is down fails now and must never run later.
    let (status, body) = post(
        &http,
        &format!("{}/robots/r3/command", station_a.base),
        forward,
    )
    .await;
    assert!(status == 503 || status == 504, "{status} {body}");
    let received = || -> Vec<u64> {
        ["r1", "r2", "r3"]
            .iter()
            .map(|id| station_a.handle.fleet.states_received(id))
            .collect()
    };
    let received_before = received();
    let (_, network) = get(&http, &format!("{}/network", station_a.base)).await;
    assert_eq!(network["routers"], serde_json::json!([]), "{network}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        received(),
        received_before,
        "telemetry flowed without a router"
    );

    let back = Instant::now();
    let router = start_router(&endpoint, |_| {}, None).await;
    wait_until(
        "telemetry of all three robots at both stations again",
        Duration::from_secs(5),
        || {
            ["r1", "r2", "r3"].iter().enumerate().all(|(i, id)| {
                station_a.handle.fleet.states_received(id) > received_before[i] + 5
                    && station_b.handle.fleet.online(id) == Some(true)
            })
        },
    )
    .await;
    let resumed_after = back.elapsed();
    let (_, network) = get(&http, &format!("{}/network", station_b.base)).await;
    assert_eq!(
        network["routers"],
        serde_json::json!([router.zid().to_string()]),
        "{network}"
    );
    for station in [&station_a, &station_b] {
        for id in ["r1", "r2"] {
            assert_eq!(mode_of(station, id), Some(Mode::Failsafe), "{id}");
        }
    }
    // Two more seconds: nothing that was asked before or during the outage starts a motor.
    let settle = Instant::now() + Duration::from_secs(2);
    while Instant::now() < settle {
        for (agent, id) in agents.iter().zip(["r1", "r2", "r3"]) {
            assert_eq!(
                agent.sim.lock().rotor_setpoint_hz(),
                0.0,
                "{id} restarted by an old command"
            );
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // A new command works through the new router.
    let (status, ack) = post(
        &http,
        &format!("{}/robots/r3/command", station_b.base),
        forward,
    )
    .await;
    assert_eq!(status, 200, "{ack}");
    wait_until("r3 driving after the restart", WAIT, || {
        agents[2].sim.lock().rotor_setpoint_hz() > 5.0
    })
    .await;
    eprintln!("failsafe {stopped_after:?} after the router went; telemetry back {resumed_after:?} after it returned");

    station_a.kill().await;
    station_b.kill().await;
    for agent in agents {
        agent.stop().await;
    }
    router.close().await.unwrap();
}
