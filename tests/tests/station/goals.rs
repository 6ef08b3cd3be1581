//! Goals and travel limits through the station: REST and WebSocket bodies with
//! `until`, the state that shows the goal, the event that says it was reached, the
//! fence's 422 and `POST /robots/{id}/zero`, against a real agent link in real time.

use futures_util::{SinkExt, StreamExt};
use robot_agent::control::TravelLimits;
use robot_agent::link::{self, AgentOptions};
use robot_agent::sim_agent::sim_controller;
use serde_json::Value;
use sim_backend::SimConfig;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{post, Rig, TOKEN};

const WAIT: Duration = Duration::from_secs(20);

async fn get_json(rig: &Rig, path: &str) -> Value {
    rig.http
        .get(rig.url(path))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

async fn robot(rig: &Rig, id: &str) -> Value {
    get_json(rig, &format!("/robots/{id}")).await
}

async fn events(rig: &Rig, id: &str) -> Vec<Value> {
    serde_json::from_value(get_json(rig, &format!("/robots/{id}/events")).await).unwrap()
}

/// Polls until `done` holds for the robot's view, or panics after [`WAIT`].
async fn wait_for(rig: &Rig, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + WAIT;
    loop {
        let view = robot(rig, id).await;
        if done(&view) {
            return view;
        }
        assert!(Instant::now() < deadline, "{what}: last seen {view}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_distance_goal_over_rest_shows_in_the_state_and_ends_with_an_event() {
    let rig = Rig::start("t-goal-rest", 1).await;
    let (status, ack) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":1.0,"until":{"distance_m":0.05}}"#,
    )
    .await;
    assert_eq!(status, 200, "{ack}");
    assert_eq!(ack["result"], "accepted");
    let driving = wait_for(&rig, "r1", "the goal in the state", |v| {
        v["state"]["goal"]["distance_m"] == 0.05
    })
    .await;
    // What is left is about the goal (a start may slip back a little first).
    let remaining = driving["state"]["goal_remaining"].as_f64().unwrap();
    assert!(remaining > 0.0 && remaining < 0.06, "{remaining}");
    let stopped = wait_for(&rig, "r1", "the goal reached", |v| {
        v["state"]["goal"].is_null() && v["state"]["speed_setpoint"] == 0.0
    })
    .await;
    let position = stopped["state"]["position_m"].as_f64().unwrap();
    assert!(position > 0.02, "stopped at {position} m");
    wait_for_event(&rig, "r1", "goal_reached").await;
    let reached: Vec<Value> = events(&rig, "r1")
        .await
        .into_iter()
        .filter(|e| e["kind"] == "goal_reached")
        .collect();
    assert_eq!(reached.len(), 1, "{reached:?}");
    // Out of range at the station, before anything is sent.
    let (status, body) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":1.0,"until":{"duration_s":0}}"#,
    )
    .await;
    assert_eq!(status, 422);
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("until.duration_s:"),
        "{body}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_duration_goal_over_the_websocket_is_acked_and_stops_the_robot() {
    let rig = Rig::start("t-goal-ws", 1).await;
    let mut socket = rig.websocket("/robots/r1/ws").await;
    let command =
        r#"{"type":"command","direction":"forward","speed":0.8,"until":{"duration_s":0.5}}"#;
    socket.send(Message::Text(command.into())).await.unwrap();
    let deadline = Instant::now() + WAIT;
    let mut acked = false;
    while !acked {
        assert!(Instant::now() < deadline, "no ack");
        let message = tokio::time::timeout(WAIT, socket.next()).await.unwrap();
        if let Some(Ok(Message::Text(text))) = message {
            let v: Value = serde_json::from_str(&text).unwrap();
            if v["type"] == "ack" {
                assert_eq!(v["result"], "accepted", "{v}");
                acked = true;
            }
        }
    }
    wait_for(&rig, "r1", "the timed drive under way", |v| {
        v["state"]["goal"]["duration_s"] == 0.5
    })
    .await;
    wait_for(&rig, "r1", "the timed drive over", |v| {
        v["state"]["speed_setpoint"] == 0.0 && v["state"]["goal"].is_null()
    })
    .await;
    wait_for_event(&rig, "r1", "goal_reached").await;
}

async fn wait_for_event(rig: &Rig, id: &str, kind: &str) {
    let deadline = Instant::now() + WAIT;
    while !events(rig, id).await.iter().any(|e| e["kind"] == kind) {
        assert!(Instant::now() < deadline, "no {kind} event");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_fence_is_a_422_beyond_it_and_zero_moves_it() {
    let rig = Rig::start("t-fence", 0).await;
    // An agent with a fence 3 cm ahead and 3 cm behind.
    let session = vibrobot_tests::agent::session(None, Some(&rig.hub_endpoint)).await;
    let (mut controller, _sim) = sim_controller(SimConfig::default()).unwrap();
    controller.set_travel_limits(Some(TravelLimits::new(-0.03, 0.03).unwrap()));
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let agent = tokio::spawn(link::run(
        session,
        controller,
        AgentOptions {
            namespace: rig.ns.clone(),
            ..AgentOptions::new("fenced")
        },
        async {
            let _ = stopped.await;
        },
    ));
    rig.station.wait_online("fenced").await;
    let forward = r#"{"direction":"forward","speed":1.0}"#;
    let (status, ack) = post(&rig.http, &rig.url("/robots/fenced/command"), forward).await;
    assert_eq!(status, 200, "{ack}");
    wait_for(&rig, "fenced", "the stop at the fence", |v| {
        v["state"]["speed_setpoint"] == 0.0 && v["state"]["position_m"].as_f64() > Some(0.01)
    })
    .await;
    wait_for_event(&rig, "fenced", "travel_limit").await;
    let (status, body) = post(&rig.http, &rig.url("/robots/fenced/command"), forward).await;
    assert_eq!(status, 422, "{body}");
    assert_eq!(body["error"]["code"], "outside_travel_limits");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.contains("upper travel limit"), "{body}");
    // Words for a person; the code is said once, in its own field.
    assert!(!message.contains("outside_travel_limits"), "{body}");
    // A goal back inside is fine; one past the lower limit is not.
    let (status, _) = post(
        &rig.http,
        &rig.url("/robots/fenced/command"),
        r#"{"direction":"reverse","speed":1.0,"until":{"distance_m":0.5}}"#,
    )
    .await;
    assert_eq!(status, 422);
    // Zero here: forward is open again.
    let (status, ack) = post(&rig.http, &rig.url("/robots/fenced/zero"), "").await;
    assert_eq!(status, 200, "{ack}");
    assert_eq!(ack["result"], "accepted");
    wait_for(&rig, "fenced", "position 0 after zero", |v| {
        v["state"]["position_m"]
            .as_f64()
            .is_some_and(|p| p.abs() < 0.005)
    })
    .await;
    let (status, ack) = post(&rig.http, &rig.url("/robots/fenced/command"), forward).await;
    assert_eq!(status, 200, "{ack}");
    assert_eq!(ack["result"], "accepted");
    let _ = stop.send(());
    agent.await.unwrap().unwrap();
}
