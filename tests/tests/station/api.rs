//! The station end to end: HTTP and WebSocket in, simulated robots moving out.

use futures_util::{SinkExt, StreamExt};
use reqwest::StatusCode;
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{
    get, next_json_frame, next_reply_frame, post, Rig, TestStation, TOKEN, WAIT,
};

const FORWARD: &str = r#"{"direction":"forward","speed":1.0}"#;
const REVERSE: &str = r#"{"direction":"reverse","speed":1.0}"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn forward_reverse_and_stop_move_the_simulated_robot() {
    let rig = Rig::start("t-gs-move", 1).await;
    let sim = rig.agents[0].sim.clone();
    let (status, ack) = post(&rig.http, &rig.url("/robots/r1/command"), FORWARD).await;
    assert_eq!(status, StatusCode::OK, "{ack}");
    assert_eq!(ack["result"], "accepted");
    assert!(ack["command_id"].as_u64().is_some());
    tokio::time::sleep(Duration::from_secs(4)).await;
    let (_, robot) = get(&rig.http, &rig.url("/robots/r1")).await;
    let forward_odometry = robot["state"]["odometry_m"].as_f64().unwrap();
    assert!(forward_odometry > 0.2, "{robot}");
    assert!(sim.lock().state().x > 0.2);

    let (status, ack) = post(&rig.http, &rig.url("/robots/r1/command"), REVERSE).await;
    assert_eq!(
        (status, ack["result"].as_str()),
        (StatusCode::OK, Some("accepted"))
    );
    tokio::time::sleep(Duration::from_secs(8)).await;
    let (_, robot) = get(&rig.http, &rig.url("/robots/r1")).await;
    assert_eq!(robot["state"]["direction"], "reverse");
    let reverse_odometry = robot["state"]["odometry_m"].as_f64().unwrap();
    assert!(
        reverse_odometry < forward_odometry - 0.2,
        "{forward_odometry} -> {reverse_odometry}"
    );

    let (status, ack) = post(&rig.http, &rig.url("/robots/r1/stop"), "").await;
    assert_eq!(
        (status, ack["result"].as_str()),
        (StatusCode::OK, Some("accepted"))
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (_, robot) = get(&rig.http, &rig.url("/robots/r1")).await;
    assert_eq!(robot["state"]["mode"], "idle");
    assert!(
        robot["state"]["chassis_velocity_m_s"]
            .as_f64()
            .unwrap()
            .abs()
            < 0.01,
        "{robot}"
    );
    assert_eq!(sim.lock().rotor_setpoint_hz(), 0.0);

    let (status, events) = get(&rig.http, &rig.url("/robots/r1/events")).await;
    assert_eq!(status, StatusCode::OK);
    let kinds: Vec<&str> = events
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["kind"].as_str())
        .collect();
    assert!(
        kinds.contains(&"clutch_switched") && kinds.contains(&"mode_changed"),
        "{kinds:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn bad_requests_get_the_contract_statuses_as_json() {
    // No refill to speak of: on a loaded machine slow round trips would refill the bucket.
    let rig = Rig::start_with("t-gs-bad", 1, |o| {
        o.command_burst = 8.0;
        o.commands_per_s = 0.01;
        // The token's bucket too: the HTTP client may open a second connection (a
        // fresh per-connection bucket) when the machine is loaded.
        o.token_command_burst = 8.0;
        o.token_commands_per_s = 0.01;
    })
    .await;
    let http = &rig.http;
    let command = rig.url("/robots/r1/command");

    let health = http.get(rig.url("/health")).send().await.unwrap();
    assert_eq!(health.status(), StatusCode::OK);
    assert_eq!(health.json::<Value>().await.unwrap()["status"], "ok");

    let anonymous = http.get(rig.url("/robots")).send().await.unwrap();
    assert_eq!(anonymous.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(anonymous.headers()["www-authenticate"], "Bearer");
    assert_eq!(
        anonymous.json::<Value>().await.unwrap()["error"]["code"],
        "unauthorized"
    );
    let wrong = http
        .get(rig.url("/robots"))
        .bearer_auth("not-the-token-at-all")
        .send()
        .await
        .unwrap();
    assert_eq!(wrong.status(), StatusCode::UNAUTHORIZED);

    let (status, body) = post(http, &command, "{not json").await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert_eq!(body["error"]["code"], "malformed_body");
    let (status, body) = post(http, &command, r#"{"direction":"forward","speed":1.7}"#).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("speed"),
        "{body}"
    );
    let (status, body) = post(http, &command, r#"{"direction":"up","speed":0.5}"#).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("direction"),
        "{body}"
    );
    let (status, body) = post(http, &rig.url("/robots/nobody/command"), FORWARD).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(body["error"]["code"], "unknown_robot");
    let (status, _) = get(http, &rig.url("/robots/nobody")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    // An id no robot can have says so, quoting only its start.
    let long = "a".repeat(3000);
    let (status, body) = post(http, &rig.url(&format!("/robots/{long}/command")), FORWARD).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(body["error"]["code"], "unknown_robot");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.contains("is not a robot id: 1 to 64"), "{message}");
    assert!(message.len() < 200, "{message}");
    // A misspelt key is refused, not ignored: "untill" would drive on without its goal.
    let (status, body) = post(
        http,
        &command,
        r#"{"direction":"forward","speed":0.5,"untill":{"distance_m":0.1}}"#,
    )
    .await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    assert_eq!(body["error"]["code"], "malformed_body");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.contains("unknown field \"untill\""), "{message}");
    // A key given twice is refused: the last counted, where a proxy or the client's own
    // library may read the first ("forward" to it, "reverse" to the robot).
    for twice in [
        r#"{"direction":"forward","direction":"reverse","speed":0.3}"#,
        r#"{"direction":"forward","speed":0.8,"speed":0.1}"#,
        r#"{"direction":"forward","speed":0.3,"until":{"duration_s":1,"duration_s":60}}"#,
    ] {
        let (status, body) = post(http, &command, twice).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{twice}: {body}");
        assert_eq!(body["error"]["code"], "malformed_body");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains("is given twice"), "{message}");
    }
    let huge = format!(
        r#"{{"direction":"forward","speed":0.5,"pad":"{}"}}"#,
        "x".repeat(10_000)
    );
    let (status, body) = post(http, &command, &huge).await;
    assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(body["error"]["code"], "body_too_large");

    // A burst of 8 drives, then they are refused; stops never are.
    let mut statuses = Vec::new();
    for _ in 0..12 {
        statuses.push(post(http, &command, r#"{"direction":"forward","speed":0.2}"#).await);
    }
    let limited = statuses
        .iter()
        .find(|(status, _)| *status == StatusCode::TOO_MANY_REQUESTS)
        .unwrap_or_else(|| panic!("{statuses:?}"));
    assert_eq!(limited.1["error"]["code"], "rate_limited");
    // A refusal says when to try again, as HTTP clients' retry policies read it.
    let retry_after = loop {
        let response = http
            .post(&command)
            .bearer_auth(vibrobot_tests::station::TOKEN)
            .body(r#"{"direction":"forward","speed":0.2}"#)
            .send()
            .await
            .unwrap();
        if response.status() == StatusCode::TOO_MANY_REQUESTS {
            break response.headers().get("retry-after").cloned();
        }
    };
    assert_eq!(
        retry_after.as_ref().and_then(|v| v.to_str().ok()),
        Some("1")
    );
    for _ in 0..20 {
        let (status, body) = post(http, &rig.url("/robots/r1/stop"), "").await;
        assert_eq!(status, StatusCode::OK, "a stop was refused: {body}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_offline_robot_is_503_and_a_silent_one_504() {
    let mut rig = Rig::start("t-gs-off", 2).await;
    // r2 shuts down cleanly: its liveliness token goes, the station marks it offline.
    rig.agents.pop().unwrap().stop().await;
    let deadline = Instant::now() + WAIT;
    while rig.station.handle.fleet.online("r2") != Some(false) {
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (status, body) = post(&rig.http, &rig.url("/robots/r2/command"), FORWARD).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(body["error"]["code"], "robot_offline");
    let (_, robots) = get(&rig.http, &rig.url("/robots")).await;
    let listed: Vec<(&str, bool)> = robots
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["id"].as_str().unwrap(), r["online"].as_bool().unwrap()))
        .collect();
    assert_eq!(listed, [("r1", true), ("r2", false)]);

    // A "robot" that is present but never answers commands.
    let _ghost = rig
        .hub
        .liveliness()
        .declare_token(format!("{}/robots/ghost", rig.ns))
        .await
        .unwrap();
    rig.station.wait_online("ghost").await;
    let (status, body) = post(&rig.http, &rig.url("/robots/ghost/command"), FORWARD).await;
    assert_eq!(status, StatusCode::GATEWAY_TIMEOUT, "{body}");
    assert_eq!(body["error"]["code"], "no_ack");
    // Nothing took the query, which ended at once: said as such, not as a timeout.
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("answered nothing: the command was not taken"),
        "{message}"
    );

    // One that takes the command and never answers: the ack timeout, said as such.
    let (_mute, _holding) = rig.mute_robot("mute").await;
    let (status, body) = post(&rig.http, &rig.url("/robots/mute/command"), FORWARD).await;
    assert_eq!(status, StatusCode::GATEWAY_TIMEOUT, "{body}");
    assert_eq!(body["error"]["code"], "no_ack");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(message.contains("did not acknowledge within"), "{message}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_client_follows_the_state_and_commands() {
    let rig = Rig::start("t-gs-ws", 1).await;
    let url = rig.url("/robots/r1/ws").replace("http://", "ws://");
    let mut socket = rig.websocket("/robots/r1/ws").await;

    let command = r#"{"type":"command","direction":"forward","speed":0.6}"#;
    socket.send(Message::Text(command.into())).await.unwrap();
    let started = Instant::now();
    let (mut states, mut acked, mut last_seq) = (0u32, false, None::<u64>);
    let mut gaps = 0;
    while started.elapsed() < Duration::from_secs(3) {
        let frame = next_json_frame(&mut socket).await;
        match frame["type"].as_str().unwrap() {
            "state" => {
                assert_eq!(frame["robot_id"], "r1");
                let seq = frame["seq"].as_u64().unwrap();
                if let Some(last) = last_seq {
                    gaps += seq.saturating_sub(last + 1);
                }
                last_seq = Some(seq);
                states += 1;
            }
            "ack" => {
                assert_eq!(frame["result"], "accepted", "{frame}");
                acked = true;
            }
            "event" => assert_eq!(frame["robot_id"], "r1"),
            other => panic!("unexpected frame {other}: {frame}"),
        }
    }
    assert!(acked, "no ack over the socket");
    // 50 Hz for 3 s is 150 states.
    assert!(
        states >= 135,
        "{states} states in 3 s ({gaps} sequence gaps)"
    );
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert!(
        rig.agents[0].sim.lock().rotor_setpoint_hz() > 5.0,
        "the command drove the robot"
    );

    // Without the token, no socket.
    let refused = tokio_tungstenite::connect_async(url.as_str()).await;
    assert!(refused.is_err());
}

/// The Close frame the server sends next on `socket` (others skipped); fails when the
/// connection ends without one, or nothing comes within 10 s.
async fn next_close<S>(
    socket: &mut S,
    name: &str,
) -> Option<tokio_tungstenite::tungstenite::protocol::CloseFrame>
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match socket.next().await {
                Some(Ok(Message::Close(frame))) => break Ok(frame),
                Some(Ok(_)) => continue,
                Some(Err(e)) => break Err(e.to_string()),
                None => break Err("the connection ended without a Close".to_owned()),
            }
        }
    })
    .await
    .unwrap_or_else(|_| panic!("{name}: no Close in 10 s"));
    closed.unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_closed_by_its_client_is_closed_cleanly_both_ways() {
    // RFC 6455 §5.5.1: a Close is answered with a Close. Until 2026-12-25 the station
    // dropped the connection instead, and browsers reported 1006, "closed abnormally".
    let rig = Rig::start("t-gs-ws-close", 1).await;
    for path in ["/ws", "/robots/r1/ws"] {
        let mut socket = rig.websocket(path).await;
        let bye = tokio_tungstenite::tungstenite::protocol::CloseFrame {
            code: tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode::Normal,
            reason: "bye".into(),
        };
        socket.send(Message::Close(Some(bye))).await.unwrap();
        let frame = next_close(&mut socket, path).await;
        assert_eq!(
            frame.map(|f| u16::from(f.code)),
            Some(1000),
            "{path}: the Close is answered with its code"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_station_that_stops_closes_its_sockets_saying_so() {
    // 1001, "going away": an operator's console can tell a station stopped from a link
    // lost. Until 2026-12-25 the sockets were dropped (1006 at the client) on either.
    let rig = Rig::start("t-gs-ws-going", 1).await;
    let feed = rig.websocket("/ws").await;
    let foxglove_request =
        vibrobot_tests::foxglove::request(&rig.station.base, Some(TOKEN), "foxglove.sdk.v1");
    let (foxglove, _) = tokio_tungstenite::connect_async(foxglove_request)
        .await
        .unwrap();
    rig.station.kill().await;
    for (name, mut socket) in [("/ws", feed), ("/foxglove", foxglove)] {
        let frame = next_close(&mut socket, name)
            .await
            .unwrap_or_else(|| panic!("{name}: a Close without a code"));
        assert_eq!(u16::from(frame.code), 1001, "{name}: {frame:?}");
        assert_eq!(frame.reason.as_str(), "the station is stopping", "{name}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robots_own_socket_refuses_messages_for_another_robot_or_with_unknown_keys() {
    let rig = Rig::start("t-gs-ws-own", 2).await;
    let mut socket = rig.websocket("/robots/r1/ws").await;
    let refused = [
        // Sent on r1's socket, this once drove r1.
        r#"{"type":"command","robot_id":"r2","direction":"forward","speed":0.6}"#,
        r#"{"type":"command","direction":"forward","speed":0.6,"untill":{"duration_s":1}}"#,
        r#"{"type":"command","robot_id":7,"direction":"forward","speed":0.6}"#,
        // Which of a key given twice counts is the reader's guess; none is made.
        r#"{"type":"command","robot_id":"r1","direction":"reverse","direction":"forward","speed":0.6}"#,
        r#"{"type":"command","robot_id":"r2","robot_id":"r1","direction":"forward","speed":0.6}"#,
    ];
    for message in refused {
        socket.send(Message::Text(message.into())).await.unwrap();
        let error = next_reply_frame(&mut socket).await;
        assert_eq!(error["type"], "error", "{message}: {error}");
        assert_eq!(error["error"]["code"], "malformed_body", "{error}");
    }
    // The socket still commands its own robot, and only it.
    let command = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":0.6}"#;
    socket.send(Message::Text(command.into())).await.unwrap();
    let ack = next_reply_frame(&mut socket).await;
    assert_eq!(ack["result"], "accepted", "{ack}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        rig.agents[0].sim.lock().rotor_setpoint_hz() > 1.0,
        "r1 drives"
    );
    assert_eq!(
        rig.agents[1].sim.lock().rotor_setpoint_hz(),
        0.0,
        "r2 was never commanded"
    );
    // Bytes that are not text are refused aloud; a stop sent as bytes stops (it was
    // ignored).
    let not_text = vec![0xff, 0xfe, b'{'];
    socket.send(Message::Binary(not_text.into())).await.unwrap();
    let error = next_reply_frame(&mut socket).await;
    assert_eq!(error["error"]["code"], "malformed_body", "{error}");
    let stop = br#"{"type":"stop"}"#.to_vec();
    socket.send(Message::Binary(stop.into())).await.unwrap();
    let ack = next_reply_frame(&mut socket).await;
    assert_eq!(ack["result"], "accepted", "{ack}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        rig.agents[0].sim.lock().rotor_setpoint_hz(),
        0.0,
        "r1 stopped"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn when_the_commanding_station_dies_the_robot_fails_safe_and_another_takes_over() {
    let rig = Rig::start("t-gs-two", 1).await;
    let other = TestStation::start(&rig.hub_endpoint, &rig.ns, "gs-b", |_| {}).await;
    other.wait_online("r1").await;
    let (status, _) = post(&rig.http, &rig.url("/robots/r1/command"), FORWARD).await;
    assert_eq!(status, StatusCode::OK);
    tokio::time::sleep(Duration::from_secs(2)).await;
    let killed_at = Instant::now();
    rig.station.kill().await;
    let via_b = format!("{}/robots/r1", other.base);
    let deadline = Instant::now() + WAIT;
    loop {
        let (_, robot) = get(&rig.http, &via_b).await;
        if robot["state"]["mode"] == "failsafe" {
            break;
        }
        assert!(Instant::now() < deadline, "never entered failsafe: {robot}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(killed_at.elapsed() < Duration::from_secs(2));
    assert_eq!(rig.agents[0].sim.lock().rotor_setpoint_hz(), 0.0);

    let (status, ack) = post(
        &rig.http,
        &format!("{}/robots/r1/command", other.base),
        FORWARD,
    )
    .await;
    assert_eq!(
        (status, ack["result"].as_str()),
        (StatusCode::OK, Some("accepted")),
        "{ack}"
    );
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (_, robot) = get(&rig.http, &via_b).await;
    assert_ne!(robot["state"]["mode"], "failsafe");
    assert!(
        robot["state"]["drive_freq_hz"].as_f64().unwrap() > 5.0,
        "{robot}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_slow_websocket_client_loses_frames_and_is_told_while_a_fast_one_gets_them_all() {
    let rig = Rig::start_bursting("t-gs-slow", 1).await;
    let url = rig.url("/ws").replace("http://", "ws://");
    let connect = || async {
        let mut request = url.as_str().into_client_request().unwrap();
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        tokio_tungstenite::connect_async(request).await.unwrap().0
    };
    let mut fast = connect().await;
    // The slow client's socket buffers little, so that it falls behind for sure (with
    // the kernel's default buffers, autotuned to 32 MiB, a loaded machine could absorb
    // the whole burst). Not below loopback's 64 KiB segment, though: a receive window
    // smaller than one segment makes TCP trickle a few frames a second into it (zero
    // window probes), and the station's batched writes would have taken minutes to drain.
    let mut slow = {
        let socket = tokio::net::TcpSocket::new_v4().unwrap();
        socket.set_recv_buffer_size(256 * 1024).unwrap();
        let stream = socket.connect(rig.station.handle.local_addr).await.unwrap();
        let mut request = url.as_str().into_client_request().unwrap();
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        tokio_tungstenite::client_async(request, stream)
            .await
            .unwrap()
            .0
    };
    // A burst far beyond what a client that does not read can buffer.
    let (_presence, publisher) = rig.played_robot("burst").await;
    // Twice what a client's state lane holds, and then some for the socket buffers.
    let burst = 2 * ground_station::fleet::FEED_CAPACITY as u64 + 8_000;
    let fast_reader = tokio::spawn(async move {
        let mut count = 0u64;
        // r1's own states keep the socket busy, so a lost burst frame must not leave this
        // waiting forever: stop once no burst frame came for 5 s.
        let mut last_burst = Instant::now();
        while count < burst && last_burst.elapsed() < Duration::from_secs(5) {
            match tokio::time::timeout(Duration::from_secs(10), fast.next()).await {
                Ok(Some(Ok(Message::Text(text)))) => {
                    let frame: Value = serde_json::from_str(&text).unwrap();
                    if frame["robot_id"] == "burst" && frame["type"] == "state" {
                        count += 1;
                        last_burst = Instant::now();
                    }
                    assert_ne!(frame["type"], "dropped", "the fast client lost frames");
                }
                Ok(Some(Ok(_))) => {}
                _ => break,
            }
        }
        count
    });
    for seq in 0..burst {
        let state = proto::State {
            seq,
            odometry_m: seq as f64,
            ..proto::State::default()
        };
        publisher.put(proto::encode(&state).unwrap()).await.unwrap();
        // About 50,000 states/s: a thousand robots at 50 Hz.
        if seq % 250 == 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    // An event after the burst: events have their own lane, so the slow client that
    // lost states still gets it.
    // Published as robots publish events (`robot-agent`'s link): blocking rather than
    // dropped when Zenoh's queue is full, which right after a burst it may be.
    let events = rig
        .hub
        .declare_publisher(proto::keys::robot_events(&rig.ns, "burst"))
        .priority(zenoh::qos::Priority::InteractiveLow)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let event = proto::Event {
        t_ns: 1,
        kind: proto::EventKind::Fault,
        level: proto::Level::Error,
        mode: proto::Mode::Fault,
        message: "after the burst".into(),
    };
    events.put(proto::encode(&event).unwrap()).await.unwrap();
    let fast_count = fast_reader.await.unwrap();
    vibrobot_tests::station::wait_until("the station has the event", WAIT, || {
        rig.station
            .handle
            .fleet
            .events("burst")
            .is_some_and(|e| !e.is_empty())
    })
    .await;
    // What reached the station: Zenoh may drop some of a burst on a loaded machine
    // before the station sees it, which says nothing of the station's clients.
    let received = rig.station.handle.fleet.states_received("burst");
    assert!(
        received >= burst / 2,
        "the station took in only {received} of the {burst} states"
    );
    // Now the slow client reads what it was left with: a notice of the loss.
    let mut dropped = 0u64;
    let mut slow_states = 0u64;
    let mut slow_events = 0u64;
    // r1 keeps publishing, so read until the event (or for a bounded time) rather than
    // until silence; a loaded machine needs seconds to drain what the socket holds.
    let until = tokio::time::Instant::now() + Duration::from_secs(10);
    while let Ok(Some(Ok(message))) = tokio::time::timeout_at(until, slow.next()).await {
        // The station's pings come in between.
        let Message::Text(text) = message else {
            continue;
        };
        let frame: Value = serde_json::from_str(&text).unwrap();
        match frame["type"].as_str() {
            Some("dropped") => dropped = frame["total"].as_u64().unwrap(),
            Some("state") if frame["robot_id"] == "burst" => slow_states += 1,
            Some("event") if frame["robot_id"] == "burst" => slow_events += 1,
            _ => {}
        }
        if slow_events > 0 && dropped > 0 && slow_states + dropped >= received * 9 / 10 {
            break;
        }
    }
    assert_eq!(
        slow_events, 1,
        "the slow client lost the event (it read {slow_states} burst states, was told of \
         {dropped} dropped)"
    );
    eprintln!(
        "station took in {received}/{burst} states; fast client {fast_count}; \
         slow client {slow_states}, told {dropped} dropped"
    );
    assert!(
        fast_count >= received * 99 / 100,
        "fast client got {fast_count} of the {received} the station took in"
    );
    assert!(dropped > 0, "the slow client was not told of its losses");
    assert!(
        slow_states + dropped >= received * 9 / 10,
        "{slow_states} + {dropped} of {received}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_viewer_token_watches_but_never_commands() {
    const VIEWER: &str = "viewer-token-0123456789abcdef";
    let rig = Rig::start_with("t-gs-viewer", 1, |options| {
        options.viewer_token = Some(VIEWER.to_owned());
    })
    .await;
    let as_viewer = |request: reqwest::RequestBuilder| request.bearer_auth(VIEWER).send();
    let response = as_viewer(rig.http.get(rig.url("/robots/r1")))
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let response = as_viewer(rig.http.get(rig.url("/robots/r1/events")))
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    for path in ["/robots/r1/command", "/robots/r1/stop", "/missions"] {
        let response = as_viewer(
            rig.http
                .post(rig.url(path))
                .header("content-type", "application/json")
                .body(FORWARD),
        )
        .await
        .unwrap();
        assert_eq!(response.status(), StatusCode::FORBIDDEN, "{path}");
        let body: Value = response.json().await.unwrap();
        assert_eq!(body["error"]["code"], "viewer_token", "{path}");
    }
    // The feed is open to the viewer; a command sent over it is refused in a frame.
    let url = rig.url("/ws").replace("http://", "ws://");
    let mut request = url.as_str().into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {VIEWER}").parse().unwrap());
    let (mut socket, _) = tokio::time::timeout(WAIT, tokio_tungstenite::connect_async(request))
        .await
        .unwrap()
        .unwrap();
    let command = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":1.0}"#;
    socket.send(Message::Text(command.into())).await.unwrap();
    let (mut states, mut refused) = (0, false);
    let deadline = Instant::now() + WAIT;
    while !(refused && states > 5) {
        assert!(
            Instant::now() < deadline,
            "no refusal within {WAIT:?} ({states} states)"
        );
        let frame = next_json_frame(&mut socket).await;
        match frame["type"].as_str().unwrap() {
            "state" => states += 1,
            "error" => {
                assert_eq!(frame["error"]["code"], "viewer_token", "{frame}");
                assert_eq!(frame["error"]["status"], 403);
                refused = true;
            }
            other => panic!("unexpected {other} frame: {frame}"),
        }
    }
    assert_eq!(
        rig.agents[0].sim.lock().rotor_setpoint_hz(),
        0.0,
        "a viewer moved the robot"
    );
    // The station token still commands.
    let (status, ack) = post(&rig.http, &rig.url("/robots/r1/command"), FORWARD).await;
    assert_eq!(
        (status, ack["result"].as_str()),
        (StatusCode::OK, Some("accepted"))
    );
}

/// A probe that listened for a fixed 300 ms from the start heard nobody when its first
/// link came up later than that. It now listens once there is a link.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_duplicate_probe_listens_once_the_link_is_up() {
    use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
    use ground_station::link::{refuse_duplicate_station_id, CommandError, LINK_WAIT};
    let endpoint = free_loopback_endpoint().unwrap();
    // A station starting where nobody has connected yet.
    let starting = loopback_session(Some(&endpoint), None).await.unwrap();
    let probe = tokio::spawn(async move {
        refuse_duplicate_station_id(&starting, "t-gs-late-link", "gs-b", LINK_WAIT).await
    });
    // The other gs-b joins 400 ms later and beats at 10 Hz.
    tokio::time::sleep(Duration::from_millis(400)).await;
    let _other =
        vibrobot_tests::agent::Station::connect_to(&endpoint, "t-gs-late-link", "gs-b").await;
    let found = tokio::time::timeout(WAIT, probe).await.unwrap().unwrap();
    assert!(
        matches!(found, Err(CommandError::DuplicateStationId(_))),
        "the probe missed the other gs-b: {found:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_second_station_with_the_same_id_is_refused_and_a_late_one_is_reported() {
    use ground_station::link::CommandError;
    use ground_station::server::{self, ServeError, StationOptions};
    let rig = Rig::start("t-gs-dup", 1).await;
    let (_, network) = get(&rig.http, &rig.url("/network")).await;
    assert_eq!(network["duplicate_id_heartbeats"], 0, "{network}");

    // A copy of the first station's configuration on another machine.
    let session = fleet_link::loopback::loopback_session(None, Some(&rig.hub_endpoint))
        .await
        .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let options = StationOptions {
        namespace: rig.ns.clone(),
        ..StationOptions::new("gs-a", TOKEN)
    };
    let refused = tokio::time::timeout(
        WAIT,
        server::run(
            listener,
            session.clone(),
            options,
            std::future::pending(),
            None,
        ),
    )
    .await
    .expect("the duplicate station neither refused nor stopped");
    match refused {
        Err(ServeError::Link(e @ CommandError::DuplicateStationId(_))) => {
            assert!(e.to_string().contains("\"gs-a\""), "{e}");
        }
        other => panic!("a second gs-a started: {other:?}"),
    }
    // It never beat: the first station heard nobody under its id.
    let (_, network) = get(&rig.http, &rig.url("/network")).await;
    assert_eq!(network["duplicate_id_heartbeats"], 0, "{network}");

    // One that slipped past the check (a partition healing) is counted by the first.
    let beat = proto::Heartbeat {
        station_id: "gs-a".into(),
        seq: 0,
        t_ns: 1,
    };
    let key = proto::keys::station_heartbeat(&rig.ns, "gs-a");
    for _ in 0..3 {
        session
            .put(&key, proto::encode(&beat).unwrap())
            .await
            .unwrap();
    }
    let deadline = Instant::now() + WAIT;
    loop {
        let (_, network) = get(&rig.http, &rig.url("/network")).await;
        if network["duplicate_id_heartbeats"] == 3 {
            break;
        }
        assert!(Instant::now() < deadline, "{network}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    session.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ready_is_503_with_the_reason_while_the_archive_cannot_write() {
    let scratch = vibrobot_tests::station::scratch_dir("gs-ready");
    let dir = scratch.path().join("missions");
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-gs-ready", 1, move |o| o.archive_dir = Some(archive_dir)).await;
    // No token needed, as for /health: probes of orchestrators carry none.
    let ready = |rig: &Rig| {
        let url = rig.url("/ready");
        let http = rig.http.clone();
        async move {
            let response = http.get(url).send().await.unwrap();
            let status = response.status();
            (status, response.json::<Value>().await.unwrap())
        }
    };
    let (status, body) = ready(&rig).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(body["status"], "ready");
    // The folder goes away (a lost mount, a clean-up gone wrong): not ready, and why.
    std::fs::remove_dir_all(&dir).unwrap();
    let (status, body) = ready(&rig).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["status"], "not_ready");
    let reasons = body["reasons"].to_string();
    assert!(reasons.contains("archive cannot write"), "{reasons}");
    std::fs::create_dir_all(&dir).unwrap();
    let (status, body) = ready(&rig).await;
    assert_eq!(status, StatusCode::OK, "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ready_is_503_while_the_station_starts_then_200() {
    use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
    let hub_endpoint = free_loopback_endpoint().unwrap();
    let _hub = loopback_session(Some(&hub_endpoint), None).await.unwrap();
    let session = loopback_session(None, Some(&hub_endpoint)).await.unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let base = format!("http://{}/api/v1", listener.local_addr().unwrap());
    let scratch = vibrobot_tests::station::scratch_dir("gs-ready-start");
    let options = ground_station::server::StationOptions {
        namespace: "t-gs-ready-start".to_owned(),
        archive_dir: Some(scratch.path().join("missions")),
        ..ground_station::server::StationOptions::new("gs-a", TOKEN)
    };
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(ground_station::server::run(
        listener,
        session,
        options,
        async {
            let _ = stopped.await;
        },
        None,
    ));
    // Probe at once and keep probing: 503 with what it is doing, then 200, never back.
    let http = reqwest::Client::new();
    let mut seen = Vec::new();
    let deadline = Instant::now() + WAIT;
    loop {
        let response = http.get(format!("{base}/ready")).send().await.unwrap();
        let status = response.status();
        let body: Value = response.json().await.unwrap();
        if seen.last().is_none_or(|(s, _)| *s != status) {
            seen.push((status, body));
        }
        if status == StatusCode::OK {
            break;
        }
        assert!(Instant::now() < deadline, "never ready: {seen:?}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(seen.len(), 2, "{seen:?}");
    let (status, body) = &seen[0];
    assert_eq!(*status, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(body["status"], "not_ready");
    assert!(
        body["reasons"][0]
            .as_str()
            .unwrap()
            .starts_with("the station is starting"),
        "{body}"
    );
    // Liveness holds throughout, and the API proper answers now.
    let (status, _) = get(&http, &format!("{base}/health")).await;
    assert_eq!(status, StatusCode::OK);
    let (status, _) = get(&http, &format!("{base}/robots")).await;
    assert_eq!(status, StatusCode::OK);
    let _ = stop.send(());
    tokio::time::timeout(WAIT, task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}

/// `GET /robots/{id}/info` asks the robot there and then: its agent's version, backend
/// and settings, and the robot.toml numbers it models its robot by. A robot that does not
/// answer is 504, one whose answer holds what no robot has is 502, an offline one 503:
/// never an answer the robot did not give.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_says_what_it_is_when_asked() {
    let rig = Rig::start("t-gs-info", 1).await;
    let (status, info) = get(&rig.http, &rig.url("/robots/r1/info")).await;
    assert_eq!(status, StatusCode::OK, "{info}");
    let table1_a = sim_backend::SimConfig::default();
    assert_eq!(info["backend"], "sim", "{info}");
    assert_eq!(info["protocol_version"], proto::PROTOCOL_VERSION, "{info}");
    assert!(
        !info["agent_version"].as_str().unwrap().is_empty(),
        "{info}"
    );
    let expected = [
        (
            "/robot/oscillating_mass_kg",
            table1_a.robot.oscillating_mass_kg,
        ),
        (
            "/robot/spring_stiffness_n_m",
            table1_a.robot.spring_stiffness_n_m,
        ),
        ("/robot/eccentricity_m", table1_a.robot.eccentricity_m),
        ("/robot/motor_max_speed_hz", table1_a.motor.max_speed_hz),
        ("/simulated_surface/mu_static", table1_a.surface.mu_static),
        ("/control_period_s", 0.01),
        ("/telemetry_hz", 50.0),
        ("/failsafe_timeout_s", 0.5),
    ];
    for (field, value) in expected {
        assert_eq!(
            info.pointer(field).and_then(Value::as_f64),
            Some(value),
            "{field}: {info}"
        );
    }
    assert!(info["travel_limits"].is_null(), "{info}");

    // A robot with no info to give (played here: an agent from before the info) is 504,
    // after the ack timeout, not a made-up answer.
    let (old_presence, _states) = rig.played_robot("old").await;
    let (status, error) = get(&rig.http, &rig.url("/robots/old/info")).await;
    assert_eq!(status, StatusCode::GATEWAY_TIMEOUT, "{error}");
    assert_eq!(error["error"]["code"], "no_answer", "{error}");

    // An answer that is not info, or info no robot has, is 502 and shown to nobody.
    let (_forger, _states) = rig.played_robot("forger").await;
    let queryable = rig
        .hub
        .declare_queryable(proto::keys::robot_info(&rig.ns, "forger"))
        .await
        .unwrap();
    let answers: Vec<Vec<u8>> = {
        let mut nan: proto::RobotInfo = serde_json::from_value(info.clone()).unwrap();
        nan.robot.damping_ratio = f64::NAN;
        vec![b"\x05garbage".to_vec(), proto::encode(&nan).unwrap()]
    };
    let key = proto::keys::robot_info(&rig.ns, "forger");
    let answering = tokio::spawn(async move {
        for answer in answers {
            let query = queryable.recv_async().await.unwrap();
            query.reply(&key, answer).await.unwrap();
        }
    });
    for _ in 0..2 {
        let (status, error) = get(&rig.http, &rig.url("/robots/forger/info")).await;
        assert_eq!(status, StatusCode::BAD_GATEWAY, "{error}");
        assert_eq!(error["error"]["code"], "bad_answer", "{error}");
    }
    answering.await.unwrap();

    let (status, error) = get(&rig.http, &rig.url("/robots/nobody/info")).await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{error}");
    assert_eq!(error["error"]["code"], "unknown_robot", "{error}");
    drop(old_presence);
    let deadline = Instant::now() + WAIT;
    loop {
        let (status, error) = get(&rig.http, &rig.url("/robots/old/info")).await;
        if status == StatusCode::SERVICE_UNAVAILABLE {
            assert_eq!(error["error"]["code"], "robot_offline", "{error}");
            break;
        }
        assert!(Instant::now() < deadline, "{status}: {error}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// A robot that did not answer when it came online (its answer lost on a link coming
/// up) is asked again a few seconds later, and its agent shows once it answers: until
/// 2026-12-25 (the day the station began to ask) it was asked only when it came online.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_that_did_not_answer_at_first_is_asked_again() {
    let rig = Rig::start("t-gs-info-again", 1).await;
    let (status, info) = get(&rig.http, &rig.url("/robots/r1/info")).await;
    assert_eq!(status, StatusCode::OK, "{info}");
    let (_presence, _states) = rig.played_robot("late").await;
    let knows = |robot: &str| {
        rig.station
            .handle
            .fleet
            .counts()
            .iter()
            .any(|r| r.id == robot && r.agent.is_some())
    };
    // Past the first question's timeout (the ack timeout, 1 s): unanswered.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(!knows("late"));
    let answer = proto::encode(&serde_json::from_value::<proto::RobotInfo>(info).unwrap()).unwrap();
    let _answering = rig.answering_info("late", answer).await;
    let deadline = Instant::now() + Duration::from_secs(15);
    while !knows("late") {
        assert!(Instant::now() < deadline, "the station never asked again");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
