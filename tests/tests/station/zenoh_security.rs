//! Encrypted and authenticated Zenoh links through a site router, and the fleet's access
//! control: certificates are made per test, every refusal is checked beside an
//! acceptance so that a dead link cannot pass for a refused one.

use fleet_link::loopback::free_loopback_endpoint;
use fleet_link::{FleetAcl, ZenohArgs};
use proto::{Command, CommandKind, Direction, State};
use robot_agent::link::{AgentOptions, LinkError};
use robot_agent::sim_agent::{sim_controller, SimAgent};
use sim_backend::SimConfig;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use vibrobot_tests::pki::TestCa;
use vibrobot_tests::station::*;

fn tls_endpoint() -> String {
    free_loopback_endpoint()
        .unwrap()
        .replacen("tcp/", "tls/", 1)
}

/// Whether a client with `tune` reaches the router: the session opens and a message it
/// publishes arrives at `witness`, a subscriber known to be connected.
async fn reaches(
    endpoint: &str,
    witness: &zenoh::Session,
    tune: impl FnOnce(&mut ZenohArgs),
) -> bool {
    let key = format!("probe/{}", probe_suffix());
    let subscriber = witness.declare_subscriber(&key).await.unwrap();
    let opened = tokio::time::timeout(Duration::from_secs(10), client_session(endpoint, tune))
        .await
        .expect("open neither succeeds nor fails");
    let Ok(client) = opened else {
        return false;
    };
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut arrived = false;
    while Instant::now() < deadline && !arrived {
        client.put(&key, "hello").await.unwrap();
        arrived = tokio::time::timeout(Duration::from_millis(100), subscriber.recv_async())
            .await
            .is_ok();
    }
    client.close().await.unwrap();
    arrived
}

fn probe_suffix() -> String {
    format!(
        "{:08x}",
        std::process::id() ^ Instant::now().elapsed().subsec_nanos()
    )
}

fn trust(ca: &Path) -> impl FnOnce(&mut ZenohArgs) + '_ {
    move |args| args.zenoh_tls_ca = Some(ca.to_owned())
}

#[tokio::test(flavor = "multi_thread")]
async fn tls_links_need_a_certificate_from_the_trusted_authority() {
    let scratch = scratch_dir("vibrobot-tls");
    let dir = scratch.path();
    let site = TestCa::new(dir, "site");
    let rogue = TestCa::new(dir, "rogue");
    let router_identity = site.issue("router");
    let endpoint = tls_endpoint();
    let _router = start_router(&endpoint, |args| router_identity.show(args), None).await;
    let witness = client_session(&endpoint, trust(&site.cert_path))
        .await
        .unwrap();
    assert!(reaches(&endpoint, &witness, trust(&site.cert_path)).await);
    assert!(
        !reaches(&endpoint, &witness, trust(&rogue.cert_path)).await,
        "a client that trusts another authority connected"
    );
    // The rogue authority's own certificate does not make a router out of an impostor.
    let impostor = rogue.issue("router");
    let fake_endpoint = tls_endpoint();
    let _fake = start_router(&fake_endpoint, |args| impostor.show(args), None).await;
    assert!(
        client_session(&fake_endpoint, trust(&site.cert_path))
            .await
            .is_err(),
        "a client accepted a router its authority never signed"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn mutual_tls_refuses_clients_without_a_site_certificate() {
    let scratch = scratch_dir("vibrobot-mtls");
    let dir = scratch.path();
    let site = TestCa::new(dir, "site");
    let rogue = TestCa::new(dir, "rogue");
    let router_identity = site.issue("router");
    let endpoint = tls_endpoint();
    let _router = start_router(
        &endpoint,
        |args| {
            router_identity.show(args);
            args.zenoh_tls_ca = Some(site.cert_path.clone());
            args.zenoh_mtls = true;
        },
        None,
    )
    .await;
    let with_identity = |ca: PathBuf, identity: vibrobot_tests::pki::Identity| {
        move |args: &mut ZenohArgs| {
            identity.show(args);
            args.zenoh_tls_ca = Some(ca);
            args.zenoh_mtls = true;
        }
    };
    let station = site.issue("station");
    let witness = client_session(
        &endpoint,
        with_identity(site.cert_path.clone(), station.clone()),
    )
    .await
    .unwrap();
    assert!(
        reaches(
            &endpoint,
            &witness,
            with_identity(site.cert_path.clone(), site.issue("robot-r1"))
        )
        .await
    );
    assert!(
        !reaches(&endpoint, &witness, trust(&site.cert_path)).await,
        "a client without a certificate connected"
    );
    assert!(
        !reaches(
            &endpoint,
            &witness,
            with_identity(site.cert_path.clone(), rogue.issue("robot-r1"))
        )
        .await,
        "a client with a certificate of another authority connected"
    );
}

fn write_users(dir: &Path, users: &[(&str, &str)]) -> PathBuf {
    let path = dir.join("users.txt");
    let lines: String = users.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    std::fs::write(&path, lines).unwrap();
    path
}

fn login(dir: &Path, user: &str, password: &str) -> impl FnOnce(&mut ZenohArgs) {
    let file = dir.join(format!("{user}-{password}.password"));
    std::fs::write(&file, format!("{password}\n")).unwrap();
    let user = user.to_owned();
    move |args| {
        args.zenoh_user = Some(user);
        args.zenoh_password_file = Some(file);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_wrong_password_cannot_join() {
    let scratch = scratch_dir("vibrobot-usrpwd");
    let dir = scratch.path();
    let users = write_users(
        dir,
        &[("station", "correct horse"), ("robot-r1", "battery staple")],
    );
    let endpoint = free_loopback_endpoint().unwrap();
    let _router = start_router(&endpoint, |args| args.zenoh_users_file = Some(users), None).await;
    let witness = client_session(&endpoint, login(dir, "station", "correct horse"))
        .await
        .unwrap();
    assert!(
        reaches(
            &endpoint,
            &witness,
            login(dir, "robot-r1", "battery staple")
        )
        .await
    );
    assert!(!reaches(&endpoint, &witness, login(dir, "robot-r1", "correct horse")).await);
    assert!(!reaches(&endpoint, &witness, login(dir, "nobody", "battery staple")).await);
    assert!(
        !reaches(&endpoint, &witness, |_| {}).await,
        "joined without a login"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn only_stations_command_and_robots_publish_only_themselves() {
    let ns = "acl";
    let scratch = scratch_dir("vibrobot-acl");
    let dir = scratch.path();
    let users = write_users(
        dir,
        &[
            ("station", "station-pw"),
            ("dashboard", "viewer-pw"),
            ("robot-r1", "r1-pw"),
            ("robot-r2", "r2-pw"),
        ],
    );
    let acl = FleetAcl {
        namespace: Some(ns.to_owned()),
        stations: vec!["station".into()],
        viewers: vec!["dashboard".into()],
        robots: [("r1", "robot-r1"), ("r2", "robot-r2")]
            .map(|(id, who)| (id.to_owned(), who.to_owned()))
            .into(),
        station_ids: [("station".to_owned(), vec!["gs-a".to_owned()])].into(),
        ..FleetAcl::default()
    };
    acl.check().unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let _router = start_router(
        &endpoint,
        |args| args.zenoh_users_file = Some(users),
        Some(&acl),
    )
    .await;

    let r1_session = client_session(&endpoint, login(dir, "robot-r1", "r1-pw"))
        .await
        .unwrap();
    let r1 = SimAgent::spawn_on(r1_session, ns, "r1", SimConfig::default()).unwrap();
    let station_session = client_session(&endpoint, login(dir, "station", "station-pw"))
        .await
        .unwrap();
    let station = TestStation::start_on(station_session, ns, "gs-a", |_| {}).await;
    let viewer_session = client_session(&endpoint, login(dir, "dashboard", "viewer-pw"))
        .await
        .unwrap();
    let viewer = TestStation::start_on(viewer_session, ns, "gs-view", |o| {
        o.ack_timeout = Duration::from_millis(500);
    })
    .await;
    station.wait_online("r1").await;
    viewer.wait_online("r1").await;
    wait_until("the viewer sees r1's telemetry", WAIT, || {
        viewer.handle.fleet.states_received("r1") > 10
    })
    .await;

    // The station commands, and the robot answers and drives.
    let http = reqwest::Client::new();
    let forward = r#"{"direction":"forward","speed":0.8}"#;
    let (status, ack) = post(
        &http,
        &format!("{}/robots/r1/command", station.base),
        forward,
    )
    .await;
    assert_eq!(
        (status.as_u16(), ack["result"].as_str()),
        (200, Some("accepted")),
        "{ack}"
    );
    wait_until("r1 driving", WAIT, || {
        r1.sim.lock().rotor_setpoint_hz() > 5.0
    })
    .await;
    let (status, _) = post(&http, &format!("{}/robots/r1/stop", station.base), "").await;
    assert_eq!(status, 200);
    wait_until("r1 stopped", WAIT, || {
        r1.sim.lock().rotor_setpoint_hz() == 0.0
    })
    .await;

    // The viewer may watch but not command: its query never reaches the robot.
    let (status, body) = post(
        &http,
        &format!("{}/robots/r1/command", viewer.base),
        forward,
    )
    .await;
    assert_ne!(status, 200, "{body}");

    // Another robot's identity can neither command r1 nor speak for it.
    let impostor = client_session(&endpoint, login(dir, "robot-r2", "r2-pw"))
        .await
        .unwrap();
    let command = Command {
        command_id: 1,
        station_id: "gs-a".into(),
        kind: CommandKind::Drive {
            direction: Direction::Forward,
            speed: 1.0,
        },
        sent_unix_ns: 0,
    };
    let replies = impostor
        .get(proto::keys::robot_command(ns, "r1", &command.station_id))
        .payload(proto::encode(&command).unwrap())
        .timeout(Duration::from_millis(500))
        .await
        .unwrap();
    assert!(
        replies.recv_async().await.is_err(),
        "r1 answered robot-r2's command"
    );
    // Station and viewer may ask r1 about itself, and only r1 answers for r1: robot-r2's
    // forged answer never reaches them.
    let (status, genuine) = get(&http, &format!("{}/robots/r1/info", station.base)).await;
    assert_eq!(status, 200, "{genuine}");
    let mut forged_info: proto::RobotInfo = serde_json::from_value(genuine.clone()).unwrap();
    forged_info.agent_version = "forged".into();
    let forged_answer = proto::encode(&forged_info).unwrap();
    let forger_key = proto::keys::robot_info(ns, "r1");
    let _forger = impostor
        .declare_queryable(proto::keys::robot_info(ns, "r1"))
        .callback(move |query| {
            let _ = zenoh::Wait::wait(query.reply(&forger_key, forged_answer.clone()));
        })
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    for base in [&station.base, &viewer.base] {
        for _ in 0..3 {
            let (status, info) = get(&http, &format!("{base}/robots/r1/info")).await;
            assert_eq!((status.as_u16(), &info), (200, &genuine), "{base}");
        }
    }
    let forged = State {
        seq: u64::MAX,
        ..State::default()
    };
    let own = State {
        seq: 7,
        ..State::default()
    };
    // The station identity is bound to gs-a: its beats as gs-a pass, as gs-z they must not.
    let forged_beat = proto::Heartbeat {
        station_id: "gs-z".into(),
        seq: 0,
        t_ns: 0,
    };
    let other_station = client_session(&endpoint, login(dir, "station", "station-pw"))
        .await
        .unwrap();
    // Nor command as gs-z: the robot would follow gs-z's heartbeats.
    let as_gs_z = Command {
        station_id: "gs-z".into(),
        ..command.clone()
    };
    let replies = other_station
        .get(proto::keys::robot_command(ns, "r1", "gs-z"))
        .payload(proto::encode(&as_gs_z).unwrap())
        .timeout(Duration::from_millis(500))
        .await
        .unwrap();
    assert!(
        replies.recv_async().await.is_err(),
        "r1 answered a command from gs-z, which the station identity may not be"
    );
    assert_eq!(r1.sim.lock().rotor_setpoint_hz(), 0.0);
    let watcher = client_session(&endpoint, login(dir, "dashboard", "viewer-pw"))
        .await
        .unwrap();
    let subscribe = |key: String| watcher.declare_subscriber(key);
    let r1_states = subscribe(proto::keys::robot_state(ns, "r1")).await.unwrap();
    let r2_states = subscribe(proto::keys::robot_state(ns, "r2")).await.unwrap();
    let beats = subscribe(proto::keys::station_heartbeat(ns, "*"))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sends = [
        (
            &impostor,
            proto::keys::robot_state(ns, "r1"),
            proto::encode(&forged).unwrap(),
        ),
        (
            &impostor,
            proto::keys::robot_state(ns, "r2"),
            proto::encode(&own).unwrap(),
        ),
        (
            &other_station,
            proto::keys::station_heartbeat(ns, "gs-z"),
            proto::encode(&forged_beat).unwrap(),
        ),
    ];
    for _ in 0..20 {
        for (session, key, payload) in &sends {
            session.put(key, payload.clone()).await.unwrap();
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let decoded = |samples: Vec<zenoh::sample::Sample>| -> Vec<u64> {
        samples
            .iter()
            .map(|s| proto::decode::<State>(&s.payload().to_bytes()).unwrap().seq)
            .collect()
    };
    let r1_seen = decoded(r1_states.drain().collect());
    let r2_seen = decoded(r2_states.drain().collect());
    assert!(
        r1_seen.len() > 10,
        "r1's own telemetry stopped: {r1_seen:?}"
    );
    assert!(
        !r1_seen.contains(&u64::MAX),
        "robot-r2's forgery passed as r1's state"
    );
    // robot-r2 is connected, and what it may publish arrives.
    assert_eq!(r2_seen, vec![7; 20]);
    let beaters: std::collections::BTreeSet<String> = beats
        .drain()
        .map(|s| s.key_expr().as_str().to_owned())
        .collect();
    assert_eq!(
        beaters,
        [proto::keys::station_heartbeat(ns, "gs-a")].into(),
        "heartbeats seen"
    );
    other_station.close().await.unwrap();
    watcher.close().await.unwrap();
    // Through all of this r1 never moved again.
    assert_eq!(r1.sim.lock().rotor_setpoint_hz(), 0.0);

    // r1's credentials copied onto a second robot: the ACL lets it ask whether r1 is
    // present, so it refuses to start rather than answer r1's commands too.
    let copy = client_session(&endpoint, login(dir, "robot-r1", "r1-pw"))
        .await
        .unwrap();
    let (controller, _) = sim_controller(SimConfig::default()).unwrap();
    let options = AgentOptions {
        namespace: ns.to_owned(),
        ..AgentOptions::new("r1")
    };
    let outcome = tokio::time::timeout(
        WAIT,
        robot_agent::link::run(copy.clone(), controller, options, std::future::pending()),
    )
    .await
    .expect("the copied r1 neither refused nor stopped");
    assert!(
        matches!(outcome, Err(LinkError::DuplicateRobotId(_))),
        "{outcome:?}"
    );
    copy.close().await.unwrap();

    impostor.close().await.unwrap();
    viewer.kill().await;
    station.kill().await;
    r1.stop().await;
}
