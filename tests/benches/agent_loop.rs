//! Agent cost: `cargo build --release --bins && cargo build --profile deploy -p robot-agent
//! && cargo bench -p vibrobot-tests --bench agent_loop` (without the deploy build, the
//! program is measured as the release build made it, and the bench says so).
//!
//! One simulated robot in real time with the default 10 ms control period and 50 Hz
//! telemetry over a real Zenoh session, driven by a station that beats at 10 Hz.
//! Reports process CPU (target under 5 % of one core) and the control period's lateness
//! p50/p99/max (target p99 under 200 µs); then runs the `robot-agent` program itself in
//! its own process, driven the same way, for its CPU and memory (RSS) on a robot computer:
//! with the sim backend, then with the serial backend to a `vibrosim board` (its own
//! process) on a pseudo-terminal, as deployed on a robot with a motor board.
//!
//! `AGENT_BUSY=N` runs N busy processes (`yes`) beside the in-process loop, a robot
//! computer with other work; `AGENT_REALTIME_PRIORITY=P` puts its control thread under
//! `SCHED_FIFO` at P (`--realtime-priority`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
use proto::{keys, Command, CommandKind, Direction, Heartbeat};
use robot_agent::link::{self, AgentOptions};
use robot_agent::sim_agent::sim_controller;
use sim_backend::SimConfig;
use std::io::{Read, Seek};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vibrobot_tests::process::Reaped;
use vibrobot_tests::stats::{cpu_s, memory_mib, percentile};

/// CPU seconds used by this process so far (Linux: utime + stime from /proc).
fn process_cpu_s() -> Option<f64> {
    cpu_s("self")
}

fn main() {
    let quick = std::env::args().any(|a| a == "--test");
    let seconds = if quick { 1.0 } else { 20.0 };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async move {
        let endpoint = free_loopback_endpoint().unwrap();
        let agent_session = loopback_session(Some(&endpoint), None).await.unwrap();
        let station = loopback_session(None, Some(&endpoint)).await.unwrap();
        let (controller, _) = sim_controller(SimConfig::default()).unwrap();
        let realtime_priority = std::env::var("AGENT_REALTIME_PRIORITY")
            .ok()
            .map(|p| p.parse::<u8>().expect("AGENT_REALTIME_PRIORITY is 1-99"));
        let busy = Busy::start(
            std::env::var("AGENT_BUSY").map_or(0, |n| n.parse().expect("AGENT_BUSY is a count")),
        );
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let agent = tokio::spawn(link::run(
            agent_session,
            controller,
            AgentOptions {
                lateness_samples: 1_000_000,
                realtime_priority,
                ..AgentOptions::new("bench")
            },
            async {
                let _ = stopped.await;
            },
        ));

        let beats = command_full_speed(&station, "bench").await;
        let cpu_start = process_cpu_s();
        let wall = beat_for(&beats, seconds).await;
        let cpu = process_cpu_s()
            .zip(cpu_start)
            .map(|(end, start)| end - start);
        let _ = stop.send(());
        let stats = agent.await.unwrap().unwrap();
        let busy_processes = busy.stop();
        let mut lateness = stats.lateness_us.clone();
        // Skip the start-up second.
        let skip = lateness.len().min(100);
        lateness.drain(..skip);
        lateness.sort_unstable();
        println!(
            "robot-agent loop, one simulated robot in real time, {seconds:.0} s; \
             {busy_processes} busy processes beside it; realtime priority {realtime_priority:?}"
        );
        println!(
            "  control ticks             {:>10} ({:.1} Hz)",
            stats.ticks,
            stats.ticks as f64 / wall
        );
        println!(
            "  states published          {:>10} ({:.1} Hz)",
            stats.states_published,
            stats.states_published as f64 / wall
        );
        match cpu {
            Some(cpu) => println!(
                "  process CPU (agent + station + zenoh) {:>6.2} % of one core",
                100.0 * cpu / wall
            ),
            None => println!("  process CPU                unavailable (no /proc)"),
        }
        println!(
            "  tick lateness p50 / p99 / max  {} / {} / {} µs",
            percentile(&lateness, 0.5).unwrap_or(0),
            percentile(&lateness, 0.99).unwrap_or(0),
            lateness.last().copied().unwrap_or(0)
        );
        println!(
            "  process peak RSS (agent + station + zenoh) {:.1} MiB",
            memory_mib("self", "VmHWM:").unwrap_or(f64::NAN)
        );
        station.close().await.unwrap();
        the_agent_program(seconds, Backend::Sim).await;
        the_agent_program(seconds, Backend::Serial).await;
    });
}

/// What the measured `robot-agent` program drives.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Backend {
    /// The simulator in its own process: the physics counts as the agent's.
    Sim,
    /// A motor board (`vibrosim board`, its own process) on a pseudo-terminal, as on a
    /// robot: the agent decodes the board's 500 frames a second.
    Serial,
}

/// Busy processes competing for the cores while the loop is measured.
struct Busy(Vec<std::process::Child>);

impl Busy {
    fn start(n: usize) -> Busy {
        Busy(
            (0..n)
                .map(|_| {
                    std::process::Command::new("yes")
                        .stdout(std::process::Stdio::null())
                        .spawn()
                        .unwrap()
                })
                .collect(),
        )
    }

    /// Ends them; how many there were.
    fn stop(mut self) -> usize {
        let n = self.0.len();
        self.0.drain(..).for_each(|mut child| {
            let _ = child.kill();
            let _ = child.wait();
        });
        n
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
        }
    }
}

/// The `robot-agent` program itself, in its own process, driven at full speed: what it
/// costs on a robot computer.
async fn the_agent_program(seconds: f64, backend: Backend) {
    let endpoint = free_loopback_endpoint().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let pty = dir.path().join("board");
    let board = (backend == Backend::Serial).then(|| start_board(&pty));
    // Its log, for the tick lateness it reports when it stops.
    let mut log = tempfile::tempfile().unwrap();
    let (program, built) = vibrobot_tests::bins::deployed("robot-agent");
    let mut command = std::process::Command::new(program);
    command.args(["--id", "footprint", "--listen", &endpoint]);
    match backend {
        Backend::Sim => command.args(["--backend", "sim"]),
        Backend::Serial => command.args(["--backend", "serial", "--device"]).arg(&pty),
    };
    let mut agent = command
        .arg("--no-multicast-scouting")
        .stderr(log.try_clone().unwrap())
        .spawn()
        .unwrap();
    let pid = agent.id().to_string();
    let station = loopback_session(None, Some(&endpoint)).await.unwrap();
    // A station takes the states, as one would: without a subscriber Zenoh drops them
    // at the publisher and the agent never sends them.
    let states = Arc::new(AtomicU64::new(0));
    let counted = states.clone();
    let _subscriber = station
        .declare_subscriber(keys::robot_state(keys::DEFAULT_NAMESPACE, "footprint"))
        .callback(move |_| {
            counted.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .unwrap();
    let beats = command_full_speed(&station, "footprint").await;
    let (cpu_start, states_start) = (cpu_s(&pid), states.load(Ordering::Relaxed));
    let wall = beat_for(&beats, seconds).await;
    let cpu = cpu_s(&pid).zip(cpu_start).map(|(end, start)| end - start);
    let states_taken = states.load(Ordering::Relaxed) - states_start;
    let (rss, peak) = (memory_mib(&pid, "VmRSS:"), memory_mib(&pid, "VmHWM:"));
    let _ = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status();
    let _ = agent.wait();
    drop(board);
    station.close().await.unwrap();
    println!(
        "robot-agent program ({built}), {}, driving, 50 Hz telemetry, {seconds:.0} s",
        match backend {
            Backend::Sim => "sim backend",
            Backend::Serial => "serial backend to a vibrosim board on a pty",
        }
    );
    println!(
        "  states taken by the station {states_taken} ({:.1} Hz)",
        states_taken as f64 / wall
    );
    match cpu {
        Some(cpu) => println!("  CPU {:.2} % of one core", 100.0 * cpu / wall),
        None => println!("  CPU unavailable (no /proc)"),
    }
    match rss.zip(peak) {
        Some((rss, peak)) => println!("  RSS {rss:.1} MiB, peak {peak:.1} MiB"),
        None => println!("  RSS unavailable (no /proc)"),
    }
    let mut text = String::new();
    log.seek(std::io::SeekFrom::Start(0)).unwrap();
    log.read_to_string(&mut text).unwrap();
    match text
        .lines()
        .find(|l| l.contains("control ticks since start"))
    {
        Some(line) => println!("  its own report: {}", line.trim()),
        None => println!("  it did not report its ticks; its log:\n{text}"),
    }
}

/// An emulated motor board on a pseudo-terminal, in its own process, killed when the
/// returned guard drops.
fn start_board(pty: &std::path::Path) -> Reaped {
    let board = Reaped(
        std::process::Command::new(vibrobot_tests::bins::path("vibrosim"))
            .arg("board")
            .arg("--pty")
            .arg(pty)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    let start = Instant::now();
    while !pty.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "vibrosim board made no pty"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    board
}

/// Commands `robot` to full speed forward as station "bench-gs", retrying until its
/// queryable answers; returns the station's heartbeat publisher.
async fn command_full_speed(
    station: &zenoh::Session,
    robot: &str,
) -> zenoh::pubsub::Publisher<'static> {
    let ns = keys::DEFAULT_NAMESPACE;
    let beats = station
        .declare_publisher(keys::station_heartbeat(ns, "bench-gs"))
        .await
        .unwrap();
    let command = Command {
        command_id: 1,
        station_id: "bench-gs".into(),
        kind: CommandKind::Drive {
            direction: Direction::Forward,
            speed: 1.0,
        },
        sent_unix_ns: 0,
    };
    loop {
        let replies = station
            .get(keys::robot_command(ns, robot, &command.station_id))
            .payload(proto::encode(&command).unwrap())
            .timeout(Duration::from_millis(500))
            .await
            .unwrap();
        if replies.recv_async().await.is_ok() {
            return beats;
        }
    }
}

/// Beats at 10 Hz for `seconds`; returns the wall time it took.
async fn beat_for(beats: &zenoh::pubsub::Publisher<'_>, seconds: f64) -> f64 {
    let start = Instant::now();
    let mut seq = 0;
    while start.elapsed().as_secs_f64() < seconds {
        let beat = Heartbeat {
            station_id: "bench-gs".into(),
            seq,
            t_ns: 0,
        };
        beats.put(proto::encode(&beat).unwrap()).await.unwrap();
        seq += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    start.elapsed().as_secs_f64()
}
