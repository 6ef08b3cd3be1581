//! `GET /metrics` read by a scraper after a known sequence, and per-client rates.

use futures_util::StreamExt;
use reqwest::StatusCode;
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{post, wait_until, Rig, TOKEN, WAIT};

const FORWARD: &str = r#"{"direction":"forward","speed":1.0}"#;
const VIEWER: &str = "viewer-token-0123456789abcdef";

use vibrobot_tests::exposition_samples as samples;

/// `GET /metrics` with `token`: status, content type, text (also for `hardening`).
pub(crate) async fn scrape(rig: &Rig, token: Option<&str>) -> (StatusCode, String, String) {
    let url = rig.url("").replace("/api/v1", "/metrics");
    let mut request = rig.http.get(url);
    if let Some(token) = token {
        request = request.bearer_auth(token);
    }
    let response = request.send().await.unwrap();
    let status = response.status();
    let content_type = response
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    (status, content_type, response.text().await.unwrap())
}

async fn websocket(
    rig: &Rig,
    query: &str,
) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>> {
    let url = format!(
        "{}{query}",
        rig.url("/robots/r1/ws").replace("http://", "ws://")
    );
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    tokio::time::timeout(WAIT, tokio_tungstenite::connect_async(request))
        .await
        .unwrap()
        .unwrap()
        .0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_scraped_counters_read_exactly_what_happened() {
    let scratch = vibrobot_tests::station::scratch_dir("gs-metrics");
    let dir = scratch.path().join("missions");
    let mut rig = Rig::start_with("t-gs-metrics", 2, move |o| {
        o.archive_dir = Some(dir);
        o.viewer_token = Some(VIEWER.to_owned());
        // Four commands, then the fifth is limited (stops never are).
        o.command_burst = 4.0;
        o.commands_per_s = 0.001;
        o.token_command_burst = 4.0;
        o.token_commands_per_s = 0.001;
    })
    .await;
    let (status, _, _) = scrape(&rig, None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    let (status, content_type, _) = scrape(&rig, Some(VIEWER)).await;
    assert_eq!(status, StatusCode::OK, "a viewer token may scrape");
    assert!(
        content_type.starts_with("application/openmetrics-text"),
        "{content_type}"
    );

    // One throttled client on r1 for the whole sequence.
    let throttled = websocket(&rig, "?hz=5").await;
    let mut agents = std::mem::take(&mut rig.agents).into_iter();
    let _r1 = agents.next().unwrap();
    agents.next().unwrap().stop().await;
    wait_until("r2 offline", WAIT, || {
        rig.station.handle.fleet.online("r2") == Some(false)
    })
    .await;
    let command = |robot: &str| format!("/robots/{robot}/command");
    let fleet = &rig.station.handle.fleet;
    let events = || fleet.events("r1").unwrap().len() as f64;
    let events_at_rest = events();
    for _ in 0..3 {
        let (status, body) = post(&rig.http, &rig.url(&command("r1")), FORWARD).await;
        assert_eq!(status, StatusCode::OK, "{body}");
    }
    // The agent applies commands on its next control tick. On a loaded CI machine that
    // tick came after the stop below, so r1 never left idle and sent no mode event:
    // the stop goes only once the drive has shown up.
    wait_until("r1's drive event", WAIT, || events() > events_at_rest).await;
    let events_driving = events();
    let (status, _) = post(&rig.http, &rig.url(&command("r2")), FORWARD).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "r2 is offline");
    let (status, _) = post(&rig.http, &rig.url(&command("r1")), FORWARD).await;
    assert_eq!(status, StatusCode::TOO_MANY_REQUESTS);
    let (status, _) = post(&rig.http, &rig.url("/robots/r1/stop"), "").await;
    assert_eq!(status, StatusCode::OK);
    // Let the throttle hold back some states.
    tokio::time::sleep(Duration::from_millis(500)).await;

    // The stop changed r1's mode. That event need not have arrived with the reply.
    wait_until("r1's stop event", WAIT, || events() > events_driving).await;
    let (before, events_before) = (fleet.states_received("r1"), events());
    let (status, _, text) = scrape(&rig, Some(TOKEN)).await;
    let (after, events_after) = (fleet.states_received("r1"), events());
    assert_eq!(status, StatusCode::OK);
    let m = samples(&text);
    // Prometheus' own parser reads the exposition as valid OpenMetrics, with the same
    // samples, each family of its type.
    let parsed = vibrobot_tests::python::parse_openmetrics(&text);
    assert_eq!(parsed.samples, m, "{parsed:?}");
    for (family, kind) in [
        ("vibrobot_commands", "counter"),
        ("vibrobot_command_latency_seconds", "histogram"),
        ("vibrobot_robots_online", "gauge"),
        ("vibrobot_build", "info"),
        ("vibrobot_robot", "info"),
    ] {
        assert_eq!(
            parsed.families.get(family).map(String::as_str),
            Some(kind),
            "{family}: {parsed:?}"
        );
    }
    let value = |name: &str| -> f64 {
        *m.get(name)
            .unwrap_or_else(|| panic!("no sample {name} in\n{text}"))
    };
    assert_eq!(value(r#"vibrobot_commands_total{result="accepted"}"#), 4.0);
    assert_eq!(value(r#"vibrobot_commands_total{result="offline"}"#), 1.0);
    assert_eq!(
        value(r#"vibrobot_commands_total{result="rate_limited"}"#),
        1.0
    );
    assert!(!m.contains_key(r#"vibrobot_commands_total{result="timeout"}"#));
    assert_eq!(value("vibrobot_command_latency_seconds_count"), 4.0);
    assert!(value("vibrobot_command_latency_seconds_sum") > 0.0);
    assert_eq!(value("vibrobot_robots_online"), 1.0);
    assert_eq!(value("vibrobot_robots_known"), 2.0);
    assert_eq!(value(r#"vibrobot_robot_online{robot="r1"}"#), 1.0);
    assert_eq!(value(r#"vibrobot_robot_online{robot="r2"}"#), 0.0);
    // Which agent each robot runs, as it said when it came online (r2's stays known).
    for robot in ["r1", "r2"] {
        let info = format!(
            r#"vibrobot_robot_info{{robot="{robot}",agent_version="{}",protocol_version="{}",backend="sim"}}"#,
            env!("CARGO_PKG_VERSION"),
            proto::PROTOCOL_VERSION
        );
        assert_eq!(value(&info), 1.0);
    }
    let r1_states = value(r#"vibrobot_robot_states_received_total{robot="r1"}"#);
    assert!(
        (before as f64..=after as f64).contains(&r1_states),
        "{before} <= {r1_states} <= {after}"
    );
    let r1_events = value(r#"vibrobot_robot_events_received_total{robot="r1"}"#);
    assert!(
        (events_before..=events_after).contains(&r1_events),
        "{events_before} <= {r1_events} <= {events_after}"
    );
    let age = value(r#"vibrobot_robot_state_age_seconds{robot="r1"}"#);
    assert!((0.0..1.0).contains(&age), "r1 publishes at 50 Hz: {age}");
    assert!(value(r#"vibrobot_robot_state_age_seconds{robot="r2"}"#) > age);
    assert_eq!(value("vibrobot_websocket_clients"), 1.0);
    assert_eq!(value("vibrobot_foxglove_clients"), 0.0);
    assert!(
        value(r#"vibrobot_frames_dropped_total{endpoint="websocket",reason="throttled"}"#) > 0.0
    );
    assert!(!m.contains_key(
        r#"vibrobot_frames_dropped_total{endpoint="websocket",reason="slow_client"}"#
    ));
    assert_eq!(value("vibrobot_ingest_dropped_total"), 0.0);
    assert_eq!(value("vibrobot_archive_messages_lost_total"), 0.0);
    let written = value("vibrobot_archive_messages_written_total");
    assert!(
        written > 0.0 && written <= after as f64 * 2.0 + 100.0,
        "{written}"
    );
    assert!(value("vibrobot_archive_written_bytes_total") > written * 100.0);
    assert!(value("vibrobot_archive_file_size_bytes") > 0.0);
    // Two robots' chunks every 100 ms for over half a second: a few closed chunks.
    let index = value("vibrobot_archive_index_bytes");
    assert!((600.0..1e6).contains(&index), "{index}");
    let (_, network) = vibrobot_tests::station::get(&rig.http, &rig.url("/network")).await;
    let peers = network["peers"].as_array().unwrap().len() as f64;
    assert!(peers >= 1.0, "the hub at least: {network}");
    assert_eq!(
        value(r#"vibrobot_zenoh_links{kind="peer"}"#),
        peers,
        "{network}"
    );
    assert_eq!(value(r#"vibrobot_zenoh_links{kind="router"}"#), 0.0);
    assert_eq!(value(r#"vibrobot_build_info{version="0.1.0"}"#), 1.0);

    // The alerting rules of docs/deployment.md are YAML and PromQL, and select metrics
    // this station serves.
    let docs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/deployment.md");
    let rules = vibrobot_tests::python::alert_rules(&docs);
    assert!(rules.contains_key("RobotCarriedAway"), "{rules:?}");
    let served: std::collections::BTreeSet<&str> = m
        .keys()
        .map(|sample| sample.split('{').next().unwrap_or(sample))
        .collect();
    for (alert, metrics) in &rules {
        assert!(!metrics.is_empty(), "{alert} selects no metric");
        for metric in metrics {
            assert!(
                served.contains(metric.as_str()),
                "{alert}: no {metric} in\n{text}"
            );
        }
    }

    drop(throttled);
    let deadline = Instant::now() + WAIT;
    loop {
        let (_, _, text) = scrape(&rig, Some(TOKEN)).await;
        if samples(&text)["vibrobot_websocket_clients"] == 0.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the closed client is still counted"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Frames of `robot` per second of wall time and the events seen, over `window`.
async fn rate_of<S>(socket: &mut S, window: Duration) -> (f64, usize)
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let (mut states, mut events) = (0usize, 0usize);
    let until = tokio::time::Instant::now() + window;
    while let Ok(Some(Ok(message))) = tokio::time::timeout_at(until, socket.next()).await {
        if let Message::Text(text) = message {
            let frame: Value = serde_json::from_str(&text).unwrap();
            match frame["type"].as_str() {
                Some("state") => states += 1,
                Some("event") => events += 1,
                _ => {}
            }
        }
    }
    (states as f64 / window.as_secs_f64(), events)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn hz_5_gets_5_states_a_second_while_another_client_gets_50_and_both_get_events() {
    let rig = Rig::start("t-gs-hz", 1).await;
    for bad in ["?hz=0", "?hz=-3", "?hz=5000", "?hz=fast"] {
        let url = format!("{}{bad}", rig.url("/robots/r1/ws"));
        let response = rig
            .http
            .get(url)
            .bearer_auth(TOKEN)
            .header("connection", "upgrade")
            .header("upgrade", "websocket")
            .header("sec-websocket-version", "13")
            .header("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==")
            .send()
            .await
            .unwrap();
        let status = response.status();
        let body: Value = response.json().await.unwrap();
        assert!(
            status == StatusCode::UNPROCESSABLE_ENTITY || status == StatusCode::BAD_REQUEST,
            "{bad}: {status}"
        );
        assert!(
            body["error"]["message"].as_str().unwrap().contains("hz"),
            "{body}"
        );
    }
    let mut slow = websocket(&rig, "?hz=5").await;
    let mut full = websocket(&rig, "").await;
    // Drives and stops change the robot's mode: events, while both watch.
    let http = rig.http.clone();
    let (drive, stop) = (rig.url("/robots/r1/command"), rig.url("/robots/r1/stop"));
    let commands = tokio::spawn(async move {
        for _ in 0..2 {
            tokio::time::sleep(Duration::from_millis(700)).await;
            post(&http, &drive, FORWARD).await;
            tokio::time::sleep(Duration::from_millis(700)).await;
            post(&http, &stop, "").await;
        }
    });
    let window = Duration::from_secs(4);
    let ((slow_hz, slow_events), (full_hz, full_events)) =
        tokio::join!(rate_of(&mut slow, window), rate_of(&mut full, window));
    commands.await.unwrap();
    eprintln!("hz=5 client {slow_hz:.2} Hz ({slow_events} events); plain client {full_hz:.2} Hz ({full_events} events)");
    assert!((4.0..=6.0).contains(&slow_hz), "{slow_hz}");
    assert!((45.0..=55.0).contains(&full_hz), "{full_hz}");
    assert!(
        slow_events >= 3,
        "the throttled client lost events: {slow_events}"
    );
    assert_eq!(slow_events, full_events, "events are never throttled");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn undecodable_states_and_events_are_counted() {
    let rig = Rig::start("t-gs-malformed", 0).await;
    let malformed = |text: &str| samples(text)["vibrobot_messages_malformed_total"];
    let (_, _, text) = scrape(&rig, Some(TOKEN)).await;
    assert_eq!(malformed(&text), 0.0);
    // Garbage, and a state one field longer than this station's: both undecodable.
    let mut longer = proto::encode(&proto::State::default()).unwrap();
    longer.push(0);
    for (key, payload) in [
        (proto::keys::robot_state(&rig.ns, "x1"), vec![0xFF; 3]),
        (proto::keys::robot_state(&rig.ns, "x1"), longer),
        (
            proto::keys::robot_events(&rig.ns, "x1"),
            b"not an event".to_vec(),
        ),
    ] {
        rig.hub.put(key, payload).await.unwrap();
    }
    let deadline = Instant::now() + WAIT;
    loop {
        let (_, _, text) = scrape(&rig, Some(TOKEN)).await;
        let count = malformed(&text);
        if count == 3.0 {
            break;
        }
        assert!(count < 3.0 && Instant::now() < deadline, "{count} counted");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn error_events_are_counted_by_robot_and_kind() {
    let rig = Rig::start("t-gs-error-events", 1).await;
    rig.station.wait_online("r1").await;
    let event = |kind, level| proto::Event {
        t_ns: 1,
        kind,
        level,
        mode: proto::Mode::Idle,
        message: "from the test".into(),
    };
    use proto::{EventKind as K, Level as L};
    let sent = [
        event(K::CarriedAway, L::Error),
        event(K::CarriedAway, L::Error),
        event(K::Fault, L::Error),
        // Not errors: not counted here.
        event(K::CarriedAway, L::Warning),
        event(K::GoalReached, L::Info),
    ];
    // The kinds alerts watch are there at 0 before any happened: Prometheus'
    // `increase()` needs a sample before the first error to see it.
    let (_, _, text) = scrape(&rig, Some(TOKEN)).await;
    assert_eq!(
        samples(&text)[r#"vibrobot_robot_error_events_total{robot="r1",kind="carried_away"}"#],
        0.0,
        "{text}"
    );
    let events_before = rig.station.handle.fleet.events("r1").unwrap().len();
    for e in &sent {
        rig.hub
            .put(
                proto::keys::robot_events(&rig.ns, "r1"),
                proto::encode(e).unwrap(),
            )
            .await
            .unwrap();
    }
    // An id without a presence token is refused whatever it says.
    rig.hub
        .put(
            proto::keys::robot_events(&rig.ns, "ghost"),
            proto::encode(&sent[0]).unwrap(),
        )
        .await
        .unwrap();
    wait_until("the events taken in", WAIT, || {
        rig.station.handle.fleet.events("r1").unwrap().len() >= events_before + sent.len()
    })
    .await;
    let (status, _, text) = scrape(&rig, Some(TOKEN)).await;
    assert_eq!(status, StatusCode::OK);
    let m = samples(&text);
    let errors: Vec<(&str, f64)> = m
        .iter()
        .filter(|(name, _)| name.starts_with("vibrobot_robot_error_events_total"))
        .map(|(name, value)| (name.as_str(), *value))
        .collect();
    assert_eq!(
        errors,
        [
            (
                r#"vibrobot_robot_error_events_total{robot="r1",kind="carried_away"}"#,
                2.0
            ),
            (
                r#"vibrobot_robot_error_events_total{robot="r1",kind="failsafe"}"#,
                0.0
            ),
            (
                r#"vibrobot_robot_error_events_total{robot="r1",kind="fault"}"#,
                1.0
            ),
            (
                r#"vibrobot_robot_error_events_total{robot="r1",kind="travel_limit"}"#,
                0.0
            ),
        ],
        "{text}"
    );
    let parsed = vibrobot_tests::python::parse_openmetrics(&text);
    assert_eq!(
        parsed
            .families
            .get("vibrobot_robot_error_events")
            .map(String::as_str),
        Some("counter")
    );
}
