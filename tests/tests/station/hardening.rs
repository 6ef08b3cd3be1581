//! What an attacker and a clumsy user found (issue "Hardening"), each kept found: silent
//! sockets, floods, huge numbers, forged ids, rogue answers, tokens in the wrong place,
//! errors outside the JSON format.

use futures_util::{SinkExt, StreamExt};
use reqwest::StatusCode;
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{get, post, Rig, TOKEN, WAIT};

const FORWARD: &str = r#"{"direction":"forward","speed":0.6}"#;

fn addr(rig: &Rig) -> std::net::SocketAddr {
    rig.station.handle.local_addr
}

/// One raw HTTP/1.1 request on a fresh connection; the whole answer as text.
async fn raw_request(rig: &Rig, request: &str) -> String {
    let mut socket = tokio::net::TcpStream::connect(addr(rig)).await.unwrap();
    socket.write_all(request.as_bytes()).await.unwrap();
    let mut answer = Vec::new();
    tokio::time::timeout(WAIT, socket.read_to_end(&mut answer))
        .await
        .expect("no answer")
        .unwrap();
    String::from_utf8_lossy(&answer).into_owned()
}

fn json_body(answer: &str) -> Value {
    let body = answer.split("\r\n\r\n").nth(1).unwrap_or_default();
    serde_json::from_str(body).unwrap_or_else(|e| panic!("not JSON ({e}): {answer}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn silent_sockets_cannot_lock_the_operator_out() {
    let rig = Rig::start_with("t-hard-exhaust", 1, |o| o.http.max_connections = 16).await;
    let (status, _) = post(&rig.http, &rig.url("/robots/r1/command"), FORWARD).await;
    assert_eq!(status, StatusCode::OK);
    // Far more silent sockets than the cap: each holds a connection, says nothing.
    let mut silent = Vec::new();
    for _ in 0..64 {
        silent.push(tokio::net::TcpStream::connect(addr(&rig)).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A fresh client (a new connection) still gets its stop through, quickly.
    let operator = reqwest::Client::new();
    let started = Instant::now();
    let stop = tokio::time::timeout(
        Duration::from_secs(5),
        operator
            .post(rig.url("/robots/r1/stop"))
            .bearer_auth(TOKEN)
            .send(),
    )
    .await
    .expect("the stop hung behind silent sockets")
    .unwrap();
    assert_eq!(stop.status(), StatusCode::OK);
    eprintln!("stop answered in {} ms", started.elapsed().as_millis());
    drop(silent);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_socket_that_never_sends_its_headers_is_closed() {
    let rig = Rig::start_with("t-hard-slow", 0, |o| {
        o.http.header_read_timeout = Duration::from_millis(300);
        o.http.idle_timeout = Duration::from_secs(2);
    })
    .await;
    let mut slow = tokio::net::TcpStream::connect(addr(&rig)).await.unwrap();
    slow.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let mut rest = Vec::new();
    let closed = tokio::time::timeout(Duration::from_secs(5), slow.read_to_end(&mut rest)).await;
    assert!(closed.is_ok(), "a half-sent request kept its socket open");
    // A keep-alive connection that goes quiet is closed after the idle timeout.
    let mut idle = tokio::net::TcpStream::connect(addr(&rig)).await.unwrap();
    idle.write_all(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut answer = vec![0u8; 4096];
    let n = idle.read(&mut answer).await.unwrap();
    assert!(String::from_utf8_lossy(&answer[..n]).starts_with("HTTP/1.1 200"));
    let closed = tokio::time::timeout(Duration::from_secs(8), async {
        loop {
            if idle.read(&mut answer).await.unwrap_or(0) == 0 {
                return;
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "an idle keep-alive connection stayed open");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_flooding_client_never_blocks_another_clients_commands_or_any_stop() {
    let rig = Rig::start_with("t-hard-flood", 1, |o| {
        o.command_burst = 5.0;
        o.commands_per_s = 0.01;
    })
    .await;
    let flooder = reqwest::Client::new();
    let command = rig.url("/robots/r1/command");
    let mut limited = false;
    for _ in 0..20 {
        let (status, _) = post(&flooder, &command, FORWARD).await;
        limited |= status == StatusCode::TOO_MANY_REQUESTS;
    }
    assert!(limited, "the flooding connection was never limited");
    // Same address, another connection: its command and its stop go through.
    let other = reqwest::Client::new();
    let (status, body) = post(&other, &command, FORWARD).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let (status, body) = post(&flooder, &rig.url("/robots/r1/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "the flooder's stop: {body}");
    let (status, body) = post(&other, &rig.url("/robots/r1/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn websocket_commands_are_limited_per_connection_but_stops_are_not() {
    let rig = Rig::start_with("t-hard-wsflood", 1, |o| {
        o.command_burst = 10.0;
        o.commands_per_s = 0.01;
    })
    .await;
    let url = format!("{}/ws", rig.station.base.replacen("http://", "ws://", 1));
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    let (mut socket, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    let drive = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":0.5}"#;
    let stop = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":0.0}"#;
    let plain_stop = r#"{"type":"stop","robot_id":"r1"}"#;
    for _ in 0..300 {
        socket.send(Message::Text(drive.into())).await.unwrap();
    }
    for _ in 0..4 {
        socket.send(Message::Text(stop.into())).await.unwrap();
    }
    socket.send(Message::Text(plain_stop.into())).await.unwrap();
    let (mut acks, mut limited) = (0, 0);
    let deadline = Instant::now() + WAIT;
    while acks + limited < 305 && Instant::now() < deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(Some(Ok(Message::Text(text)))) = tokio::time::timeout(left, socket.next()).await
        else {
            continue;
        };
        let frame: Value = serde_json::from_str(text.as_str()).unwrap();
        match frame["type"].as_str() {
            Some("ack") => acks += 1,
            Some("error") if frame["error"]["code"] == "rate_limited" => limited += 1,
            _ => {}
        }
    }
    eprintln!("{acks} acks, {limited} refused");
    assert!(limited >= 250, "only {limited} of 300 commands refused");
    assert!(acks >= 5, "the stops were not all answered: {acks} acks");
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(rig.agents[0].sim.lock().rotor_setpoint_hz(), 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn huge_replay_offsets_are_422_and_leave_no_replay() {
    let scratch = vibrobot_tests::station::scratch_dir("hard-replay");
    let dir = scratch.path().to_owned();
    let rig = Rig::start_with("t-hard-replay", 1, |o| o.archive_dir = Some(dir)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (status, mission) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED, "{mission}");
    let (_, missions) = get(&rig.http, &rig.url("/missions")).await;
    let finished = missions
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["recording"] == false)
        .expect("a finished mission")["name"]
        .as_str()
        .unwrap()
        .to_owned();
    for offset in ["1e300", "-1", "1e16"] {
        let body = format!(r#"{{"mission":"{finished}","start_offset_s":{offset}}}"#);
        let (status, body) = post(&rig.http, &rig.url("/replays"), &body).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{offset}: {body}");
        assert!(body["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("start_offset_s"));
    }
    let (_, replays) = get(&rig.http, &rig.url("/replays")).await;
    assert_eq!(replays, serde_json::json!([]), "a ghost replay was left");
    let body = format!(r#"{{"mission":"{finished}","loop":true}}"#);
    let (status, replay) = post(&rig.http, &rig.url("/replays"), &body).await;
    assert_eq!(status, StatusCode::CREATED, "{replay}");
    let seek = rig.url(&format!("/replays/{}/seek", replay["id"]));
    let (status, body) = post(&rig.http, &seek, r#"{"offset_s":1e300}"#).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    let (status, _) = post(&rig.http, &seek, r#"{"offset_s":0.1}"#).await;
    assert_eq!(status, StatusCode::OK, "the station survived");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_replay_takes_its_place_before_its_file_is_read_and_a_failed_one_gives_it_back() {
    let scratch = vibrobot_tests::station::scratch_dir("hard-replay-slots");
    let dir = scratch.path().to_owned();
    let rig = Rig::start_with("t-hard-slots", 1, |o| o.archive_dir = Some(dir.clone())).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (status, mission) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED, "{mission}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (status, stopped) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{stopped}");
    let good = stopped["name"].as_str().unwrap().to_owned();
    let bad = "mission-20260101T000000Z-000.mcap";
    std::fs::write(dir.join(bad), b"not an mcap file at all").unwrap();
    let start = |name: &str| format!(r#"{{"mission":"{name}","loop":true}}"#);

    // A file that cannot be replayed gives its place back, every time.
    for _ in 0..20 {
        let (status, body) = post(&rig.http, &rig.url("/replays"), &start(bad)).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
        assert_eq!(body["error"]["code"], "unreadable_mission", "{body}");
    }
    let (_, replays) = get(&rig.http, &rig.url("/replays")).await;
    assert_eq!(
        replays,
        serde_json::json!([]),
        "a failed start kept a place"
    );
    for _ in 0..ground_station::api::MAX_REPLAYS {
        let (status, body) = post(&rig.http, &rig.url("/replays"), &start(&good)).await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
    }
    let (_, replays) = get(&rig.http, &rig.url("/replays")).await;
    let replays = replays.as_array().unwrap();
    assert_eq!(replays.len(), ground_station::api::MAX_REPLAYS);
    assert!(
        replays.iter().all(|r| r["loading"] == false),
        "started replays still loading: {replays:?}"
    );
    // All places taken: refused before the file is read (it was read first, and this
    // said "unreadable", each refused start reading a whole file).
    let (status, body) = post(&rig.http, &rig.url("/replays"), &start(bad)).await;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS, "{body}");
    assert_eq!(body["error"]["code"], "too_many_replays", "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn forged_robot_ids_do_not_enter_the_fleet_and_wildcards_drive_nothing() {
    let rig = Rig::start("t-hard-forged", 2).await;
    let forger = &rig.hub;
    let state = proto::encode(&proto::State::default()).unwrap();
    for i in 0..200 {
        forger
            .put(format!("{}/robots/forged{i}/state", rig.ns), state.clone())
            .await
            .unwrap();
    }
    let long_id = "x".repeat(200);
    let _long = forger
        .liveliness()
        .declare_token(format!("{}/robots/{long_id}", rig.ns))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_, robots) = get(&rig.http, &rig.url("/robots")).await;
    let ids: Vec<&str> = robots
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["r1", "r2"]);
    assert!(
        rig.station.handle.fleet.refused() > 0,
        "refusals are not counted"
    );
    // `*` and `**` are key-expression wildcards: never robot ids.
    for path in ["/robots/%2A/command", "/robots/%2A%2A/command"] {
        let (status, body) = post(&rig.http, &rig.url(path), FORWARD).await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{path}: {body}");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    for agent in &rig.agents {
        assert_eq!(
            agent.sim.lock().rotor_setpoint_hz(),
            0.0,
            "{} drove",
            agent.id
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_answer_that_is_not_the_commands_ack_is_not_a_200() {
    let rig = Rig::start("t-hard-rogue", 0).await;
    let rogue = &rig.hub;
    let _presence = rogue
        .liveliness()
        .declare_token(format!("{}/robots/r9", rig.ns))
        .await
        .unwrap();
    let queryable = rogue
        .declare_queryable(proto::keys::robot_commands(&rig.ns, "r9"))
        .await
        .unwrap();
    let answering = tokio::spawn(async move {
        while let Ok(query) = queryable.recv_async().await {
            let ack = proto::Ack::accepted(999_999);
            let _ = query
                .reply(query.key_expr().clone(), proto::encode(&ack).unwrap())
                .await;
        }
    });
    rig.station.wait_online("r9").await;
    let (status, body) = post(&rig.http, &rig.url("/robots/r9/command"), FORWARD).await;
    assert_eq!(status, StatusCode::GATEWAY_TIMEOUT, "{body}");
    answering.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn tokens_are_taken_from_the_header_on_rest_routes_in_any_case() {
    let rig = Rig::start("t-hard-tokens", 1).await;
    let http = &rig.http;
    let in_query = http
        .get(rig.url(&format!("/robots?access_token={TOKEN}")))
        .send()
        .await
        .unwrap();
    assert_eq!(in_query.status(), StatusCode::UNAUTHORIZED);
    let as_protocol = http
        .post(rig.url("/robots/r1/stop"))
        .header("upgrade", "websocket")
        .header("sec-websocket-protocol", format!("vibrobot.bearer.{TOKEN}"))
        .send()
        .await
        .unwrap();
    assert_eq!(as_protocol.status(), StatusCode::UNAUTHORIZED);
    for scheme in ["bearer", "BEARER", "Bearer"] {
        let answer = http
            .get(rig.url("/robots"))
            .header("authorization", format!("{scheme} {TOKEN}"))
            .send()
            .await
            .unwrap();
        assert_eq!(answer.status(), StatusCode::OK, "{scheme}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn every_error_is_in_the_json_format() {
    let rig = Rig::start("t-hard-json", 1).await;
    let auth = format!("Authorization: Bearer {TOKEN}\r\n");
    let cases = [
        (
            format!("DELETE /api/v1/robots HTTP/1.1\r\nHost: x\r\n{auth}Connection: close\r\n\r\n"),
            "405",
            "method_not_allowed",
        ),
        (
            format!(
                "GET /api/v1/robots/{} HTTP/1.1\r\nHost: x\r\n{auth}Connection: close\r\n\r\n",
                "a".repeat(10_000)
            ),
            "414",
            "uri_too_long",
        ),
        (
            format!(
                "GET /api/v1/robots HTTP/1.1\r\nHost: x\r\n{auth}X-Pad: {}\r\nConnection: close\r\n\r\n",
                "p".repeat(20_000)
            ),
            "431",
            "headers_too_large",
        ),
        (
            format!("GET /api/v1/robots/%FF%FE HTTP/1.1\r\nHost: x\r\n{auth}Connection: close\r\n\r\n"),
            "400",
            "bad_request",
        ),
        (
            format!("GET /api/v1/ws HTTP/1.1\r\nHost: x\r\n{auth}Connection: close\r\n\r\n"),
            "4",
            "",
        ),
    ];
    for (request, status, code) in cases {
        let answer = raw_request(&rig, &request).await;
        let line = answer.lines().next().unwrap_or_default().to_owned();
        assert!(
            line.starts_with(&format!("HTTP/1.1 {status}")),
            "{line} for {}",
            &request[..40]
        );
        let body = json_body(&answer);
        assert!(body["error"]["message"].is_string(), "{answer}");
        if !code.is_empty() {
            assert_eq!(body["error"]["code"], code, "{answer}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_on_the_stations_own_heartbeat_key_is_not_a_duplicate_station() {
    let rig = Rig::start("t-hard-beatgarbage", 0).await;
    for _ in 0..20 {
        rig.hub
            .put(
                format!("{}/stations/gs-a/heartbeat", rig.ns),
                vec![0xffu8; 7],
            )
            .await
            .unwrap();
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, network) = get(&rig.http, &rig.url("/network")).await;
    assert_eq!(network["duplicate_id_heartbeats"], 0, "{network}");
    assert_eq!(network["ingest_dropped"], 0, "{network}");
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_missions_route_never_follows_a_link_out_of_the_archive() {
    let scratch = vibrobot_tests::station::scratch_dir("hard-symlink");
    let dir = scratch.path().join("missions");
    std::fs::create_dir_all(&dir).unwrap();
    let secret = scratch.path().join("secret.mcap");
    std::fs::write(&secret, "not for the API").unwrap();
    std::os::unix::fs::symlink(&secret, dir.join("mission-00000000T000000Z.mcap")).unwrap();
    let archive = dir.clone();
    let rig = Rig::start_with("t-hard-symlink", 0, |o| o.archive_dir = Some(archive)).await;
    let (status, body) = get(
        &rig.http,
        &rig.url("/missions/mission-00000000T000000Z.mcap/mcap"),
    )
    .await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
    let (_, missions) = get(&rig.http, &rig.url("/missions")).await;
    assert!(
        !missions.to_string().contains("mission-00000000T000000Z"),
        "{missions}"
    );
}

/// A client message over 64 KiB ends that socket instead of being buffered (tungstenite
/// alone would take 64 MiB); the station and other sockets carry on.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_message_over_64_kib_ends_that_socket_and_no_other() {
    let rig = Rig::start("t-hard-wsbig", 1).await;
    let mut big = rig.websocket("/ws").await;
    let mut other = rig.websocket("/ws").await;
    let padding = "x".repeat(65 * 1024);
    let huge = format!(r#"{{"type":"stop","robot_id":"r1","padding":"{padding}"}}"#);
    // Sending may itself fail once the station has closed: only the outcome counts.
    let _ = big.send(Message::Text(huge.into())).await;
    let ended = tokio::time::timeout(WAIT, async {
        loop {
            match big.next().await {
                Some(Ok(Message::Close(_))) | Some(Err(_)) | None => break,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(ended.is_ok(), "the socket that sent 65 KiB is still open");
    // The other socket still gets frames and may still command.
    let stop = r#"{"type":"stop","robot_id":"r1"}"#;
    other.send(Message::Text(stop.into())).await.unwrap();
    let acked = tokio::time::timeout(WAIT, async {
        loop {
            if let Some(Ok(Message::Text(text))) = other.next().await {
                let frame: Value = serde_json::from_str(text.as_str()).unwrap();
                if frame["type"] == "ack" {
                    break frame;
                }
            }
        }
    })
    .await
    .expect("the other socket got no ack");
    assert_eq!(acked["result"], "accepted", "{acked}");
    // A message just under the limit is answered as usual.
    let padding = "x".repeat(60 * 1024);
    let near = format!(r#"{{"type":"stop","robot_id":"r1","padding":"{padding}"}}"#);
    other.send(Message::Text(near.into())).await.unwrap();
    let answered = tokio::time::timeout(WAIT, async {
        loop {
            if let Some(Ok(Message::Text(text))) = other.next().await {
                let frame: Value = serde_json::from_str(text.as_str()).unwrap();
                if frame["type"] == "ack" || frame["type"] == "error" {
                    break frame;
                }
            }
        }
    })
    .await
    .expect("a 60 KiB message got no answer");
    assert_eq!(answered["type"], "ack", "{answered}");
}

/// A `/ws` client whose socket buffers next to nothing, for a test not to read from.
async fn deaf_websocket(rig: &Rig) -> tokio_tungstenite::WebSocketStream<tokio::net::TcpStream> {
    let url = format!("{}/ws", rig.station.base.replacen("http://", "ws://", 1));
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = socket.connect(rig.station.handle.local_addr).await.unwrap();
    tokio_tungstenite::client_async(request, stream)
        .await
        .unwrap()
        .0
}

/// A client that stops reading (a frozen browser tab, a phone gone under a bridge)
/// fills its socket with states; the station must still read its stop. A serve loop
/// blocked on writing to that socket never would.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_client_that_never_reads_can_still_stop_its_robot() {
    let rig = Rig::start_bursting("t-hard-wsdeaf", 1).await;
    let mut deaf = deaf_websocket(&rig).await;
    let drive = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":0.6}"#;
    deaf.send(Message::Text(drive.into())).await.unwrap();
    let sim = rig.agents[0].sim.clone();
    vibrobot_tests::station::wait_until("r1 driving", WAIT, || {
        sim.lock().rotor_setpoint_hz() > 0.0
    })
    .await;
    // States from a second robot until the deaf client's socket is surely full.
    let (_presence, publisher) = rig.played_robot("chatty").await;
    vibrobot_tests::station::publish_burst(&publisher, 20_000).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(sim.lock().rotor_setpoint_hz() > 0.0, "r1 stopped by itself");
    deaf.send(Message::Text(r#"{"type":"stop","robot_id":"r1"}"#.into()))
        .await
        .unwrap();
    vibrobot_tests::station::wait_until("r1 stopped by the deaf client", WAIT, || {
        sim.lock().rotor_setpoint_hz() == 0.0
    })
    .await;
}

/// A client that takes nothing more (a peer gone without a word, a stuck program) is let
/// go once a write has waited `WRITE_STALL` (and its bytes' time at the slowest rate
/// served) for it: its session, with its feed and its
/// place among the clients, was held as long as the TCP connection lived — for a peer
/// that reads nothing but keeps its connection up, for ever.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_client_that_takes_nothing_more_is_let_go() {
    let rig = Rig::start_bursting("t-hard-wsstall", 1).await;
    let _deaf = deaf_websocket(&rig).await;
    let clients = || async {
        let (_, _, text) = super::metrics::scrape(&rig, Some(TOKEN)).await;
        vibrobot_tests::exposition_samples(&text)["vibrobot_websocket_clients"]
    };
    assert_eq!(clients().await, 1.0);
    // States until the deaf client's socket is surely full.
    let (_presence, publisher) = rig.played_robot("chatty").await;
    vibrobot_tests::station::publish_burst(&publisher, 20_000).await;
    let stalled = Instant::now();
    // A write of a batch (at most 256 states, well under 1 MiB) may wait this long.
    let deadline = stalled + ground_station::api::write_limit(1 << 20) + WAIT;
    while clients().await != 0.0 {
        assert!(
            Instant::now() < deadline,
            "a client that took nothing for {:?} is still served",
            stalled.elapsed()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// "Stop all" from one socket: a stop to each of 100 robots at once, each slow to ack,
/// reaches every one of them, on `/ws` and on Foxglove's endpoint alike. Until
/// 2026-12-23 a socket held at most 64 stops waiting for their acks and refused the
/// rest as `rate_limited`: a fleet's stop left a third of it driving.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_stop_to_every_robot_at_once_on_one_socket_reaches_every_robot() {
    const ROBOTS: usize = 100;
    let rig = Rig::start("t-hard-stopall", 0).await;
    let heard = vibrobot_tests::station::Heard::default();
    let mut robots = Vec::new();
    for i in 1..=ROBOTS {
        robots.push(rig.slow_robot(&format!("r{i}"), heard.clone()).await);
    }
    for i in 1..=ROBOTS {
        rig.station.wait_online(&format!("r{i}")).await;
    }

    // /ws: one stop message per robot, as a console's "stop all" sends them.
    let mut socket = rig.websocket("/ws").await;
    for i in 1..=ROBOTS {
        let stop = format!(r#"{{"type":"stop","robot_id":"r{i}"}}"#);
        socket.send(Message::Text(stop.into())).await.unwrap();
    }
    let mut replies = std::collections::BTreeMap::<String, usize>::new();
    let deadline = Instant::now() + WAIT;
    while replies.values().sum::<usize>() < ROBOTS && Instant::now() < deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(Some(Ok(Message::Text(text)))) = tokio::time::timeout(left, socket.next()).await
        else {
            continue;
        };
        let frame: Value = serde_json::from_str(text.as_str()).unwrap();
        let reply = match frame["type"].as_str() {
            Some("ack") => format!("ack {}", frame["result"]),
            Some("error") => format!("error {}", frame["error"]["code"]),
            _ => continue,
        };
        *replies.entry(reply).or_default() += 1;
    }
    assert_eq!(
        replies,
        [("ack \"accepted\"".to_owned(), ROBOTS)].into(),
        "replies to {ROBOTS} stops"
    );
    let stops = |heard: &vibrobot_tests::station::Heard| {
        let heard = heard.lock().unwrap();
        let stop = |kind: &proto::CommandKind| match kind {
            proto::CommandKind::Stop => true,
            proto::CommandKind::Drive { speed, .. } => *speed == 0.0,
            _ => false,
        };
        assert!(heard.iter().all(stop), "{heard:?}");
        heard.len()
    };
    assert_eq!(stops(&heard), ROBOTS);

    // Foxglove: a stop (speed 0) on each robot's command channel, one client.
    let mut client = vibrobot_tests::foxglove::FoxgloveClient::connect(
        &rig.station.base,
        Some(TOKEN),
        "foxglove.sdk.v1",
    )
    .await
    .unwrap();
    let channels: Vec<Value> = (1..=ROBOTS)
        .map(|i| serde_json::json!({"id": i, "topic": format!("/robots/r{i}/command"), "encoding": "json", "schemaName": "vibrobot.Drive"}))
        .collect();
    client
        .send(serde_json::json!({"op": "advertise", "channels": channels}))
        .await;
    let stop = br#"{"direction":"forward","speed":0.0}"#;
    for i in 1..=ROBOTS as u32 {
        client.publish(i, stop).await;
    }
    let deadline = Instant::now() + WAIT;
    while stops(&heard) < 2 * ROBOTS {
        assert!(
            Instant::now() < deadline,
            "the robots heard {} of {} stops",
            stops(&heard),
            2 * ROBOTS
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Nothing refused: no error status came back.
    let mut refused = Vec::new();
    let quiet_until = Instant::now() + Duration::from_millis(800);
    while let Some(incoming) = client
        .next_within(quiet_until.saturating_duration_since(Instant::now()))
        .await
    {
        if let vibrobot_tests::foxglove::Incoming::Json(m) = incoming {
            if m["op"] == "status" && m["level"] == 2 {
                refused.push(m["message"].clone());
            }
        }
    }
    assert!(refused.is_empty(), "{refused:?}");
    for (_, answering) in robots {
        answering.abort();
    }
}

/// Stops for one robot whose stop still waits for its ack fold into one more stop, sent
/// when the ack comes, so a socket holds one stop task per robot however many stops it
/// sends; each stop is still answered, and a drive sent between two stops never has
/// the last word.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn stops_for_a_robot_still_stopping_fold_into_one_more_and_each_is_answered() {
    let rig = Rig::start("t-hard-stopfold", 0).await;
    let heard = vibrobot_tests::station::Heard::default();
    let (_presence, answering) = rig.slow_robot("r1", heard.clone()).await;
    rig.station.wait_online("r1").await;
    let mut socket = rig.websocket("/ws").await;
    let stop = r#"{"type":"stop","robot_id":"r1"}"#;
    let drive = r#"{"type":"command","robot_id":"r1","direction":"forward","speed":0.5}"#;
    socket.send(Message::Text(stop.into())).await.unwrap();
    // The first stop is on its way before the drive and the next stops are read.
    let deadline = Instant::now() + WAIT;
    while heard.lock().unwrap().is_empty() {
        assert!(Instant::now() < deadline, "the first stop never came");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    socket.send(Message::Text(drive.into())).await.unwrap();
    for _ in 0..49 {
        socket.send(Message::Text(stop.into())).await.unwrap();
    }
    let mut acks = 0;
    let deadline = Instant::now() + WAIT;
    while acks < 51 && Instant::now() < deadline {
        let left = deadline.saturating_duration_since(Instant::now());
        let Ok(Some(Ok(Message::Text(text)))) = tokio::time::timeout(left, socket.next()).await
        else {
            continue;
        };
        let frame: Value = serde_json::from_str(text.as_str()).unwrap();
        assert_eq!(frame["type"], "ack", "{frame}");
        acks += 1;
    }
    assert_eq!(acks, 51, "50 stops and a drive, each answered");
    let heard = heard.lock().unwrap().clone();
    assert_eq!(
        heard,
        [
            proto::CommandKind::Stop,
            proto::CommandKind::Drive {
                direction: proto::Direction::Forward,
                speed: 0.5
            },
            proto::CommandKind::Stop,
        ],
        "the robot heard the first stop, the drive, and one stop for the 49 after it"
    );
    answering.abort();
}

/// The station's counter `name` (without `vibrobot_` and `_total`), 0 if absent.
async fn station_counter(rig: &Rig, name: &str) -> f64 {
    let (_, _, text) = crate::metrics::scrape(rig, Some(TOKEN)).await;
    let samples = vibrobot_tests::exposition_samples(&text);
    samples
        .get(&format!("vibrobot_{name}_total"))
        .copied()
        .unwrap_or(0.0)
}

/// A robot flooding its own state key (the ACL lets a robot publish there) filled the
/// ingest queue and crowded out every other robot's states: every one of its states
/// went in. Past twice the fastest telemetry an agent sends, they are now dropped
/// before the queue and counted, and the other robot is seen as before.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_robot_flooding_its_state_key_is_held_to_its_share_before_the_queue() {
    const SENT: u64 = 20_000;
    // The station's own cap, as `serve` and `demo` keep it.
    let rig = Rig::start_with("t-gs-flood", 1, |o| {
        o.states_per_robot_s = ground_station::state_rate::MAX_STATES_PER_S
    })
    .await;
    let publisher = rig
        .hub
        .declare_publisher(proto::keys::robot_state(&rig.ns, "flood"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let started = Instant::now();
    for seq in 0..SENT {
        let state = proto::State {
            seq,
            ..proto::State::default()
        };
        publisher.put(proto::encode(&state).unwrap()).await.unwrap();
    }
    let elapsed = started.elapsed().as_secs_f64();
    // Every one arrives: taken in (and refused, the id has no presence token) or
    // dropped for its rate.
    let deadline = Instant::now() + WAIT;
    let (taken, over) = loop {
        let taken = station_counter(&rig, "messages_refused").await;
        let over = station_counter(&rig, "states_over_rate").await;
        if taken + over >= SENT as f64 || Instant::now() > deadline {
            break (taken, over);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    // The station took them in between the first put and now: a second's worth at
    // once, then the rate, over at most that long.
    let window = started.elapsed().as_secs_f64();
    let share = ground_station::state_rate::MAX_STATES_PER_S * (1.0 + window);
    eprintln!(
        "{SENT} states put in {elapsed:.2} s, all in by {window:.2} s: {taken} taken in, {over} over the rate"
    );
    assert!(
        share < SENT as f64,
        "too slow ({window:.2} s) for the cap to show"
    );
    assert!(taken <= share, "{taken} of {SENT} taken in ({window:.2} s)");
    assert_eq!(
        taken + over,
        SENT as f64,
        "every state is taken in or counted"
    );
    let (status, r1) = get(&rig.http, &rig.url("/robots/r1")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(r1["online"], true, "{r1}");
}
