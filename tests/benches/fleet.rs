//! A thousand robots through a site router: `cargo bench -p vibrobot-tests --bench fleet`
//! (after `cargo build --release --bins`).
//!
//! Part `fleet`: three processes, as deployed: `robot-agent --backend sim --fleet N` and
//! a station (`ground-station serve`, archive on, one `/ws` viewer), both Zenoh clients
//! of a `ground-station router`. Reports how long the fleet takes to come up; over
//! `FLEET_SECONDS`: each process's CPU (share of one core) and resident memory; states
//! published (the agent's count) against taken in, archived and seen by the viewer;
//! ingest drops and archive losses; the HTTP round trip of 200 stops (each waits for its
//! robot's ack) under that load, p50/p99; from the agent's own metrics (`--metrics-bind`),
//! the share of the control ticks of the measured window that started within 1, 2 and
//! 5 ms of their deadline, and where its p99 falls (between two bucket bounds); and, from
//! the agent's last log line, the control-tick lateness p50/p99/max over every tick of
//! every robot since start (start-up, the drive commands and the stops included).
//!
//! Part `synthetic`: the station alone, fed through the router by a synthetic publisher
//! (50 Hz robots with presence tokens, one session) at 5,000 / 20,000 / 50,000
//! states/s, against a bare Zenoh subscriber process on the same traffic in the same
//! run: CPU per state of each, and their ratio.
//!
//! The single `robot-agent` program's CPU and memory are the `agent_loop` bench's.
//!
//! `FLEET_PARTS` (default `fleet,synthetic`), `FLEET_ROBOTS` (default 1000),
//! `FLEET_SECONDS` (default 30), `FLEET_RATES` (default `5000,20000,50000`),
//! `FLEET_DRIVING` (default 0): how many of the fleet's robots drive (forward at half
//! speed) while it is measured; the others stay parked, which the simulator skips.
//! The agent takes its configuration from the environment as ever:
//! `VIBROBOT_REALTIME_PRIORITY=20` runs its pool under `SCHED_FIFO`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use futures_util::StreamExt;
use std::io::{BufRead, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use vibrobot_tests::process::{free_ports, wait_for_child_port, Reaped};
use vibrobot_tests::stats::{cpu_s, memory_mib, percentile};

const NS: &str = "bench-fleet";
const TOKEN: &str = "bench-fleet-token-0123456789abcdef";
/// The bench re-runs itself as the synthetic publisher or the bare subscriber.
const ROLE: &str = "FLEET_ROLE";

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

fn zenoh_client_config(router: &str) -> zenoh::Config {
    fleet_link::ZenohArgs {
        mode: Some(fleet_link::ZenohMode::Client),
        connect: vec![router.to_owned()],
        no_multicast_scouting: true,
        ..Default::default()
    }
    .to_config()
    .unwrap()
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    match std::env::var(ROLE).as_deref() {
        Ok("publisher") => return runtime.block_on(synthetic_publisher()),
        Ok("bare") => return runtime.block_on(bare_subscriber()),
        _ => {}
    }
    let parts = std::env::var("FLEET_PARTS").unwrap_or_else(|_| "fleet,synthetic".into());
    runtime.block_on(async {
        for part in parts.split(',') {
            match part {
                "fleet" => fleet().await,
                "synthetic" => synthetic().await,
                other => panic!("FLEET_PARTS: unknown part {other:?} (fleet, synthetic)"),
            }
        }
    });
}

/// A router and a station (archive on) on fresh ports, both as deployed.
struct Site {
    dir: tempfile::TempDir,
    router_endpoint: String,
    base: String,
    station: Reaped,
    router: Reaped,
    http: reqwest::Client,
}

impl Site {
    /// Drives robots `r1..=rN` forward at half speed, within the station's command rate
    /// limits (a connection's and the token's): eight connections, each waiting out a
    /// 429. Returns how long it took, s.
    async fn drive(&self, robots: u64) -> f64 {
        const CONNECTIONS: u64 = 8;
        let started = Instant::now();
        let tasks = (0..CONNECTIONS).map(|lane| {
            let base = self.base.clone();
            tokio::spawn(async move {
                let http = reqwest::Client::new();
                for robot in (1 + lane..=robots).step_by(CONNECTIONS as usize) {
                    loop {
                        let response = http
                            .post(format!("{base}/api/v1/robots/r{robot}/command"))
                            .bearer_auth(TOKEN)
                            .header("content-type", "application/json")
                            .body(r#"{"direction":"forward","speed":0.5}"#)
                            .send()
                            .await
                            .unwrap();
                        if response.status() != reqwest::StatusCode::TOO_MANY_REQUESTS {
                            assert!(
                                response.status().is_success(),
                                "r{robot}: {}",
                                response.status()
                            );
                            break;
                        }
                        tokio::time::sleep(Duration::from_millis(50)).await;
                    }
                }
            })
        });
        for task in tasks.collect::<Vec<_>>() {
            task.await.unwrap();
        }
        started.elapsed().as_secs_f64()
    }

    fn start() -> Site {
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
                .args(["router", "--listen", &router_endpoint])
                .arg("--no-multicast-scouting")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        );
        wait_for_child_port(&mut router.0, zenoh_port).unwrap();
        let mut station = Reaped(
            Command::new(release("ground-station"))
                .arg("serve")
                .args(Site::client_args_for(&router_endpoint))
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
        Site {
            dir,
            router_endpoint,
            base: format!("http://127.0.0.1:{http_port}"),
            station,
            router,
            http: reqwest::Client::new(),
        }
    }

    fn client_args_for(router: &str) -> Vec<String> {
        [
            "--mode",
            "client",
            "--connect",
            router,
            "--no-multicast-scouting",
            "--namespace",
            NS,
        ]
        .map(str::to_owned)
        .to_vec()
    }

    fn client_args(&self) -> Vec<String> {
        Site::client_args_for(&self.router_endpoint)
    }

    async fn get(&self, path: &str) -> Option<String> {
        let request = self
            .http
            .get(format!("{}{path}", self.base))
            .bearer_auth(TOKEN);
        request.send().await.ok()?.text().await.ok()
    }

    async fn wait_online(&self, robots: u64, started: Instant) -> f64 {
        let deadline = started + Duration::from_secs(300);
        loop {
            let online = self
                .get("/api/v1/fleet/summary")
                .await
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|v| v["online"].as_u64())
                .unwrap_or(0);
            if online == robots {
                return started.elapsed().as_secs_f64();
            }
            assert!(
                Instant::now() < deadline,
                "only {online} of {robots} robots came online in 300 s"
            );
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// A `/ws` viewer of the whole fleet: counts the states it gets.
    async fn viewer(&self) -> Arc<AtomicU64> {
        let url = format!("{}/api/v1/ws", self.base).replace("http://", "ws://");
        let mut request = url.as_str().into_client_request().unwrap();
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        let (mut socket, _) = tokio_tungstenite::connect_async(request).await.unwrap();
        let seen = Arc::new(AtomicU64::new(0));
        let count = seen.clone();
        tokio::spawn(async move {
            while let Some(Ok(message)) = socket.next().await {
                if let tokio_tungstenite::tungstenite::Message::Text(text) = message {
                    if text.starts_with(r#"{"type":"state""#) {
                        count.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        });
        seen
    }
}

fn cpu_of(pid: u32) -> f64 {
    cpu_s(&pid.to_string()).unwrap_or(f64::NAN)
}

fn rss_of(pid: u32) -> f64 {
    memory_mib(&pid.to_string(), "VmRSS:").unwrap_or(f64::NAN)
}

/// The `name=value` field of a log line.
fn log_field(line: &str, name: &str) -> Option<u64> {
    let start = line.find(&format!("{name}="))? + name.len() + 1;
    let digits: String = line[start..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().ok()
}

async fn fleet() {
    let robots = env_or("FLEET_ROBOTS", 1000);
    let seconds = env_or("FLEET_SECONDS", 30);
    let site = Site::start();
    let agent_log = site.dir.path().join("agent.log");
    let started = Instant::now();
    let agent_metrics_port = vibrobot_tests::free_port();
    let agent_metrics = format!("http://127.0.0.1:{agent_metrics_port}/metrics");
    let mut agent = Reaped(
        Command::new(release("robot-agent"))
            .args(["--backend", "sim", "--fleet", &robots.to_string()])
            .args(["--metrics-bind", &agent_metrics_port.to_string()])
            .args(site.client_args())
            .env("RUST_LOG", "info")
            .env("NO_COLOR", "1")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&agent_log).unwrap())
            .spawn()
            .unwrap(),
    );
    let up_s = site.wait_online(robots, started).await;
    let driving = env_or("FLEET_DRIVING", 0).min(robots);
    let drive_s = site.drive(driving).await;
    let viewer = site.viewer().await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let pids = [agent.0.id(), site.station.0.id(), site.router.0.id()];
    let scrape_agent = || async {
        let response = site.http.get(&agent_metrics).send().await.unwrap();
        lateness_buckets(&response.text().await.unwrap())
    };
    let metrics_before = site.get("/metrics").await.unwrap();
    let ticks_before = scrape_agent().await;
    let seen_before = viewer.load(Ordering::Relaxed);
    let at = Instant::now();
    let cpu_before = pids.map(cpu_of);
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let cpu_after = pids.map(cpu_of);
    let wall = at.elapsed().as_secs_f64();
    let seen = (viewer.load(Ordering::Relaxed) - seen_before) as f64;
    let ticks_after = scrape_agent().await;
    let metrics_after = site.get("/metrics").await.unwrap();
    let delta = |metric: &str| total(&metrics_after, metric) - total(&metrics_before, metric);
    let states = delta("vibrobot_robot_states_received_total");
    let archived = delta("vibrobot_archive_messages_written_total");
    let expected = robots as f64 * 50.0 * wall;
    let priority = std::env::var("VIBROBOT_REALTIME_PRIORITY")
        .map_or_else(|_| "normal priority".into(), |p| format!("SCHED_FIFO {p}"));
    println!("fleet: {robots} simulated robots, all online {up_s:.1} s after the agent started; {driving} driving (commanded in {drive_s:.1} s), the others parked; {wall:.1} s measured; the pool at {priority}");
    for (i, name) in [
        "robot-agent --fleet",
        "ground-station serve",
        "ground-station router",
    ]
    .iter()
    .enumerate()
    {
        println!(
            "  {name:<22} {:>5.0} % of a core, {:>6.0} MiB resident",
            100.0 * (cpu_after[i] - cpu_before[i]) / wall,
            rss_of(pids[i])
        );
    }
    let share = |n: f64| 100.0 * n / expected;
    println!(
        "  states: {expected:.0} due at 50 Hz; taken in {states:.0} ({:.2} %), archived {archived:.0} (states, events and commands; {:.2} %), seen by the /ws viewer {seen:.0} ({:.2} %)",
        share(states),
        share(archived),
        share(seen),
    );
    println!(
        "  ingest dropped {:.0}, archive lost {:.0} (since start)",
        total(&metrics_after, "vibrobot_ingest_dropped_total"),
        total(&metrics_after, "vibrobot_archive_messages_lost_total"),
    );
    println!("  {}", window_lateness(&ticks_before, &ticks_after));
    let mut round_trips = Vec::new();
    for i in 0..200u64 {
        let robot = 1 + (i * 7919) % robots;
        let sent = Instant::now();
        let response = site
            .http
            .post(format!("{}/api/v1/robots/r{robot}/stop", site.base))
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
    // SIGTERM: the agent stops every motor and logs its tick summary.
    let _ = Command::new("kill")
        .args(["-TERM", &agent.0.id().to_string()])
        .status();
    let _ = agent.0.wait();
    let log = std::fs::read_to_string(&agent_log).unwrap_or_default();
    match log.lines().rev().find(|l| l.contains("control ticks since start")) {
        Some(line) => println!(
            "  agent: {} ticks, {} states published since start; tick lateness p50 {} µs, p99 {} µs, max {} µs; {} sleeps; {} control thread(s) gave up SCHED_FIFO",
            log_field(line, "ticks").unwrap_or(0),
            log_field(line, "states").unwrap_or(0),
            log_field(line, "lateness_p50_us").unwrap_or(0),
            log_field(line, "lateness_p99_us").unwrap_or(0),
            log_field(line, "lateness_max_us").unwrap_or(0),
            log_field(line, "sleeps").unwrap_or(0),
            log_field(line, "realtime_given_up").unwrap_or(0),
        ),
        None => println!("  agent: no tick summary in its log"),
    }
    // What went wrong, in the agent's words: its first warnings.
    for line in log.lines().filter(|l| l.contains(" WARN ")).take(4) {
        println!("  agent warned: {line}");
    }
}

/// The agent's tick lateness histogram: (upper bound in seconds, ticks at or under it),
/// in the exposition's order (rising), `+Inf` last.
fn lateness_buckets(text: &str) -> Vec<(f64, f64)> {
    text.lines()
        .filter_map(|l| l.strip_prefix("vibrobot_agent_tick_lateness_seconds_bucket{le=\""))
        .filter_map(|l| {
            let (bound, rest) = l.split_once('"')?;
            let count = rest.rsplit_once(' ')?.1.parse::<f64>().ok()?;
            let bound = if bound == "+Inf" {
                f64::INFINITY
            } else {
                bound.parse().ok()?
            };
            Some((bound, count))
        })
        .collect()
}

/// The window's ticks, from the histogram before and after it: the shares within 1, 2
/// and 5 ms, and the bucket its p99 falls in.
fn window_lateness(before: &[(f64, f64)], after: &[(f64, f64)]) -> String {
    let window: Vec<(f64, f64)> = after
        .iter()
        .map(|&(bound, n)| {
            let was = before
                .iter()
                .find(|(b, _)| *b == bound)
                .map_or(0.0, |(_, n)| *n);
            (bound, n - was)
        })
        .collect();
    let Some(&(_, ticks)) = window.last() else {
        return "agent: no tick lateness in its metrics".to_owned();
    };
    if ticks <= 0.0 {
        return "agent: no ticks in the window".to_owned();
    }
    let within = |bound: f64| {
        window
            .iter()
            .find(|(b, _)| (*b - bound).abs() < 1e-12)
            .map_or(f64::NAN, |(_, n)| 100.0 * n / ticks)
    };
    let mut lower = 0.0;
    let mut p99 = String::from("over the last bound");
    for &(bound, n) in &window {
        if n >= 0.99 * ticks {
            p99 = format!("between {} and {} ms", lower * 1e3, bound * 1e3);
            break;
        }
        lower = bound;
    }
    format!(
        "agent, the window's {ticks:.0} ticks: {:.2} % within 1 ms of their deadline, {:.2} % within 2 ms, {:.2} % within 5 ms; p99 {p99}",
        within(0.001),
        within(0.002),
        within(0.005),
    )
}

/// A child of this bench in `role`, with a pipe to ask it for its count.
struct Helper {
    child: Reaped,
    ask: std::process::ChildStdin,
    answers: std::io::BufReader<std::process::ChildStdout>,
}

impl Helper {
    fn start(role: &str, router: &str, robots: u64) -> Helper {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .env(ROLE, role)
            .env("FLEET_ROUTER", router)
            .env("FLEET_ROBOTS", robots.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let ask = child.stdin.take().unwrap();
        let answers = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut helper = Helper {
            child: Reaped(child),
            ask,
            answers,
        };
        helper.count(); // answers once it is up
        helper
    }

    /// What it has published or received so far.
    fn count(&mut self) -> u64 {
        writeln!(self.ask).unwrap();
        let mut line = String::new();
        self.answers.read_line(&mut line).unwrap();
        line.trim().parse().unwrap()
    }

    fn pid(&self) -> u32 {
        self.child.0.id()
    }
}

async fn synthetic() {
    let seconds = env_or("FLEET_SECONDS", 30);
    let rates = std::env::var("FLEET_RATES").unwrap_or_else(|_| "5000,20000,50000".into());
    println!(
        "synthetic: the station and a bare subscriber fed through a router, {seconds} s per rate"
    );
    for rate in rates.split(',').map(|r| r.parse::<u64>().unwrap()) {
        let robots = (rate / 50).max(1);
        let site = Site::start();
        let started = Instant::now();
        let bare = tokio::task::block_in_place(|| Helper::start("bare", &site.router_endpoint, 0));
        let mut publisher = tokio::task::block_in_place(|| {
            Helper::start("publisher", &site.router_endpoint, robots)
        });
        site.wait_online(robots, started).await;
        let viewer = site.viewer().await;
        tokio::time::sleep(Duration::from_secs(2)).await;
        let mut bare = bare;
        let pids = [site.station.0.id(), bare.pid(), publisher.pid()];
        let metrics_before = site.get("/metrics").await.unwrap();
        let (published_before, bare_before) =
            tokio::task::block_in_place(|| (publisher.count(), bare.count()));
        let seen_before = viewer.load(Ordering::Relaxed);
        let cpu_before = pids.map(cpu_of);
        let at = Instant::now();
        tokio::time::sleep(Duration::from_secs(seconds)).await;
        let cpu_after = pids.map(cpu_of);
        let wall = at.elapsed().as_secs_f64();
        let (published_after, bare_after) =
            tokio::task::block_in_place(|| (publisher.count(), bare.count()));
        let seen = viewer.load(Ordering::Relaxed) - seen_before;
        let metrics_after = site.get("/metrics").await.unwrap();
        let delta = |metric: &str| total(&metrics_after, metric) - total(&metrics_before, metric);
        let published = (published_after - published_before) as f64;
        let station_states = delta("vibrobot_robot_states_received_total");
        let archived = delta("vibrobot_archive_messages_written_total");
        let bare_states = (bare_after - bare_before) as f64;
        let cpu = |i: usize| cpu_after[i] - cpu_before[i];
        let station_us = 1e6 * cpu(0) / station_states;
        let bare_us = 1e6 * cpu(1) / bare_states;
        let share = |n: f64| 100.0 * n / published;
        println!(
            "  {rate:>6} states/s ({robots} robots): published {:.0}/s; station took in {:.2} %, archived {:.2} %, viewer saw {:.2} %, {:.0} % of a core, {station_us:.1} µs/state, {:.0} MiB; bare subscriber {:.2} %, {:.0} % of a core, {bare_us:.1} µs/state; ratio {:.1}; ingest dropped {:.0}, archive lost {:.0}",
            published / wall,
            share(station_states),
            share(archived),
            share(seen as f64),
            100.0 * cpu(0) / wall,
            rss_of(pids[0]),
            share(bare_states),
            100.0 * cpu(1) / wall,
            station_us / bare_us,
            total(&metrics_after, "vibrobot_ingest_dropped_total"),
            total(&metrics_after, "vibrobot_archive_messages_lost_total"),
        );
    }
}

/// Answers each line on stdin with `count`'s value.
fn answer_counts(count: Arc<AtomicU64>) {
    let stdin = std::io::stdin();
    let mut stdout = std::io::stdout();
    for line in stdin.lock().lines() {
        if line.is_err() {
            break;
        }
        writeln!(stdout, "{}", count.load(Ordering::Relaxed)).unwrap();
        stdout.flush().unwrap();
    }
}

/// `FLEET_ROLE=bare`: a Zenoh subscriber on every robot's state that only counts.
async fn bare_subscriber() {
    let router = std::env::var("FLEET_ROUTER").unwrap();
    let session = zenoh::open(zenoh_client_config(&router)).await.unwrap();
    let received = Arc::new(AtomicU64::new(0));
    let count = received.clone();
    let _subscriber = session
        .declare_subscriber(proto::keys::robot_state(NS, "*"))
        .callback(move |_| {
            count.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .unwrap();
    tokio::task::spawn_blocking(move || answer_counts(received))
        .await
        .unwrap();
}

/// `FLEET_ROLE=publisher`: `FLEET_ROBOTS` robots' presence tokens and states at 50 Hz
/// each, spread evenly over each 20 ms, from one session.
async fn synthetic_publisher() {
    use zenoh::Wait;
    let router = std::env::var("FLEET_ROUTER").unwrap();
    let robots = env_or("FLEET_ROBOTS", 100) as usize;
    let session = zenoh::open(zenoh_client_config(&router)).await.unwrap();
    let mut publishers = Vec::with_capacity(robots);
    let mut tokens = Vec::with_capacity(robots);
    for i in 1..=robots {
        let id = format!("r{i}");
        tokens.push(
            session
                .liveliness()
                .declare_token(proto::keys::robot_presence(NS, &id))
                .await
                .unwrap(),
        );
        publishers.push(
            session
                .declare_publisher(proto::keys::robot_state(NS, &id))
                .await
                .unwrap(),
        );
    }
    let published = Arc::new(AtomicU64::new(0));
    let count = published.clone();
    std::thread::spawn(move || {
        const SLOTS: usize = 20; // one per millisecond of the 20 ms period
        let start = Instant::now();
        let mut state = proto::State {
            mode: proto::Mode::Tracking,
            drive_freq_hz: 11.5,
            natural_freq_hz: 12.0,
            chassis_velocity_m_s: 0.05,
            ..proto::State::default()
        };
        for tick in 0u64.. {
            let deadline = start + Duration::from_millis(tick);
            if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let slot = (tick as usize) % SLOTS;
            for (i, publisher) in publishers.iter().enumerate().skip(slot).step_by(SLOTS) {
                state.seq = tick / SLOTS as u64;
                state.t_ns = start.elapsed().as_nanos() as u64;
                state.odometry_m = i as f64 * 0.001;
                publisher
                    .put(proto::encode(&state).unwrap())
                    .wait()
                    .unwrap();
                count.fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    tokio::task::spawn_blocking(move || answer_counts(published))
        .await
        .unwrap();
    drop(tokens);
}
