//! A simulated fleet through a site router: `cargo bench -p vibrobot-tests --bench fleet`
//! (after `cargo build --release --bins`).
//!
//! Three processes, as deployed: `robot-agent --backend sim --fleet N` and a station
//! (`ground-station serve`, archive on), both Zenoh clients of a `ground-station
//! router`. Reports how long the fleet takes to come up; over `FLEET_SECONDS`: each
//! process's CPU (share of one core) and resident memory; states the station took in
//! against what N robots at 50 Hz publish, ingest drops and archive losses; then the
//! HTTP round trip of 200 stops (each waits for its robot's ack), p50/p99.
//!
//! `FLEET_ROBOTS` (default 1000) and `FLEET_SECONDS` (default 30) change the run;
//! `FLEET_BARE_LIVELINESS=1` makes the bare subscriber follow presence too.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vibrobot_tests::process::{free_ports, wait_for_child_port, Reaped};
use vibrobot_tests::stats::{cpu_s, memory_mib, percentile};

const NS: &str = "bench-fleet";
const TOKEN: &str = "bench-fleet-token-0123456789abcdef";

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn release(name: &str) -> std::path::PathBuf {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../target/release")
        .join(name);
    assert!(
        path.is_file(),
        "{} is missing: cargo build --release --bins",
        path.display()
    );
    path
}

/// The sum of every sample of `metric` in the station's exposition.
fn total(text: &str, metric: &str) -> f64 {
    text.lines()
        .filter(|l| l.starts_with(metric) && !l.starts_with('#'))
        .filter_map(|l| l.rsplit_once(' ')?.1.parse::<f64>().ok())
        .sum()
}

struct Sample {
    at: Instant,
    cpu: [f64; 3],
}

fn sample(pids: &[String; 3]) -> Sample {
    Sample {
        at: Instant::now(),
        cpu: [0, 1, 2].map(|i| cpu_s(&pids[i]).unwrap_or(f64::NAN)),
    }
}

#[tokio::main]
async fn main() {
    let robots = env_or("FLEET_ROBOTS", 1000);
    let seconds = env_or("FLEET_SECONDS", 30);
    let dir = tempfile::Builder::new()
        .prefix("vibrobot-bench-fleet-")
        .tempdir()
        .unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, TOKEN).unwrap();
    let [zenoh_port, http_port] = free_ports();
    let router_endpoint = format!("tcp/127.0.0.1:{zenoh_port}");
    let mut router = Reaped(
        Command::new(release("ground-station"))
            .args([
                "router",
                "--listen",
                &router_endpoint,
                "--no-multicast-scouting",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for_child_port(&mut router.0, zenoh_port).unwrap();
    let zenoh_client = [
        "--mode",
        "client",
        "--connect",
        router_endpoint.as_str(),
        "--no-multicast-scouting",
        "--namespace",
        NS,
    ];
    let mut station = Reaped(
        Command::new(release("ground-station"))
            .arg("serve")
            .args(zenoh_client)
            .args(["--bind", &format!("127.0.0.1:{http_port}")])
            .arg("--archive-dir")
            .arg(dir.path().join("missions"))
            .arg("--token-file")
            .arg(&token_file)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for_child_port(&mut station.0, http_port).unwrap();
    let started = Instant::now();
    let agent = Reaped(
        Command::new(release("robot-agent"))
            .args(["--backend", "sim", "--fleet", &robots.to_string()])
            .args(zenoh_client)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let http = reqwest::Client::new();
    let base = format!("http://127.0.0.1:{http_port}");
    let get = |path: &str| {
        let request = http.get(format!("{base}{path}")).bearer_auth(TOKEN);
        async move { request.send().await.ok()?.text().await.ok() }
    };
    let deadline = started + Duration::from_secs(300);
    loop {
        let online = get("/api/v1/fleet/summary")
            .await
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["online"].as_u64())
            .unwrap_or(0);
        if online == robots {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "only {online} of {robots} robots came online in 300 s"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let up_s = started.elapsed().as_secs_f64();
    let pids = [agent.0.id(), station.0.id(), router.0.id()].map(|p| p.to_string());
    // A bare subscriber on the same traffic, through the same router: what Zenoh
    // delivers, to tell the station's losses from the network's.
    let bare = zenoh::open(
        fleet_link::ZenohArgs {
            mode: Some(fleet_link::ZenohMode::Client),
            connect: vec![router_endpoint.clone()],
            no_multicast_scouting: true,
            ..Default::default()
        }
        .to_config()
        .unwrap(),
    )
    .await
    .unwrap();
    let counted = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let count = counted.clone();
    let _subscriber = bare
        .declare_subscriber(proto::keys::robot_state(NS, "*"))
        .callback(move |_| {
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .await
        .unwrap();
    // FLEET_BARE_LIVELINESS=1: the bare subscriber also follows presence, as a station
    // does (to tell what that costs Zenoh's routing per message).
    let _presence = if env_or("FLEET_BARE_LIVELINESS", 0) == 1 {
        Some(
            bare.liveliness()
                .declare_subscriber(proto::keys::robot_presence(NS, "*"))
                .history(true)
                .callback(|_| {})
                .await
                .unwrap(),
        )
    } else {
        None
    };
    tokio::time::sleep(Duration::from_secs(2)).await;
    let bare_before = counted.load(std::sync::atomic::Ordering::Relaxed);
    let metrics_before = get("/metrics").await.unwrap();
    let before = sample(&pids);
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let after = sample(&pids);
    let bare_states = (counted.load(std::sync::atomic::Ordering::Relaxed) - bare_before) as f64;
    let metrics_after = get("/metrics").await.unwrap();
    let wall = after.at.duration_since(before.at).as_secs_f64();
    let states = total(&metrics_after, "vibrobot_robot_states_received_total")
        - total(&metrics_before, "vibrobot_robot_states_received_total");
    let expected = robots as f64 * 50.0 * wall;
    println!("fleet: {robots} simulated robots, all online {up_s:.1} s after the agent started; {wall:.1} s measured");
    for (i, name) in [
        "robot-agent --fleet",
        "ground-station serve",
        "ground-station router",
    ]
    .iter()
    .enumerate()
    {
        let cpu = (after.cpu[i] - before.cpu[i]) / wall;
        let rss = memory_mib(&pids[i], "VmRSS:").unwrap_or(f64::NAN);
        println!(
            "  {name:<22} {:>5.0} % of a core, {rss:>6.0} MiB resident",
            100.0 * cpu
        );
    }
    println!(
        "  states taken in: {states:.0} of {expected:.0} published at 50 Hz ({:.2} %); {:.0} states/s",
        100.0 * states / expected,
        states / wall
    );
    println!(
        "  a bare Zenoh subscriber through the router: {bare_states:.0} ({:.2} %)",
        100.0 * bare_states / expected
    );
    println!(
        "  ingest dropped {:.0}, archive lost {:.0} (since start)",
        total(&metrics_after, "vibrobot_ingest_dropped_total"),
        total(&metrics_after, "vibrobot_archive_messages_lost_total"),
    );
    let mut round_trips = Vec::new();
    for i in 0..200u64 {
        let robot = 1 + (i * 7919) % robots;
        let sent = Instant::now();
        let response = http
            .post(format!("{base}/api/v1/robots/r{robot}/stop"))
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap();
        let ok = response.status().is_success();
        round_trips.push((sent.elapsed().as_micros() as u64, ok));
    }
    let failed = round_trips.iter().filter(|(_, ok)| !ok).count();
    let mut times: Vec<u64> = round_trips.iter().map(|(t, _)| *t).collect();
    times.sort_unstable();
    println!(
        "  200 stops over HTTP: p50 {:.2} ms, p99 {:.2} ms, {failed} failed",
        percentile(&times, 0.5).unwrap_or(0) as f64 / 1000.0,
        percentile(&times, 0.99).unwrap_or(0) as f64 / 1000.0,
    );
    drop(agent);
    drop(station);
    drop(router);
}
