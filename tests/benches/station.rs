//! Station throughput and latency: `cargo build --release --bins && cargo bench -p
//! vibrobot-tests --bench station` (`-- --foxglove` for section 3 alone).
//!
//! 1. HTTP command round trip (POST → Zenoh query → agent ack → HTTP answer) over 1,000
//!    sequential commands to one simulated agent on loopback. Targets p50 ≤ 2 ms,
//!    p99 ≤ 10 ms.
//! 2. 100 robots at 50 Hz, published from a separate process (synthetic state
//!    publishers, not 100 controllers), followed by one WebSocket client on `/ws`:
//!    telemetry latency publish → WebSocket receipt (target p99 ≤ 10 ms), lost states
//!    (target zero) and the station process's CPU and memory. Twice: peer to peer, then with the
//!    publishers and a second station as clients of a `ground-station router` process.
//! 3. The same 100 robots followed by 10 Foxglove WebSocket protocol clients in another
//!    process, each subscribed to every robot's state: publish → client latency, states
//!    lost, and the station process's CPU (clients and publishers are elsewhere).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
use futures_util::StreamExt;
use ground_station::server::{self, StationOptions};
use proto::{keys, State};
use robot_agent::sim_agent::SimAgent;
use sim_backend::SimConfig;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::stats::{memory_mib, percentile_us};

const TOKEN: &str = "bench-token-0123456789abcdef";
const NS: &str = "bench";

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat[stat.rfind(')')? + 2..].split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Child process: `robots` state publishers at 50 Hz for `seconds`, stamped with the
/// Unix time of publication in `t_ns`. Prints how many states each sent.
async fn publish_robots(endpoint: &str, robots: usize, seconds: f64, client: bool) {
    let session = if client {
        open_client(endpoint).await
    } else {
        loopback_session(None, Some(endpoint)).await.unwrap()
    };
    let mut publishers = Vec::new();
    // A presence token each: the station takes states only from robots that have one.
    let mut tokens = Vec::new();
    for i in 0..robots {
        tokens.push(
            session
                .liveliness()
                .declare_token(keys::robot_presence(NS, &format!("s{i:03}")))
                .await
                .unwrap(),
        );
        publishers.push(
            session
                .declare_publisher(keys::robot_state(NS, &format!("s{i:03}")))
                .await
                .unwrap(),
        );
    }
    // Let the station's subscription reach this session before counting.
    tokio::time::sleep(Duration::from_secs(2)).await;
    // Robots are not synchronised: spread each 20 ms round over 1 ms slots.
    let mut interval = tokio::time::interval(Duration::from_millis(1));
    let per_slot = robots.div_ceil(20);
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        for slot in 0..20 {
            interval.tick().await;
            for publisher in publishers.iter().skip(slot * per_slot).take(per_slot) {
                let state = State {
                    t_ns: unix_ns(),
                    seq: sent,
                    ..State::default()
                };
                publisher.put(proto::encode(&state).unwrap()).await.unwrap();
            }
        }
        sent += 1;
    }
    println!("{sent}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    drop(tokens);
    session.close().await.unwrap();
}

/// A station on `session`, serving HTTP on a free loopback port.
async fn start_station(session: zenoh::Session, id: &str) -> server::StationHandle {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let options = StationOptions {
        namespace: NS.to_owned(),
        commands_per_s: 1e9,
        command_burst: 1e9,
        ..StationOptions::new(id, TOKEN)
    };
    let (ready, handle) = tokio::sync::oneshot::channel();
    tokio::spawn(server::run(
        listener,
        session,
        options,
        std::future::pending(),
        Some(ready),
    ));
    handle.await.unwrap()
}

/// A client-mode session through the router at `endpoint`, retried while it starts.
async fn open_client(endpoint: &str) -> zenoh::Session {
    let args = fleet_link::ZenohArgs {
        mode: Some(fleet_link::ZenohMode::Client),
        connect: vec![endpoint.to_owned()],
        no_multicast_scouting: true,
        ..Default::default()
    };
    for _ in 0..50 {
        if let Ok(session) = zenoh::open(args.to_config().unwrap()).await {
            return session;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("no router at {endpoint}");
}

/// 100 robots at 50 Hz published by a child process on `endpoint` (`mode`: peer or
/// client), followed by one WebSocket client of the station.
async fn fleet(handle: &server::StationHandle, endpoint: &str, mode: &str, quick: bool) {
    let robots = 100;
    let seconds = if quick { 3.0 } else { 10.0 };
    let mut request = format!("ws://{}/api/v1/ws", handle.local_addr)
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    let (mut socket, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    let child = tokio::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--publish-robots",
            endpoint,
            &robots.to_string(),
            &seconds.to_string(),
            mode,
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The same latency one step earlier, at the station's internal feed.
    let mut feed = handle.fleet.subscribe().states;
    let expected_frames = (seconds * 50.0) as usize * robots;
    let feed_latencies = tokio::spawn(async move {
        let mut latencies = Vec::new();
        while let Ok(frame) = feed.recv().await {
            let value: serde_json::Value = serde_json::from_str(&frame.json).unwrap();
            if let Some(sent) = value["t_ns"].as_u64() {
                latencies.push(unix_ns().saturating_sub(sent));
            }
            if latencies.len() >= expected_frames {
                break;
            }
        }
        latencies.sort_unstable();
        latencies
    });
    let mut latencies = Vec::new();
    let mut dropped_frames = 0u64;
    let cpu_start = process_cpu_s();
    let wall_start = Instant::now();
    let collect = async {
        while let Some(Ok(message)) = socket.next().await {
            let Message::Text(text) = message else {
                continue;
            };
            let frame: serde_json::Value = serde_json::from_str(&text).unwrap();
            match frame["type"].as_str() {
                Some("state") => {
                    let sent = frame["t_ns"].as_u64().unwrap();
                    latencies.push(unix_ns().saturating_sub(sent));
                }
                Some("dropped") => dropped_frames += frame["count"].as_u64().unwrap(),
                _ => {}
            }
        }
    };
    let output = tokio::select! {
        output = child.wait_with_output() => output.unwrap(),
        () = collect => panic!("websocket closed"),
    };
    let wall = wall_start.elapsed().as_secs_f64();
    let cpu = process_cpu_s()
        .zip(cpu_start)
        .map(|(end, start)| end - start);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sent_each: u64 = String::from_utf8_lossy(&output.stdout)
        .trim()
        .parse()
        .unwrap();
    let received: u64 = (0..robots)
        .map(|i| handle.fleet.states_received(&format!("s{i:03}")))
        .sum();
    latencies.sort_unstable();
    println!(
        "  {robots} robots x 50 Hz for {seconds:.0} s: {} states sent, {} received by the station, {} lost",
        sent_each * robots as u64,
        received,
        (sent_each * robots as u64).saturating_sub(received)
    );
    println!(
        "  telemetry latency publish -> WebSocket ({} frames, {} dropped): p50 {:.2} ms, p99 {:.2} ms",
        latencies.len(),
        dropped_frames,
        percentile_us(&latencies, 0.5) / 1000.0,
        percentile_us(&latencies, 0.99) / 1000.0
    );
    if let Some(cpu) = cpu {
        println!(
            "  station process CPU (incl. the WebSocket client) {:.1} % of one core",
            100.0 * cpu / wall
        );
    }
    if let (Some(rss), Some(peak)) = (memory_mib("self", "VmRSS:"), memory_mib("self", "VmHWM:")) {
        println!("  station process RSS {rss:.1} MiB, peak so far {peak:.1} MiB");
    }
    let at_feed = feed_latencies.await.unwrap();
    println!(
        "  of which publish -> station feed: p50 {:.2} ms, p99 {:.2} ms",
        percentile_us(&at_feed, 0.5) / 1000.0,
        percentile_us(&at_feed, 0.99) / 1000.0
    );
}

/// Child process: `clients` Foxglove clients of the station at `base`, each subscribed
/// to the states of `robots` robots, until no state came for 2 s. Prints one line:
/// states received in all, latency p50 and p99 (ms), loss warnings.
async fn foxglove_clients(base: &str, clients: usize, robots: usize) {
    use vibrobot_tests::foxglove::{FoxgloveClient, Incoming};
    let mut tasks = Vec::new();
    for _ in 0..clients {
        let base = base.to_owned();
        tasks.push(tokio::spawn(async move {
            let mut client = FoxgloveClient::connect(&base, Some(TOKEN), "foxglove.sdk.v1")
                .await
                .unwrap();
            let mut subscribed = 0;
            let mut latencies = Vec::new();
            let mut warnings = 0u64;
            let mut started = false;
            loop {
                let wait = if started { 2 } else { 30 };
                let Some(message) = client.next_within(Duration::from_secs(wait)).await else {
                    break;
                };
                match message {
                    Incoming::Json(value) if value["op"] == "advertise" => {
                        let mut subscriptions = Vec::new();
                        for channel in value["channels"].as_array().unwrap() {
                            if channel["topic"].as_str().unwrap().ends_with("/state") {
                                subscribed += 1;
                                subscriptions.push(serde_json::json!({"id": subscribed, "channelId": channel["id"]}));
                            }
                        }
                        client
                            .send(serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}))
                            .await;
                    }
                    Incoming::Json(value) if value["op"] == "status" => warnings += 1,
                    Incoming::Json(_) | Incoming::ServiceResponse { .. } => {}
                    Incoming::Data { time_ns, .. } => {
                        started = true;
                        latencies.push(unix_ns().saturating_sub(time_ns));
                    }
                }
            }
            assert_eq!(subscribed, robots, "subscribed to every robot");
            (latencies, warnings)
        }));
    }
    let mut all = Vec::new();
    let mut warnings = 0;
    for task in tasks {
        let (latencies, warned) = task.await.unwrap();
        all.extend(latencies);
        warnings += warned;
    }
    all.sort_unstable();
    println!(
        "{} {:.2} {:.2} {warnings}",
        all.len(),
        percentile_us(&all, 0.5) / 1000.0,
        percentile_us(&all, 0.99) / 1000.0
    );
}

/// 100 robots at 50 Hz, followed by 10 Foxglove clients in another process.
async fn foxglove(handle: &server::StationHandle, endpoint: &str, quick: bool) {
    let (robots, clients) = (100, 10);
    let seconds = if quick { 3.0 } else { 10.0 };
    let base = format!("http://{}/api/v1", handle.local_addr);
    let me = std::env::current_exe().unwrap();
    let watchers = tokio::process::Command::new(&me)
        .args([
            "--foxglove-clients",
            &base,
            &clients.to_string(),
            &robots.to_string(),
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let publishers = tokio::process::Command::new(&me)
        .args([
            "--publish-robots",
            endpoint,
            &robots.to_string(),
            &seconds.to_string(),
            "peer",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let cpu_start = process_cpu_s();
    let wall_start = Instant::now();
    let published = publishers.wait_with_output().await.unwrap();
    let wall = wall_start.elapsed().as_secs_f64();
    let cpu = process_cpu_s()
        .zip(cpu_start)
        .map(|(end, start)| end - start);
    let watched = watchers.wait_with_output().await.unwrap();
    let sent_each: u64 = String::from_utf8_lossy(&published.stdout)
        .trim()
        .parse()
        .unwrap();
    let summary = String::from_utf8_lossy(&watched.stdout).trim().to_owned();
    let fields: Vec<&str> = summary.split_whitespace().collect();
    let received: u64 = fields[0].parse().unwrap();
    let expected = sent_each * robots as u64 * clients as u64;
    println!(
        "  {clients} Foxglove clients x {robots} robots x 50 Hz for {seconds:.0} s: {received} of {expected} states delivered ({} lost), {} loss warnings",
        expected.saturating_sub(received),
        fields[3]
    );
    println!(
        "  latency publish -> Foxglove client: p50 {} ms, p99 {} ms",
        fields[1], fields[2]
    );
    if let Some(cpu) = cpu {
        println!(
            "  station process CPU {:.1} % of one core",
            100.0 * cpu / wall
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    if let Some(at) = args.iter().position(|a| a == "--publish-robots") {
        let endpoint = args[at + 1].clone();
        let robots: usize = args[at + 2].parse().unwrap();
        let seconds: f64 = args[at + 3].parse().unwrap();
        let client = args.get(at + 4).is_some_and(|mode| mode == "client");
        runtime.block_on(publish_robots(&endpoint, robots, seconds, client));
        return;
    }
    if let Some(at) = args.iter().position(|a| a == "--foxglove-clients") {
        let base = args[at + 1].clone();
        let clients: usize = args[at + 2].parse().unwrap();
        let robots: usize = args[at + 3].parse().unwrap();
        runtime.block_on(foxglove_clients(&base, clients, robots));
        return;
    }
    let quick = args.iter().any(|a| a == "--test");
    let only_foxglove = args.iter().any(|a| a == "--foxglove");
    runtime.block_on(bench(quick, only_foxglove));
}

async fn bench(quick: bool, only_foxglove: bool) {
    let hub_endpoint = free_loopback_endpoint().unwrap();
    let hub = loopback_session(Some(&hub_endpoint), None).await.unwrap();
    let agent = SimAgent::spawn(&hub_endpoint, NS, "r1", SimConfig::default())
        .await
        .unwrap();
    let station_session = loopback_session(None, Some(&hub_endpoint)).await.unwrap();
    let handle = start_station(station_session, "gs-bench").await;
    while handle.fleet.online("r1") != Some(true) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let base = format!("http://{}/api/v1", handle.local_addr);
    if only_foxglove {
        agent.stop().await;
        println!("ground station, loopback, Foxglove clients:");
        foxglove(&handle, &hub_endpoint, quick).await;
        return;
    }

    // 1. Command round trips.
    let http = reqwest::Client::new();
    let commands = if quick { 50 } else { 1000 };
    let mut round_trips = Vec::with_capacity(commands);
    for i in 0..commands {
        let speed = if i % 2 == 0 { 0.5 } else { 0.6 };
        let started = Instant::now();
        let response = http
            .post(format!("{base}/robots/r1/command"))
            .bearer_auth(TOKEN)
            .body(format!(r#"{{"direction":"forward","speed":{speed}}}"#))
            .send()
            .await
            .unwrap();
        assert!(response.status().is_success());
        response.bytes().await.unwrap();
        round_trips.push(started.elapsed().as_nanos() as u64);
    }
    round_trips.sort_unstable();
    println!("ground station, loopback, one process");
    println!(
        "  HTTP command round trip ({commands}):  p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        percentile_us(&round_trips, 0.5) / 1000.0,
        percentile_us(&round_trips, 0.99) / 1000.0,
        percentile_us(&round_trips, 1.0) / 1000.0
    );
    agent.stop().await;

    // 2. 100 robots at 50 Hz from another process, one WebSocket client: first peer to
    //    peer, then all three (publishers, router, station) in their own processes.
    println!("  peer to peer:");
    fleet(&handle, &hub_endpoint, "peer", quick).await;
    let router_endpoint = free_loopback_endpoint().unwrap();
    let mut router = tokio::process::Command::new(vibrobot_tests::bins::path("ground-station"))
        .args([
            "router",
            "--listen",
            &router_endpoint,
            "--no-multicast-scouting",
        ])
        .stderr(std::process::Stdio::null())
        .kill_on_drop(true)
        .spawn()
        .unwrap();
    let routed = start_station(open_client(&router_endpoint).await, "gs-routed").await;
    println!("  through a router process:");
    fleet(&routed, &router_endpoint, "client", quick).await;
    println!("  Foxglove clients (peer to peer):");
    foxglove(&handle, &hub_endpoint, quick).await;
    let _ = router.kill().await;
    let _ = hub.close().await;
}
