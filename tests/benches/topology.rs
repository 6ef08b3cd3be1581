//! Telemetry through a site router against peer to peer:
//! `cargo bench -p ground-station --bench topology`.
//!
//! A robot's session publishes `State` messages that a station's session receives, all
//! in this process on loopback: (1) peer to peer over TCP; (2) both as clients of a
//! router; (3) the same over TLS; (4) TLS plus user/password logins and the fleet ACL.
//! Latency: 2,000 states one per millisecond, publish to subscriber callback, p50/p99.
//! Throughput: 100,000 states as fast as the publisher can put them (blocking
//! congestion control, so none may be dropped), messages per second received.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use fleet_link::{router_config, FleetAcl, ZenohArgs, ZenohMode};
use proto::{keys, State};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vibrobot_tests::pki;
use vibrobot_tests::stats::percentile_us;
use zenoh::qos::CongestionControl;

const NS: &str = "bench";
const ROBOT: &str = "r1";

struct Topology {
    name: &'static str,
    _router: Option<zenoh::Session>,
    robot: zenoh::Session,
    station: zenoh::Session,
}

fn free_endpoint(scheme: &str) -> String {
    fleet_link::loopback::free_loopback_endpoint()
        .unwrap()
        .replacen("tcp/", &format!("{scheme}/"), 1)
}

async fn open(args: ZenohArgs) -> zenoh::Session {
    zenoh::open(args.to_config().unwrap()).await.unwrap()
}

async fn peer_to_peer() -> Topology {
    let endpoint = free_endpoint("tcp");
    let base = ZenohArgs {
        mode: Some(ZenohMode::Peer),
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    let robot = open(ZenohArgs {
        listen: vec![endpoint.clone()],
        ..base.clone()
    })
    .await;
    let station = open(ZenohArgs {
        connect: vec![endpoint],
        ..base
    })
    .await;
    Topology {
        name: "peer to peer, tcp",
        _router: None,
        robot,
        station,
    }
}

struct Security {
    ca: PathBuf,
    router_cert: pki::Identity,
    users: PathBuf,
    dir: tempfile::TempDir,
}

fn security() -> Security {
    let dir = tempfile::Builder::new()
        .prefix("vibrobot-bench-topology-")
        .tempdir()
        .unwrap();
    let ca = pki::TestCa::new(dir.path(), "site");
    let router_cert = ca.issue("router");
    let users = dir.path().join("users.txt");
    std::fs::write(&users, "station:station-pw\nrobot-r1:r1-pw\n").unwrap();
    Security {
        ca: ca.cert_path.clone(),
        router_cert,
        users,
        dir,
    }
}

fn login(dir: &Path, args: &mut ZenohArgs, user: &str, password: &str) {
    let file = dir.join(format!("{user}.password"));
    std::fs::write(&file, password).unwrap();
    args.zenoh_user = Some(user.into());
    args.zenoh_password_file = Some(file);
}

async fn via_router(tls: bool, locked: bool, security: &Security) -> Topology {
    let scheme = if tls { "tls" } else { "tcp" };
    let endpoint = free_endpoint(scheme);
    let mut router_args = ZenohArgs {
        listen: vec![endpoint.clone()],
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    let mut client = ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![endpoint],
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    if tls {
        security.router_cert.show(&mut router_args);
        client.zenoh_tls_ca = Some(security.ca.clone());
    }
    let acl = FleetAcl {
        namespace: Some(NS.into()),
        stations: vec!["station".into()],
        robots: [(ROBOT.to_owned(), "robot-r1".to_owned())].into(),
        ..FleetAcl::default()
    };
    if locked {
        router_args.zenoh_users_file = Some(security.users.clone());
    }
    let router = zenoh::open(router_config(&router_args, locked.then_some(&acl)).unwrap())
        .await
        .unwrap();
    let mut robot_args = client.clone();
    let mut station_args = client;
    if locked {
        login(security.dir.path(), &mut robot_args, "robot-r1", "r1-pw");
        login(
            security.dir.path(),
            &mut station_args,
            "station",
            "station-pw",
        );
    }
    Topology {
        name: match (tls, locked) {
            (false, _) => "via router, tcp",
            (true, false) => "via router, tls",
            (true, true) => "via router, tls + login + acl",
        },
        _router: Some(router),
        robot: open(robot_args).await,
        station: open(station_args).await,
    }
}

/// Publishes states stamped with their send time; the callback records each delay.
async fn measure(t: &Topology, count: usize, interval: Option<Duration>) -> (Vec<u64>, Duration) {
    let epoch = Instant::now();
    let key = keys::robot_state(NS, ROBOT);
    let delays = Arc::new(Mutex::new(Vec::with_capacity(count)));
    let received = Arc::new(AtomicU64::new(0));
    let (sink, seen) = (delays.clone(), received.clone());
    let subscriber = t
        .station
        .declare_subscriber(&key)
        .callback(move |sample| {
            let Ok(state) = proto::decode::<State>(&sample.payload().to_bytes()) else {
                return;
            };
            if state.seq == u64::MAX {
                return; // a warm-up probe
            }
            let now = epoch.elapsed().as_nanos() as u64;
            sink.lock().unwrap().push(now.saturating_sub(state.t_ns));
            seen.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .unwrap();
    let publisher = t
        .robot
        .declare_publisher(&key)
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    // Until the route exists, puts go nowhere: wait for a probe to arrive.
    let probe = proto::encode(&State {
        seq: u64::MAX,
        ..State::default()
    })
    .unwrap();
    let probes = t.station.declare_subscriber(&key).await.unwrap();
    loop {
        publisher.put(probe.clone()).await.unwrap();
        if tokio::time::timeout(Duration::from_millis(50), probes.recv_async())
            .await
            .is_ok()
        {
            break;
        }
    }
    drop(probes);
    let mut state = State {
        drive_freq_hz: 16.4,
        natural_freq_hz: 17.2,
        damping_ratio: 0.1,
        stroke_amplitude_m: 0.004,
        ..State::default()
    };
    let started = Instant::now();
    let mut next = Instant::now();
    for seq in 0..count as u64 {
        state.seq = seq;
        state.t_ns = epoch.elapsed().as_nanos() as u64;
        publisher.put(proto::encode(&state).unwrap()).await.unwrap();
        if let Some(interval) = interval {
            next += interval;
            tokio::time::sleep_until(next.into()).await;
        }
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    while received.load(Ordering::Relaxed) < count as u64 && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let elapsed = started.elapsed();
    drop(subscriber);
    let delays = delays.lock().unwrap().clone();
    (delays, elapsed)
}

fn main() {
    let quick = std::env::args().any(|a| a == "--test");
    let (latency_count, throughput_count) = if quick {
        (100, 2_000)
    } else {
        (2_000, 100_000)
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async move {
        let security = security();
        let size = proto::encode(&State::default()).unwrap().len();
        println!(
            "telemetry: State messages of ~{size}+ bytes, all sessions in one process on loopback"
        );
        println!(
            "{:<32} {:>9} {:>9} {:>9} {:>12} {:>6}",
            "topology", "p50 µs", "p99 µs", "max µs", "msgs/s", "lost"
        );
        for which in 0..4 {
            let topology = match which {
                0 => peer_to_peer().await,
                1 => via_router(false, false, &security).await,
                2 => via_router(true, false, &security).await,
                _ => via_router(true, true, &security).await,
            };
            let (mut latency, _) =
                measure(&topology, latency_count, Some(Duration::from_millis(1))).await;
            latency.sort_unstable();
            let (delivered, elapsed) = measure(&topology, throughput_count, None).await;
            println!(
                "{:<32} {:>9.0} {:>9.0} {:>9.0} {:>12.0} {:>6}",
                topology.name,
                percentile_us(&latency, 0.5),
                percentile_us(&latency, 0.99),
                percentile_us(&latency, 1.0),
                delivered.len() as f64 / elapsed.as_secs_f64(),
                throughput_count - delivered.len(),
            );
            topology.robot.close().await.unwrap();
            topology.station.close().await.unwrap();
        }
    });
}
