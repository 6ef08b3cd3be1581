//! `POST /fleet/stop`: every online robot stopped by one request, never rate-limited,
//! and however many requests come, one round of stops out at a time.

use reqwest::StatusCode;
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use vibrobot_tests::station::{post, Heard, Rig, WAIT};

const FORWARD: &str = r#"{"direction":"forward","speed":0.8}"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_request_stops_every_online_robot_and_says_which_did_not_answer() {
    let mut rig = Rig::start_with("t-fleet-stop", 3, |o| {
        // Even past every command the buckets allow, the fleet's stop goes. The token's
        // bucket is the one emptied: a client's pool may open a second connection, with
        // a bucket of its own, when the first is not back from its last answer yet (it
        // did, under load, and the fourth drive was taken).
        o.command_burst = 3.0;
        o.commands_per_s = 0.001;
        o.token_command_burst = 3.0;
        o.token_commands_per_s = 0.001;
    })
    .await;
    for id in ["r1", "r2", "r3"] {
        let (status, body) = post(
            &rig.http,
            &rig.url(&format!("/robots/{id}/command")),
            FORWARD,
        )
        .await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
    let (status, _) = post(&rig.http, &rig.url("/robots/r1/command"), FORWARD).await;
    assert_eq!(
        status,
        StatusCode::TOO_MANY_REQUESTS,
        "the buckets are empty"
    );
    // r3 leaves: it is not online, so no stop is sent to it.
    rig.agents.pop().unwrap().stop().await;
    vibrobot_tests::station::wait_until("r3 offline", WAIT, || {
        rig.station.handle.fleet.online("r3") == Some(false)
    })
    .await;
    // A robot whose link fails: online, but it never acks.
    let heard = Heard::default();
    let (silent, answering) = rig.slow_robot("r9", heard.clone()).await;
    answering.abort();
    // A robot that refuses the stop.
    let (_refusing, refusing) = rig.refusing_robot("r8", "not today").await;
    for agent in &rig.agents {
        let deadline = Instant::now() + WAIT;
        while agent.sim.lock().rotor_setpoint_hz() == 0.0 {
            assert!(Instant::now() < deadline, "{} never drove", agent.id);
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    let (status, stopped) = post(&rig.http, &rig.url("/fleet/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{stopped}");
    assert_eq!(stopped["robots"], 4, "{stopped}");
    assert_eq!(stopped["stopped"], json!(["r1", "r2"]), "{stopped}");
    assert_eq!(stopped["failed"]["r9"]["code"], "no_ack", "{stopped}");
    let refused = json!({"code": "rejected", "message": "not today"});
    assert_eq!(stopped["failed"]["r8"], refused, "{stopped}");
    // Acked means applied at the robot's next tick: the motor's set-point is 0 then.
    for agent in &rig.agents {
        let deadline = Instant::now() + Duration::from_secs(1);
        while agent.sim.lock().rotor_setpoint_hz() != 0.0 {
            assert!(Instant::now() < deadline, "{} drives on", agent.id);
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    // The next request is answered by a round of its own, not the last one's outcome:
    // r9 has left since.
    drop(silent);
    vibrobot_tests::station::wait_until("r9 offline", WAIT, || {
        rig.station.handle.fleet.online("r9") == Some(false)
    })
    .await;
    let (status, again) = post(&rig.http, &rig.url("/fleet/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{again}");
    assert_eq!(again["robots"], 3, "{again}");
    assert_eq!(again["stopped"], json!(["r1", "r2"]), "{again}");
    assert_eq!(again["failed"], json!({ "r8": refused }), "{again}");
    refusing.abort();
}

/// Twenty operators press the fleet's stop at once, over a slow link: every one is
/// answered with a round that began after they asked, and the robots hear two rounds
/// (the first, and one for all who asked while it was out), not twenty.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn requests_during_a_round_share_the_next_one() {
    const ROBOTS: usize = 30;
    let rig = Rig::start("t-fleet-stop-fold", 0).await;
    let heard = Heard::default();
    let mut robots = Vec::new();
    for i in 1..=ROBOTS {
        robots.push(rig.slow_robot(&format!("r{i}"), heard.clone()).await);
    }
    let url = rig.url("/fleet/stop");
    let started = Instant::now();
    let (status, first) = {
        let first = post(&rig.http, &url, "");
        // The others ask while the first round waits for its acks (300 ms).
        let later = async {
            tokio::time::sleep(Duration::from_millis(100)).await;
            let requests = (0..19).map(|_| post(&rig.http, &url, ""));
            futures_util::future::join_all(requests).await
        };
        let (first, later) = tokio::join!(first, later);
        for (status, body) in &later {
            assert_eq!(*status, StatusCode::OK, "{body}");
            assert_eq!(body["stopped"].as_array().unwrap().len(), ROBOTS, "{body}");
        }
        first
    };
    assert_eq!(status, StatusCode::OK, "{first}");
    let stopped: Vec<Value> = (1..=ROBOTS).map(|i| json!(format!("r{i}"))).collect();
    let mut sorted = stopped.clone();
    sorted.sort_by(|a, b| a.as_str().cmp(&b.as_str()));
    assert_eq!(first["stopped"], Value::Array(sorted), "{first}");
    let heard = heard.lock().unwrap().clone();
    assert!(
        heard.iter().all(|k| *k == proto::CommandKind::Stop),
        "{heard:?}"
    );
    assert_eq!(heard.len(), 2 * ROBOTS, "two rounds of {ROBOTS} stops");
    // Two rounds of 300 ms acks, one after the other.
    assert!(started.elapsed() >= Duration::from_millis(600));
    for (_, answering) in robots {
        answering.abort();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_live_robot_whose_id_looks_replayed_is_stopped_with_the_fleet() {
    // The agent refuses such an id now; one from before it (or any peer the ACL lets
    // announce it) is still a robot online, and the fleet's stop is for every one.
    let rig = Rig::start("t-fleet-stop-prefix", 1).await;
    let agent = robot_agent::sim_agent::SimAgent::spawn(
        &rig.hub_endpoint,
        &rig.ns,
        "replay.live",
        sim_backend::SimConfig::default(),
    )
    .await
    .unwrap();
    rig.station.wait_online("replay.live").await;
    let (status, body) = post(&rig.http, &rig.url("/robots/replay.live/command"), FORWARD).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let deadline = Instant::now() + WAIT;
    while agent.sim.lock().rotor_setpoint_hz() == 0.0 {
        assert!(Instant::now() < deadline, "replay.live never drove");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let (status, stopped) = post(&rig.http, &rig.url("/fleet/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{stopped}");
    assert_eq!(
        stopped["stopped"],
        json!(["r1", "replay.live"]),
        "{stopped}"
    );
    // Acked means applied at the robot's next tick.
    let deadline = Instant::now() + Duration::from_secs(1);
    while agent.sim.lock().rotor_setpoint_hz() != 0.0 {
        assert!(Instant::now() < deadline, "replay.live drives on");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}
