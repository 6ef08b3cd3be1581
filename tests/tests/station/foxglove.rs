//! Foxglove live: the station speaks the Foxglove WebSocket protocol to a protocol
//! client, as Foxglove does: handshake, channels, subscriptions, publishing, slow clients.

use fleet_link::loopback::loopback_session;
use robot_agent::sim_agent::SimAgent;
use serde_json::{json, Value};
use sim_backend::SimConfig;
use std::time::{Duration, Instant};
use vibrobot_tests::foxglove::{check_schema, FoxgloveClient, Incoming};
use vibrobot_tests::station::{Rig, TestStation, TOKEN, WAIT};

const SDK: &str = "foxglove.sdk.v1";
const LEGACY: &str = "foxglove.websocket.v1";

async fn client(rig: &Rig) -> FoxgloveClient {
    FoxgloveClient::connect(&rig.station.base, Some(TOKEN), SDK)
        .await
        .unwrap()
}

/// The state of `robot` as the station knows it, as JSON.
/// A client that has advertised r1's command channel as channel 1.
async fn commanding_client(rig: &Rig) -> FoxgloveClient {
    let mut client = client(rig).await;
    client.next_op("serverInfo").await;
    client
        .send(json!({"op": "advertise", "channels": [
            {"id": 1, "topic": "/robots/r1/command", "encoding": "json", "schemaName": "vibrobot.Drive"}
        ]}))
        .await;
    client
}

fn state_of(rig: &Rig, robot: &str) -> Value {
    let view = rig.station.handle.fleet.get(robot).unwrap();
    serde_json::to_value(view.state).unwrap()
}

async fn wait_for_state(rig: &Rig, robot: &str, what: &str, check: impl Fn(&Value) -> bool) {
    let deadline = Instant::now() + WAIT;
    loop {
        let state = state_of(rig, robot);
        if check(&state) {
            return;
        }
        assert!(Instant::now() < deadline, "{what}: {state}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn both_subprotocols_are_answered_and_the_server_says_who_it_is() {
    let rig = Rig::start("t-fg-hello", 1).await;
    let mut sessions = Vec::new();
    for protocol in [SDK, LEGACY] {
        let mut client = FoxgloveClient::connect(&rig.station.base, Some(TOKEN), protocol)
            .await
            .unwrap();
        assert_eq!(client.protocol, protocol);
        let info = client.next_op("serverInfo").await;
        assert!(
            info["capabilities"]
                .as_array()
                .unwrap()
                .contains(&json!("clientPublish")),
            "{info}"
        );
        assert_eq!(info["supportedEncodings"], json!(["json"]));
        sessions.push(info["sessionId"].as_str().unwrap().to_owned());
    }
    assert_eq!(sessions[0], sessions[1], "one station, one session");
    assert!(!sessions[0].is_empty());
    // Another station (a new start) has another session.
    let other = TestStation::start(&rig.hub_endpoint, &rig.ns, "gs-other", |_| {}).await;
    let mut client = FoxgloveClient::connect(&other.base, Some(TOKEN), SDK)
        .await
        .unwrap();
    let info = client.next_op("serverInfo").await;
    assert_ne!(info["sessionId"].as_str().unwrap(), sessions[0]);
    other.kill().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_or_a_wrong_token_is_refused_at_the_handshake_with_401() {
    let rig = Rig::start("t-fg-auth", 0).await;
    for token in [None, Some("wrong-token")] {
        match FoxgloveClient::connect(&rig.station.base, token, SDK).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
                assert_eq!(response.status(), 401, "{token:?}");
            }
            other => panic!("{token:?}: {other:?}"),
        }
    }
    // The token as a query parameter, as the Foxglove app sends it.
    let url = format!(
        "{}/foxglove?access_token={TOKEN}",
        rig.station.base.replacen("http", "ws", 1)
    );
    let mut request =
        tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(url)
            .unwrap();
    request
        .headers_mut()
        .insert("sec-websocket-protocol", LEGACY.parse().unwrap());
    let (_, response) = tokio_tungstenite::connect_async(request).await.unwrap();
    assert_eq!(response.headers()["sec-websocket-protocol"], LEGACY);
    // A page of another site may not open it, as for /ws.
    let mut request = vibrobot_tests::foxglove::request(&rig.station.base, Some(TOKEN), SDK);
    request
        .headers_mut()
        .insert("origin", "https://evil.example".parse().unwrap());
    match tokio_tungstenite::connect_async(request).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            assert_eq!(response.status(), 403);
        }
        other => panic!("{other:?}"),
    }
    // Without a Foxglove subprotocol there is nothing to speak.
    match FoxgloveClient::connect(&rig.station.base, Some(TOKEN), "vibrobot.v1").await {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            assert_eq!(response.status(), 400);
        }
        other => panic!("{other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_are_advertised_when_they_appear_and_unadvertised_when_they_leave() {
    let rig = Rig::start("t-fg-adv", 1).await;
    let mut watcher = client(&rig).await;
    let state = watcher.channel("/robots/r1/state").await;
    assert_eq!(state["encoding"], "json");
    assert_eq!(state["schemaEncoding"], "jsonschema");
    assert_eq!(state["schemaName"], "vibrobot.State");
    let late = SimAgent::spawn(&rig.hub_endpoint, &rig.ns, "r2", SimConfig::default())
        .await
        .unwrap();
    let r2_state = watcher.channel("/robots/r2/state").await;
    // A client that connects now is told of both at once.
    let mut later = client(&rig).await;
    let advertise = later.next_op("advertise").await;
    let topics: Vec<&str> = advertise["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    for topic in [
        "/robots/r1/state",
        "/robots/r1/events",
        "/robots/r2/state",
        "/robots/r2/events",
    ] {
        assert!(topics.contains(&topic), "{topics:?}");
    }
    let events = advertise["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/robots/r2/events")
        .unwrap();
    assert_eq!(events["schemaName"], "foxglove.Log");
    // Same topic, same id for every client.
    let r2_again = advertise["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/robots/r2/state")
        .unwrap();
    assert_eq!(r2_again["id"], r2_state["id"]);
    late.stop().await;
    let gone = watcher.next_op("unadvertise").await;
    let ids = gone["channelIds"].as_array().unwrap();
    assert!(ids.contains(&r2_state["id"]), "{gone}");
    assert!(!ids.contains(&state["id"]), "{gone}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscribed_states_arrive_valid_against_their_schema_and_stop_on_unsubscribe() {
    let started_at = ground_station::archive::unix_ns();
    let rig = Rig::start("t-fg-sub", 1).await;
    let mut client = client(&rig).await;
    let channel = client.channel("/robots/r1/state").await;
    let schema: Value = serde_json::from_str(channel["schema"].as_str().unwrap()).unwrap();
    client
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]}))
        .await;
    let mut checked = 0;
    while checked < 5 {
        match client.next_within(WAIT).await.expect("state data") {
            Incoming::Data {
                subscription,
                time_ns,
                payload,
            } => {
                assert_eq!(subscription, 7);
                let value: Value = serde_json::from_slice(&payload).unwrap();
                check_schema(&schema, &value).unwrap();
                let state: proto::State = serde_json::from_value(value).unwrap();
                // Stamped with the station's receipt, on the wall clock (as the archive's
                // log_time), not with the robot's clock (since its agent started).
                let received_by_now = ground_station::archive::unix_ns();
                assert!(
                    (started_at..=received_by_now).contains(&time_ns),
                    "stamp {time_ns} outside {started_at}..={received_by_now} (the robot's t_ns is {})",
                    state.t_ns
                );
                checked += 1;
            }
            Incoming::Json(_) | Incoming::ServiceResponse { .. } => {}
        }
    }
    client
        .send(json!({"op": "unsubscribe", "subscriptionIds": [7]}))
        .await;
    // What was already on its way may still come; then nothing.
    let settle = Instant::now() + Duration::from_millis(300);
    while Instant::now() < settle {
        client.next_within(Duration::from_millis(50)).await;
    }
    let quiet_until = Instant::now() + Duration::from_millis(800);
    while Instant::now() < quiet_until {
        if let Some(Incoming::Data { .. }) = client.next_within(Duration::from_millis(100)).await {
            panic!("data after unsubscribing");
        }
    }
}

/// Unsubscribing a subscription id never given, or unadvertising a channel the client
/// never advertised, is told back as a warning (a client out of step with the server
/// learns so, as foxglove_bridge tells it) and changes nothing. Until 2026-12-25 both
/// were passed over in silence.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unsubscribing_or_unadvertising_what_was_never_given_is_a_warning_that_changes_nothing() {
    let rig = Rig::start("t-fg-unknown-ids", 1).await;
    let mut client = client(&rig).await;
    let channel = client.channel("/robots/r1/state").await;
    client
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel["id"]}]}))
        .await;
    client
        .send(json!({"op": "unsubscribe", "subscriptionIds": [9]}))
        .await;
    let status = client.next_op("status").await;
    assert_eq!(status["level"], 1, "{status}");
    let message = status["message"].as_str().unwrap();
    assert!(message.contains("subscription id 9"), "{status}");
    client
        .send(json!({"op": "unadvertise", "channelIds": [5]}))
        .await;
    let status = client.next_op("status").await;
    assert_eq!(status["level"], 1, "{status}");
    assert!(
        status["message"].as_str().unwrap().contains("channel 5"),
        "{status}"
    );
    // Subscription 7 still delivers.
    let deadline = Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match client.next_within(left).await.expect("state data on 7") {
            Incoming::Data { subscription, .. } => {
                assert_eq!(subscription, 7);
                break;
            }
            Incoming::Json(_) | Incoming::ServiceResponse { .. } => {}
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_published_command_drives_and_a_bad_one_is_an_error_that_changes_nothing() {
    let rig = Rig::start("t-fg-cmd", 1).await;
    let mut client = commanding_client(&rig).await;
    client
        .publish(1, br#"{"direction":"sideways","speed":0.5}"#)
        .await;
    let status = client.next_op("status").await;
    assert_eq!(status["level"], 2, "{status}");
    assert!(
        status["message"].as_str().unwrap().contains("direction"),
        "{status}"
    );
    // A key given twice: which counts is a guess the station does not make.
    client
        .publish(
            1,
            br#"{"direction":"reverse","direction":"forward","speed":0.5}"#,
        )
        .await;
    let status = client.next_op("status").await;
    assert_eq!(status["level"], 2, "{status}");
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("\"direction\" is given twice"),
        "{status}"
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(state_of(&rig, "r1")["speed_setpoint"], 0.0);
    client
        .publish(1, br#"{"direction":"forward","speed":0.8}"#)
        .await;
    wait_for_state(&rig, "r1", "driving at 0.8", |s| {
        s["speed_setpoint"] == 0.8 && s["direction"] == "forward"
    })
    .await;
    let sim = rig.agents[0].sim.clone();
    let start = sim.lock().state().x;
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert!(sim.lock().state().x > start + 0.05, "the robot moved");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_published_command_may_carry_a_goal_the_robot_ends_by_itself() {
    let rig = Rig::start("t-fg-goal", 1).await;
    let mut client = commanding_client(&rig).await;
    client
        .publish(
            1,
            br#"{"direction":"forward","speed":1.0,"until":{"duration_s":0.6}}"#,
        )
        .await;
    wait_for_state(&rig, "r1", "the goal under way", |s| {
        s["goal"]["duration_s"] == 0.6 && s["speed_setpoint"] == 1.0
    })
    .await;
    wait_for_state(&rig, "r1", "the goal reached", |s| {
        s["goal"].is_null() && s["speed_setpoint"] == 0.0
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cmd_vel_stream_drives_and_its_silence_stops_the_robot() {
    let rig = Rig::start("t-fg-twist", 1).await;
    let mut client = client(&rig).await;
    client.next_op("serverInfo").await;
    client
        .send(json!({"op": "advertise", "channels": [
            {"id": 4, "topic": "/robots/r1/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/Twist"}
        ]}))
        .await;
    let twist = br#"{"linear":{"x":-0.6,"y":0,"z":0},"angular":{"x":0,"y":0,"z":0}}"#;
    let mut last_twist = Instant::now();
    for _ in 0..15 {
        client.publish(4, twist).await;
        last_twist = Instant::now();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let driving = state_of(&rig, "r1");
    assert_eq!(driving["direction"], "reverse", "{driving}");
    assert_eq!(driving["speed_setpoint"], 0.6, "{driving}");
    // The panel is released: no Twist for 0.5 s stops the robot, and not before.
    wait_for_state(&rig, "r1", "stopped by the deadman", |s| {
        s["speed_setpoint"] == 0.0
    })
    .await;
    let silent = last_twist.elapsed();
    assert!(
        silent >= Duration::from_millis(490),
        "stopped after {silent:?} of silence"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_may_subscribe_but_never_publish() {
    const VIEWER: &str = "viewer-token-0123456789abcdef";
    let rig = Rig::start_with("t-fg-viewer", 1, |options| {
        options.viewer_token = Some(VIEWER.to_owned());
    })
    .await;
    let mut viewer = FoxgloveClient::connect(&rig.station.base, Some(VIEWER), SDK)
        .await
        .unwrap();
    let channel = viewer.channel("/robots/r1/state").await;
    viewer
        .send(json!({"op": "advertise", "channels": [
            {"id": 1, "topic": "/robots/r1/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/Twist"}
        ]}))
        .await;
    let status = viewer.next_op("status").await;
    assert_eq!(status["level"], 2);
    assert!(
        status["message"].as_str().unwrap().contains("viewer"),
        "{status}"
    );
    viewer
        .publish(
            1,
            br#"{"linear":{"x":1,"y":0,"z":0},"angular":{"x":0,"y":0,"z":0}}"#,
        )
        .await;
    assert_eq!(viewer.next_op("status").await["level"], 2);
    viewer
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
        .await;
    loop {
        if let Some(Incoming::Data { subscription, .. }) = viewer.next_within(WAIT).await {
            assert_eq!(subscription, 1);
            break;
        }
    }
    assert_eq!(state_of(&rig, "r1")["speed_setpoint"], 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_never_reads_does_not_slow_a_fast_one_and_is_told_what_it_lost() {
    let rig = Rig::start_bursting("t-fg-slow", 0).await;
    // A robot with a presence token whose states the test publishes itself, in a burst.
    let publisher_session = loopback_session(None, Some(&rig.hub_endpoint))
        .await
        .unwrap();
    let _presence = publisher_session
        .liveliness()
        .declare_token(proto::keys::robot_presence(&rig.ns, "burst"))
        .await
        .unwrap();
    rig.station.wait_online("burst").await;
    let publisher = publisher_session
        .declare_publisher(proto::keys::robot_state(&rig.ns, "burst"))
        .await
        .unwrap();
    let mut fast = client(&rig).await;
    let slow_socket = tokio::net::TcpSocket::new_v4().unwrap();
    slow_socket.set_recv_buffer_size(4096).unwrap();
    let stream = slow_socket
        .connect(rig.station.handle.local_addr)
        .await
        .unwrap();
    let mut slow = FoxgloveClient::connect_on(stream, &rig.station.base, Some(TOKEN), SDK).await;
    for client in [&mut fast, &mut slow] {
        let channel = client.channel("/robots/burst/state").await;
        client
            .send(json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
            .await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Twice what a client's state lane holds, and then some for the socket buffers.
    let burst = 2 * ground_station::fleet::FEED_CAPACITY as u64 + 8_000;
    let fast_reader = tokio::spawn(async move {
        let mut count = 0u64;
        let mut warned = false;
        while count < burst {
            match fast.next_within(Duration::from_secs(5)).await {
                Some(Incoming::Data { .. }) => count += 1,
                Some(Incoming::Json(value)) => {
                    warned |= value["op"] == "status" && value["level"] == 1
                }
                Some(Incoming::ServiceResponse { .. }) => {}
                None => break,
            }
        }
        (count, warned)
    });
    for seq in 0..burst {
        let state = proto::State {
            seq,
            t_ns: seq + 1,
            ..proto::State::default()
        };
        publisher.put(proto::encode(&state).unwrap()).await.unwrap();
        // About 50,000 states/s: a thousand robots at 50 Hz.
        if seq % 250 == 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    let (fast_count, fast_warned) = fast_reader.await.unwrap();
    // Now the slow client reads what it was left with: a warning of the loss.
    let mut slow_count = 0u64;
    let mut warning = None;
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until && warning.is_none() {
        match slow.next_within(Duration::from_secs(2)).await {
            Some(Incoming::Data { .. }) => slow_count += 1,
            Some(Incoming::Json(value)) if value["op"] == "status" => warning = Some(value),
            Some(_) => {}
            None => break,
        }
    }
    // What reached the station: Zenoh may drop some of a burst on a loaded machine
    // before the station sees it, which says nothing of the station's clients.
    let received = rig.station.handle.fleet.states_received("burst");
    eprintln!(
        "station took in {received}/{burst}; fast {fast_count}; slow read {slow_count} before {warning:?}"
    );
    assert!(
        received >= burst / 2,
        "the station took in only {received} of the {burst} states"
    );
    assert!(
        fast_count >= received * 99 / 100,
        "fast client got {fast_count} of the {received} the station took in"
    );
    assert!(!fast_warned, "the fast client was told it lost frames");
    let warning = warning.expect("the slow client is told what it lost");
    assert_eq!(warning["level"], 1);
    assert!(
        warning["message"].as_str().unwrap().contains("dropped"),
        "{warning}"
    );
    // The REST API stayed responsive throughout.
    let answer = rig.http.get(rig.url("/health")).send().await.unwrap();
    assert!(answer.status().is_success());
    drop(slow);
    let _ = publisher_session.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_arrive_as_foxglove_logs_valid_against_their_schema() {
    let rig = Rig::start("t-fg-events", 1).await;
    let mut client = client(&rig).await;
    let channel = client.channel("/robots/r1/events").await;
    assert_eq!(channel["schemaName"], "foxglove.Log");
    let schema: Value = serde_json::from_str(channel["schema"].as_str().unwrap()).unwrap();
    client
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": channel["id"]}]}))
        .await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A command is an event (accepted), and so is the mode it changes.
    let (status, _) = vibrobot_tests::station::post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":0.5}"#,
    )
    .await;
    assert!(status.is_success());
    let deadline = Instant::now() + WAIT;
    let log = loop {
        assert!(Instant::now() < deadline, "no event data");
        if let Some(Incoming::Data {
            subscription,
            payload,
            ..
        }) = client.next_within(WAIT).await
        {
            assert_eq!(subscription, 3);
            break serde_json::from_slice::<Value>(&payload).unwrap();
        }
    };
    check_schema(&schema, &log).unwrap();
    assert!(log["name"].as_str().unwrap().starts_with("r1/"), "{log}");
    assert!(!log["message"].as_str().unwrap().is_empty(), "{log}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn replayed_robots_are_channels_while_their_replay_runs() {
    let (rig, file, _folder) = crate::replay::recorded_mission("t-fg-replay", 2).await;
    let name = file.file_name().unwrap().to_str().unwrap().to_owned();
    let mut client = client(&rig).await;
    client.channel("/robots/r1/state").await;
    let (status, started) = vibrobot_tests::station::post(
        &rig.http,
        &rig.url("/replays"),
        &format!(r#"{{"mission":"{name}","rate":1.0}}"#),
    )
    .await;
    assert!(status.is_success(), "{started}");
    let replayed = client.channel("/robots/replay.r1/state").await;
    client
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": replayed["id"]}]}))
        .await;
    loop {
        if let Some(Incoming::Data { subscription, .. }) = client.next_within(WAIT).await {
            assert_eq!(subscription, 9);
            break;
        }
    }
    let id = started["id"].as_u64().unwrap();
    let (status, _) =
        vibrobot_tests::station::post(&rig.http, &rig.url(&format!("/replays/{id}/stop")), "")
            .await;
    assert!(status.is_success());
    // Gone once its states stop (2 s after the last).
    let deadline = Instant::now() + WAIT;
    loop {
        assert!(Instant::now() < deadline, "replay.r1 never unadvertised");
        if let Some(Incoming::Json(value)) = client.next_within(WAIT).await {
            if value["op"] == "unadvertise"
                && value["channelIds"]
                    .as_array()
                    .unwrap()
                    .contains(&replayed["id"])
            {
                break;
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hz_throttles_one_foxglove_client_and_not_another() {
    let rig = Rig::start("t-fg-hz", 1).await;
    let mut throttled = {
        let mut request = vibrobot_tests::foxglove::request(&rig.station.base, Some(TOKEN), SDK);
        let uri = format!("{}?hz=5", request.uri());
        *request.uri_mut() = uri.parse().unwrap();
        FoxgloveClient::connect_request(request).await.unwrap()
    };
    let mut full = client(&rig).await;
    for c in [&mut throttled, &mut full] {
        let channel = c.channel("/robots/r1/state").await;
        c.send(
            json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}),
        )
        .await;
    }
    let window = Duration::from_secs(3);
    let count = |mut c: FoxgloveClient| async move {
        let until = Instant::now() + window;
        let mut n = 0;
        while Instant::now() < until {
            if let Some(Incoming::Data { .. }) = c.next_within(until - Instant::now()).await {
                n += 1;
            }
        }
        n as f64 / window.as_secs_f64()
    };
    let (slow_hz, full_hz) = tokio::join!(count(throttled), count(full));
    eprintln!("Foxglove ?hz=5: {slow_hz:.2} Hz; plain: {full_hz:.2} Hz");
    assert!((4.0..=6.0).contains(&slow_hz), "{slow_hz}");
    assert!((45.0..=55.0).contains(&full_hz), "{full_hz}");
}

/// A Foxglove client that stops reading (a frozen panel) fills its socket. Its session
/// must not then wait on that socket: the `cmd_vel` it was driving by must still stop
/// the robot when it goes silent.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_client_that_stops_reading_cannot_keep_a_cmd_vel_robot_driving() {
    let rig = Rig::start_bursting("t-fg-deaf", 1).await;
    let (_presence, publisher) = rig.played_robot("chatty").await;
    let mut client = client(&rig).await;
    client.next_op("serverInfo").await;
    let channel = client.channel("/robots/chatty/state").await;
    client
        .send(json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
        .await;
    client
        .send(json!({"op": "advertise", "channels": [
            {"id": 4, "topic": "/robots/r1/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/Twist"}
        ]}))
        .await;
    let twist = br#"{"linear":{"x":0.6,"y":0,"z":0},"angular":{"x":0,"y":0,"z":0}}"#;
    for _ in 0..5 {
        client.publish(4, twist).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    wait_for_state(&rig, "r1", "driving by cmd_vel", |s| {
        s["speed_setpoint"] == 0.6
    })
    .await;
    // The client reads nothing from here on; the states it subscribed to fill its
    // socket, while it sends Twists a little longer, then goes silent.
    for _ in 0..4 {
        vibrobot_tests::station::publish_burst(&publisher, 5_000).await;
        client.publish(4, twist).await;
    }
    wait_for_state(
        &rig,
        "r1",
        "stopped although its client stopped reading",
        |s| s["speed_setpoint"] == 0.0,
    )
    .await;
}

/// A Foxglove client that stops reading, its socket full, must still be heard: its
/// stop stops the robot. A session that waits on the full socket never reads it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_client_that_never_reads_can_still_stop_its_robot() {
    let rig = Rig::start_bursting("t-fg-deafstop", 1).await;
    let (_presence, publisher) = rig.played_robot("chatty").await;
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = socket.connect(rig.station.handle.local_addr).await.unwrap();
    let mut deaf = FoxgloveClient::connect_on(stream, &rig.station.base, Some(TOKEN), SDK).await;
    let channel = deaf.channel("/robots/chatty/state").await;
    deaf.send(json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
        .await;
    deaf.send(json!({"op": "advertise", "channels": [
        {"id": 1, "topic": "/robots/r1/command", "encoding": "json", "schemaName": "vibrobot.Drive"}
    ]}))
    .await;
    deaf.publish(1, br#"{"direction":"forward","speed":0.6}"#)
        .await;
    let sim = rig.agents[0].sim.clone();
    vibrobot_tests::station::wait_until("r1 driving", WAIT, || {
        sim.lock().rotor_setpoint_hz() > 0.0
    })
    .await;
    // From here on the client reads nothing; chatty's states fill its socket.
    vibrobot_tests::station::publish_burst(&publisher, 20_000).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(sim.lock().rotor_setpoint_hz() > 0.0, "r1 stopped by itself");
    deaf.publish(1, br#"{"direction":"forward","speed":0}"#)
        .await;
    vibrobot_tests::station::wait_until("r1 stopped by the deaf client", WAIT, || {
        sim.lock().rotor_setpoint_hz() == 0.0
    })
    .await;
}

/// The next Service Call Response or `serviceCallFailure`, skipping the rest.
async fn service_answer(client: &mut FoxgloveClient) -> Incoming {
    let deadline = Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match client.next_within(left).await {
            Some(answer @ Incoming::ServiceResponse { .. }) => return answer,
            Some(Incoming::Json(m)) if m["op"] == "serviceCallFailure" => return Incoming::Json(m),
            Some(_) => {}
            None => panic!("no answer to the service call in time"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_stop_service_stops_every_robot_and_says_what_it_cannot_do() {
    let rig = Rig::start_with("t-fg-services", 2, |o| {
        o.viewer_token = Some("viewer-token-0123456789abcdef".to_owned());
    })
    .await;
    for id in ["r1", "r2"] {
        let url = rig.url(&format!("/robots/{id}/command"));
        let (status, body) = vibrobot_tests::station::post(
            &rig.http,
            &url,
            r#"{"direction":"forward","speed":0.8}"#,
        )
        .await;
        assert_eq!(status, reqwest::StatusCode::OK, "{body}");
    }
    for id in ["r1", "r2"] {
        wait_for_state(&rig, id, "driving", |s| s["direction"] == "forward").await;
    }
    let mut client = client(&rig).await;
    let info = client.next_op("serverInfo").await;
    assert!(info["capabilities"]
        .as_array()
        .unwrap()
        .contains(&json!("services")));
    let advertised = client.next_op("advertiseServices").await;
    let service = &advertised["services"][0];
    assert_eq!(service["name"], "/fleet/stop");
    assert_eq!(service["type"], "std_srvs/srv/Trigger");
    assert_eq!(service["request"]["encoding"], "json");
    let id = service["id"].as_u64().unwrap() as u32;

    client.call_service(id, 41, "json", b"{}").await;
    let Incoming::ServiceResponse {
        service,
        call,
        encoding,
        payload,
    } = service_answer(&mut client).await
    else {
        panic!("the call failed");
    };
    assert_eq!((service, call, encoding.as_str()), (id, 41, "json"));
    let response: Value = serde_json::from_slice(&payload).unwrap();
    assert_eq!(response["success"], true, "{response}");
    assert_eq!(response["stopped"], json!(["r1", "r2"]), "{response}");
    for id in ["r1", "r2"] {
        wait_for_state(&rig, id, "stopped", |s| s["direction"] == "none").await;
    }

    // What it cannot do: another service, another encoding, a viewer's call.
    for (service, encoding, payload, why) in [
        (id + 1, "json", &b"{}"[..], "no service"),
        (id, "cdr", &b"{}"[..], "takes json"),
        (id, "json", &b"[1]"[..], "JSON object"),
    ] {
        client.call_service(service, 42, encoding, payload).await;
        let Incoming::Json(failure) = service_answer(&mut client).await else {
            panic!("{encoding} call to {service} answered");
        };
        assert_eq!(failure["callId"], 42);
        assert_eq!(failure["serviceId"], service);
        assert!(
            failure["message"].as_str().unwrap().contains(why),
            "{failure}"
        );
    }
    let mut viewer = FoxgloveClient::connect(
        &rig.station.base,
        Some("viewer-token-0123456789abcdef"),
        SDK,
    )
    .await
    .unwrap();
    viewer.call_service(id, 43, "json", b"").await;
    let Incoming::Json(failure) = service_answer(&mut viewer).await else {
        panic!("a viewer stopped the fleet");
    };
    assert!(
        failure["message"].as_str().unwrap().contains("viewer"),
        "{failure}"
    );
}

/// Foxglove's parameters are what each robot said about itself, read-only: asked by
/// name they come back with the request's id, an unknown name is left out, and a set is
/// an error answered with the values as they are, changing nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameters_are_what_robots_said_and_cannot_be_set() {
    let rig = Rig::start("t-fg-parameters", 1).await;
    let mut client = client(&rig).await;
    let info = client.next_op("serverInfo").await;
    assert!(
        info["capabilities"]
            .as_array()
            .unwrap()
            .contains(&json!("parameters")),
        "{info}"
    );
    let telemetry = "/robots/r1.telemetry_hz";
    let deadline = Instant::now() + WAIT;
    // The station asks r1 when it comes online; its answer may still be on its way.
    let answered = loop {
        client
            .send(json!({"op": "getParameters", "parameterNames": [telemetry, "/robots/r9.telemetry_hz"], "id": "ask"}))
            .await;
        let values = client.next_op("parameterValues").await;
        assert_eq!(values["id"], "ask", "{values}");
        if !values["parameters"].as_array().unwrap().is_empty() {
            break values;
        }
        assert!(
            Instant::now() < deadline,
            "r1's parameters never came: {values}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(
        answered["parameters"],
        json!([{"name": telemetry, "value": 50.0, "type": "float64"}])
    );
    client
        .send(json!({"op": "setParameters", "parameters": [{"name": telemetry, "value": 5.0, "type": "float64"}], "id": "set"}))
        .await;
    let status = client.next_op("status").await;
    assert_eq!(status["level"], 2, "{status}");
    assert!(
        status["message"].as_str().unwrap().contains("read-only"),
        "{status}"
    );
    let values = client.next_op("parameterValues").await;
    assert_eq!(values["id"], "set", "{values}");
    assert_eq!(values["parameters"][0]["value"], 50.0, "{values}");
}
