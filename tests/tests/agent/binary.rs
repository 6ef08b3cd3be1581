//! The `robot-agent` program as a user runs it.

use proto::{keys, AckResult, CommandKind, Direction, Mode, State};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio::time::timeout;
use vibrobot_tests::agent::{Station, WAIT};
use vibrobot_tests::free_port;
use vibrobot_tests::process::output_within;

/// Refusing bad input takes a program well under this; one still running took the input.
const REFUSAL_WITHIN: Duration = Duration::from_secs(20);

fn agent_command() -> Command {
    Command::new(vibrobot_tests::bins::path("robot-agent"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigterm_stops_the_motor_before_the_agent_exits() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = agent_command()
        .args([
            "--id",
            "bin1",
            "--backend",
            "sim",
            "--surface",
            "tarmac",
            "--namespace",
            "t-bin",
        ])
        .args(["--listen", &endpoint, "--no-multicast-scouting"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut station = Station::connect_to(&endpoint, "t-bin", "gs").await;
    let states = station
        .session
        .declare_subscriber(keys::robot_state("t-bin", "bin1"))
        .await
        .unwrap();
    let drive = CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    };
    assert_eq!(
        station.command_when_ready("bin1", drive).await.result,
        AckResult::Accepted
    );
    let deadline = Instant::now() + WAIT;
    loop {
        let sample = timeout(WAIT, states.recv_async()).await.unwrap().unwrap();
        let state: State = proto::decode(&sample.payload().to_bytes()).unwrap();
        if state.drive_freq_hz > 10.0 {
            break;
        }
        assert!(Instant::now() < deadline, "never drove");
    }
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    // The last state says the motor was stopped.
    let mut last = None;
    while let Ok(Ok(sample)) = timeout(Duration::from_secs(3), states.recv_async()).await {
        last = Some(proto::decode::<State>(&sample.payload().to_bytes()).unwrap());
    }
    let last = last.unwrap();
    assert_eq!(last.drive_freq_hz, 0.0, "{last:?}");
    assert_eq!(last.mode, Mode::Idle);
    let exit = child.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(
        stderr.contains("bin1") && stderr.contains("tcp/127.0.0.1"),
        "{stderr}"
    );
    assert!(stderr.contains("motor stopped"), "{stderr}");
}

/// A stalled journald, or a pipe nobody drains: the agent logs a line for every command,
/// and none of them may make its control thread wait.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_stderr_nobody_reads_does_not_hold_up_commands_or_the_stop() {
    use std::os::fd::AsRawFd;
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = vibrobot_tests::process::Reaped(
        agent_command()
            .args(["--id", "mute1", "--backend", "sim", "--namespace", "t-mute"])
            .args(["--listen", &endpoint, "--no-multicast-scouting"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The smallest pipe the kernel gives (a page): a few dozen lines fill it.
    let stderr = child.0.stderr.take().unwrap();
    nix::fcntl::fcntl(stderr.as_raw_fd(), nix::fcntl::FcntlArg::F_SETPIPE_SZ(4096)).unwrap();
    let mut station = Station::connect_to(&endpoint, "t-mute", "gs").await;
    let states = station
        .session
        .declare_subscriber(keys::robot_state("t-mute", "mute1"))
        .await
        .unwrap();
    let drive = |speed| CommandKind::Drive {
        direction: Direction::Forward,
        speed,
    };
    assert_eq!(
        station.command_when_ready("mute1", drive(1.0)).await.result,
        AckResult::Accepted
    );
    // Each accepted command is a log line of over 100 bytes: 300 of them are ten pipes full.
    for i in 0..300 {
        let ack = station
            .command("mute1", drive(0.5 + f64::from(i % 2) / 2.0))
            .await;
        assert_eq!(ack.result, AckResult::Accepted, "command {i}: {ack:?}");
    }
    let stop = station.command("mute1", CommandKind::Stop).await;
    assert_eq!(stop.result, AckResult::Accepted, "{stop:?}");
    let deadline = Instant::now() + WAIT;
    loop {
        let sample = timeout(WAIT, states.recv_async()).await.unwrap().unwrap();
        let state: State = proto::decode(&sample.payload().to_bytes()).unwrap();
        if state.mode == Mode::Idle && state.drive_freq_hz == 0.0 {
            break;
        }
        assert!(Instant::now() < deadline, "never stopped: {state:?}");
    }
    // Once stderr is read again the queued lines follow, to the stop's, and the agent
    // exits cleanly. (4096 lines wait: the writer's own test sees what a longer stall drops.)
    child.0.stderr = Some(stderr);
    let lines = vibrobot_tests::process::stderr_lines(&mut child.0);
    child.terminate();
    let line = |text| vibrobot_tests::process::line_with(&lines, text, WAIT).unwrap();
    line("id=301");
    line("command Stop accepted");
    line("motor stopped, agent exiting");
    let exit = child.0.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let scratch = scratch_dir("robot-agent-cli");
    let dir = scratch.path();
    let bad_robot = dir.join("bad.toml");
    std::fs::write(&bad_robot, "[robot]\nspring_stiffness_n_m = -5\n").unwrap();
    let missing = dir.join("missing.toml");
    let unknown_key = dir.join("unknown-key.toml");
    std::fs::write(&unknown_key, "id = \"r1\"\n\nfrobnicate = 3\n").unwrap();
    let cases: [(&[&str], &str); 22] = [
        (&["--backend", "serial", "--fleet", "3"], "--backend sim"),
        // Taken, and the serial library's refusal repeated as a board fault for ever.
        (
            &[
                "--id",
                "r1",
                "--backend",
                "serial",
                "--device",
                "/dev/ttyUSB0",
                "--baud",
                "99999999",
            ],
            "--baud 99999999 is faster than any serial adapter",
        ),
        (
            &["--id", "r1", "--backend", "sim", "--realtime-priority", "0"],
            "--realtime-priority",
        ),
        (&["--backend", "sim", "--fleet", "0"], "--fleet"),
        (
            &["--backend", "sim", "--fleet", "2", "--fleet-prefix", "a/"],
            "--fleet-prefix",
        ),
        (
            &[
                "--id",
                "r1",
                "--backend",
                "sim",
                "--metrics-bind",
                "robot:nine",
            ],
            "--metrics-bind",
        ),
        (&["--backend", "sim"], "--id"),
        // Ran in `fault`, retrying for ever, as for a board unplugged.
        (
            &[
                "--id",
                "r1",
                "--backend",
                "serial",
                "--device",
                bad_robot.to_str().unwrap(),
            ],
            "not a serial port, but a regular file",
        ),
        (&["--id", &"r".repeat(65), "--backend", "sim"], "--id"),
        (&["--id", "*", "--backend", "sim"], "--id"),
        // A station's name for a replayed robot: the fleet's stop, and Foxglove's
        // drives, would take a live one so named for a recording.
        (&["--id", "replay.r1", "--backend", "sim"], "replay."),
        (
            &[
                "--backend",
                "sim",
                "--fleet",
                "2",
                "--fleet-prefix",
                "replay.r",
            ],
            "replay.",
        ),
        (
            &["--config", unknown_key.to_str().unwrap()],
            "line 3: unknown key `frobnicate`",
        ),
        (
            &[
                "--id",
                "r1",
                "--backend",
                "sim",
                "--robot",
                missing.to_str().unwrap(),
            ],
            "missing.toml",
        ),
        (&["--id", "a/b", "--backend", "sim"], "--id"),
        (&["--id", "r1"], "--backend"),
        (
            &["--id", "r1", "--backend", "sim", "--telemetry-hz", "0"],
            "--telemetry-hz",
        ),
        (
            &[
                "--id",
                "r1",
                "--backend",
                "sim",
                "--failsafe-timeout-ms",
                "99999999999999",
            ],
            "--failsafe-timeout-ms",
        ),
        (
            &["--id", "r1", "--backend", "sim", "--backslip-limit", "0"],
            "--backslip-limit",
        ),
        (
            &["--id", "r1", "--backend", "sim", "--backslip-limit", "NaN"],
            "--backslip-limit",
        ),
        (
            &["--id", "r1", "--backend", "sim", "--surface", "ice"],
            "unknown surface",
        ),
        (
            &[
                "--id",
                "r1",
                "--backend",
                "sim",
                "--robot",
                bad_robot.to_str().unwrap(),
            ],
            "spring_stiffness_n_m",
        ),
    ];
    for (args, needle) in cases {
        let out = output_within(agent_command().args(args), REFUSAL_WITHIN);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        // Said once, not once per layer of the error chain.
        let message = stderr.split(": ").last().unwrap_or_default().trim();
        assert_eq!(stderr.matches(message).count(), 1, "{args:?}: {stderr}");
    }
    for flag in ["--help", "--version"] {
        assert!(agent_command().arg(flag).output().unwrap().status.success());
    }
}

#[test]
fn a_config_file_supplies_the_flags() {
    let scratch = scratch_dir("robot-agent-cfg");
    let dir = scratch.path();
    let config = dir.join("agent.toml");
    // A bad namespace proves the file was read, without starting anything.
    std::fs::write(
        &config,
        "id = \"cfg1\"\nbackend = \"sim\"\nnamespace = \"bad ns\"\n",
    )
    .unwrap();
    let out = agent_command()
        .args(["--config", config.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("namespace"), "{stderr}");
    std::fs::write(
        &config,
        "id = \"cfg1\"\nbackend = \"sim\"\ntelemetry_hz = 5000\n",
    )
    .unwrap();
    let out = agent_command()
        .args(["--config", config.to_str().unwrap()])
        .output()
        .unwrap();
    // The range check runs after parsing, and still blames the file's line.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "config file {}, line 3: key `telemetry_hz` must be 0.1 to 100 (a state each 10 ms control period at most), got 5000",
            config.display()
        )),
        "{stderr}"
    );
    // And a variable's, the variable.
    let out = agent_command()
        .env("VIBROBOT_FAILSAFE_TIMEOUT_MS", "5")
        .args(["--id", "cfg1", "--backend", "sim"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("error: environment variable VIBROBOT_FAILSAFE_TIMEOUT_MS must be 20"),
        "{stderr}"
    );
    // A variable's value that is not a number is said as the variable's.
    let out = agent_command()
        .env("VIBROBOT_TELEMETRY_HZ", "fifty")
        .args(["--id", "cfg1", "--backend", "sim"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("environment variable VIBROBOT_TELEMETRY_HZ: invalid value 'fifty'"),
        "{stderr}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_agent_logs_in_to_a_site_router_as_a_client() {
    use fleet_link::{router_config, FleetAcl, ZenohArgs, ZenohMode};
    let scratch = scratch_dir("agent-site");
    let dir = scratch.path();
    let users = dir.join("users.txt");
    std::fs::write(&users, "robot-site1:agent-pw\nstation:station-pw\n").unwrap();
    let password = dir.join("agent.password");
    std::fs::write(&password, "agent-pw\n").unwrap();
    let station_password = dir.join("station.password");
    std::fs::write(&station_password, "station-pw").unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let acl = FleetAcl {
        namespace: Some("t-site".into()),
        stations: vec!["station".into()],
        robots: [("site1".to_owned(), "robot-site1".to_owned())].into(),
        ..FleetAcl::default()
    };
    let router_args = ZenohArgs {
        listen: vec![endpoint.clone()],
        no_multicast_scouting: true,
        zenoh_users_file: Some(users),
        ..ZenohArgs::default()
    };
    let router = zenoh::open(router_config(&router_args, Some(&acl)).unwrap())
        .await
        .unwrap();
    // The login comes from a config file naming its password file relative to itself.
    let config = dir.join("agent.toml");
    std::fs::write(
        &config,
        "zenoh_user = \"robot-site1\"\nzenoh_password_file = \"agent.password\"\n",
    )
    .unwrap();
    assert!(password.exists());
    let mut child = agent_command()
        .args(["--id", "site1", "--backend", "sim", "--namespace", "t-site"])
        .args([
            "--mode",
            "client",
            "--connect",
            &endpoint,
            "--no-multicast-scouting",
        ])
        .arg("--config")
        .arg(&config)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let station_args = ZenohArgs {
        mode: Some(ZenohMode::Client),
        connect: vec![endpoint.clone()],
        no_multicast_scouting: true,
        zenoh_user: Some("station".into()),
        zenoh_password_file: Some(station_password),
        ..ZenohArgs::default()
    };
    let watcher = zenoh::open(station_args.to_config().unwrap())
        .await
        .unwrap();
    let states = watcher
        .declare_subscriber(keys::robot_state("t-site", "site1"))
        .await
        .unwrap();
    let sample = timeout(WAIT, states.recv_async()).await.unwrap().unwrap();
    let state: State = proto::decode(&sample.payload().to_bytes()).unwrap();
    assert_eq!(state.mode, Mode::Idle);
    child.kill().unwrap();
    child.wait().unwrap();
    watcher.close().await.unwrap();
    router.close().await.unwrap();
}

#[test]
fn the_deployment_guide_agent_config_is_understood() {
    let block = vibrobot_tests::deployment_example("backend = \"serial\"");
    let scratch = scratch_dir("agent-guide");
    let path = scratch.path().join("agent.toml");
    std::fs::write(&path, block).unwrap();
    let out = agent_command().arg("--config").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Every key is known: it gets as far as the certificate that is not on this machine.
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/etc/vibrobot/ca.pem"), "{stderr}");
}

/// An empty folder for one test's files, removed when dropped.
fn scratch_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("{name}-"))
        .tempdir()
        .unwrap()
}

#[test]
fn logs_are_plain_text_off_a_terminal_and_a_bad_rust_log_is_said() {
    let mut child = agent_command()
        .args(["--id", "log1", "--backend", "sim", "--namespace", "t-log"])
        .args(["--listen", "tcp/127.0.0.1:0", "--no-multicast-scouting"])
        .env("RUST_LOG", "info,zenoh=loud[")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = vibrobot_tests::process::stderr_lines(&mut child);
    let mut seen = Vec::new();
    while !seen.iter().any(|l: &String| l.contains("robot agent up")) {
        seen.push(
            lines
                .recv_timeout(WAIT)
                .expect("the agent never said it was up"),
        );
    }
    let _ = child.kill();
    let _ = child.wait();
    let text = seen.join("\n");
    assert!(
        text.contains("RUST_LOG=\"info,zenoh=loud[\" is not a log filter"),
        "{text}"
    );
    // Still logging at the default level after the warning.
    assert!(text.contains("INFO"), "{text}");
    assert!(
        !text.contains('\u{1b}'),
        "terminal colour codes in a pipe: {text:?}"
    );
}

use vibrobot_tests::exposition_samples as samples;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_agent_serves_its_metrics_and_they_follow_a_drive_and_a_failsafe() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let metrics_port = free_port();
    let child = agent_command()
        .args([
            "--id",
            "m1",
            "--backend",
            "sim",
            "--namespace",
            "t-agent-metrics",
        ])
        .args(["--listen", &endpoint, "--no-multicast-scouting"])
        .args(["--metrics-bind", &metrics_port.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = vibrobot_tests::process::Reaped(child);
    vibrobot_tests::process::wait_for_child_port(&mut child.0, metrics_port).unwrap();
    let url = format!("http://127.0.0.1:{metrics_port}/metrics");
    let http = reqwest::Client::new();
    let scrape = || async {
        let response = http.get(&url).send().await.unwrap();
        assert_eq!(response.status(), 200);
        let content_type = response.headers()["content-type"]
            .to_str()
            .unwrap()
            .to_owned();
        assert!(
            content_type.starts_with("application/openmetrics-text"),
            "{content_type}"
        );
        let text = response.text().await.unwrap();
        // Valid OpenMetrics to Prometheus' own parser, with the same samples.
        let parsed = vibrobot_tests::python::parse_openmetrics(&text);
        let m = samples(&text);
        assert_eq!(parsed.samples, m, "{parsed:?}");
        m
    };
    let idle = scrape().await;
    assert_eq!(
        idle[r#"vibrobot_agent_build_info{version="0.1.0",robot="m1"}"#],
        1.0
    );
    let wrong = http
        .get(format!("http://127.0.0.1:{metrics_port}/"))
        .send()
        .await
        .unwrap();
    assert_eq!(wrong.status(), 404);
    assert_eq!(idle[r#"vibrobot_agent_zenoh_links{kind="peer"}"#], 0.0);
    assert_eq!(idle[r#"vibrobot_agent_zenoh_links{kind="router"}"#], 0.0);

    let mut station = Station::connect_to(&endpoint, "t-agent-metrics", "gs").await;
    // The station's session is the agent's one peer (looked at twice a second).
    let deadline = Instant::now() + WAIT;
    loop {
        let m = scrape().await;
        if m[r#"vibrobot_agent_zenoh_links{kind="peer"}"#] == 1.0 {
            assert_eq!(m[r#"vibrobot_agent_zenoh_links{kind="router"}"#], 0.0);
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the station's link never counted: {m:?}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let drive = CommandKind::Drive {
        direction: Direction::Forward,
        speed: 1.0,
    };
    assert_eq!(
        station.command_when_ready("m1", drive).await.result,
        AckResult::Accepted
    );
    let deadline = Instant::now() + WAIT;
    let driving = loop {
        let m = scrape().await;
        if m["vibrobot_agent_drive_frequency_hertz"] > 10.0 {
            break m;
        }
        assert!(Instant::now() < deadline, "never drove: {m:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let modes: f64 = ["identifying", "tracking", "limiting"]
        .iter()
        .map(|m| driving[&format!(r#"vibrobot_agent_mode{{mode="{m}"}}"#)])
        .sum();
    assert_eq!(modes, 1.0, "{driving:?}");
    assert_eq!(driving[r#"vibrobot_agent_mode{mode="idle"}"#], 0.0);
    assert!(driving["vibrobot_agent_natural_frequency_hertz"] > 10.0);
    assert!(driving["vibrobot_agent_tick_lateness_seconds_count"] > 10.0);
    assert!(driving["vibrobot_agent_states_published_total"] > 0.0);
    assert!(
        driving["vibrobot_agent_heartbeat_age_seconds"] < 0.5,
        "{driving:?}"
    );
    assert_eq!(driving["vibrobot_agent_failsafes_total"], 0.0);
    assert_eq!(driving["vibrobot_agent_faults_total"], 0.0);
    assert_eq!(driving["vibrobot_agent_carried_away_total"], 0.0);
    // The program's own outbox, wired to its metrics: nothing waits, nothing dropped.
    assert_eq!(driving["vibrobot_agent_events_dropped_total"], 0.0);
    assert_eq!(driving["vibrobot_agent_commands_dropped_total"], 0.0);
    assert_eq!(driving["vibrobot_agent_log_lines_dropped_total"], 0.0);
    assert_eq!(
        driving["vibrobot_agent_link_crc_errors"], 0.0,
        "the simulator has no serial link"
    );

    // The station goes silent: failsafe, counted once; the heartbeat ages.
    station
        .beating
        .store(false, std::sync::atomic::Ordering::SeqCst);
    let deadline = Instant::now() + WAIT;
    let failed = loop {
        let m = scrape().await;
        if m[r#"vibrobot_agent_mode{mode="failsafe"}"#] == 1.0 {
            break m;
        }
        assert!(Instant::now() < deadline, "no failsafe: {m:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    tokio::time::sleep(Duration::from_millis(100)).await;
    let failed = {
        let later = scrape().await;
        assert!(
            later["vibrobot_agent_heartbeat_age_seconds"]
                >= failed["vibrobot_agent_heartbeat_age_seconds"]
        );
        later
    };
    assert_eq!(failed["vibrobot_agent_failsafes_total"], 1.0, "{failed:?}");
    assert!(
        failed["vibrobot_agent_heartbeat_age_seconds"] > 0.5,
        "{failed:?}"
    );
    assert_eq!(failed["vibrobot_agent_drive_frequency_hertz"], 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_fleet_process_runs_robots_that_each_answer_and_fail_safe_on_their_own() {
    use vibrobot_tests::station::TestStation;
    let ns = "t-agent-fleet";
    let metrics_port = free_port().to_string();
    let (mut child, endpoint) = listening_agent(&[
        "--backend",
        "sim",
        "--fleet",
        "3",
        "--namespace",
        ns,
        "--metrics-bind",
        &metrics_port,
    ]);
    let a = TestStation::start(&endpoint, ns, "gs-a", |_| {}).await;
    let b = TestStation::start(&endpoint, ns, "gs-b", |_| {}).await;
    for robot in ["r1", "r2", "r3"] {
        a.wait_online(robot).await;
        b.wait_online(robot).await;
    }
    let http = reqwest::Client::new();
    let drive = r#"{"direction":"forward","speed":0.6}"#;
    // Each robot answers its own commands: r1 and r2 from a, r3 from b.
    for (station, robot) in [(&a, "r1"), (&a, "r2"), (&b, "r3")] {
        let (status, ack) = vibrobot_tests::station::post(
            &http,
            &format!("{}/robots/{robot}/command", station.base),
            drive,
        )
        .await;
        assert_eq!(status, 200, "{robot}: {ack}");
        assert_eq!(ack["result"], "accepted", "{robot}: {ack}");
    }
    let mode = |robot: &str| {
        a.handle
            .fleet
            .get(robot)
            .and_then(|r| r.state)
            .map(|s| s.mode)
    };
    let deadline = Instant::now() + WAIT;
    while ["r1", "r2", "r3"]
        .iter()
        .any(|r| mode(r) == Some(Mode::Idle))
    {
        assert!(Instant::now() < deadline, "not all drive");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // b dies: only the robot it commanded fails safe.
    b.kill().await;
    let deadline = Instant::now() + WAIT;
    while mode("r3") != Some(Mode::Failsafe) {
        assert!(
            Instant::now() < deadline,
            "r3 did not fail safe: {:?}",
            mode("r3")
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    for robot in ["r1", "r2"] {
        assert!(
            matches!(
                mode(robot),
                Some(Mode::Identifying | Mode::Tracking | Mode::Limiting)
            ),
            "{robot}: {:?}",
            mode(robot)
        );
    }
    // The process's metrics say the same, robot by robot.
    let text = http
        .get(format!("http://127.0.0.1:{metrics_port}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let parsed = vibrobot_tests::python::parse_openmetrics(&text);
    let m = samples(&text);
    assert_eq!(parsed.samples, m, "{parsed:?}");
    assert_eq!(
        m[r#"vibrobot_agent_build_info{version="0.1.0",robots="3"}"#],
        1.0
    );
    let of = |name: &str, robot: &str| m[&format!(r#"{name}{{robot="{robot}"}}"#)];
    assert_eq!(of("vibrobot_agent_failsafes_total", "r3"), 1.0, "{text}");
    assert_eq!(
        m[r#"vibrobot_agent_mode{robot="r3",mode="failsafe"}"#], 1.0,
        "{text}"
    );
    for robot in ["r1", "r2"] {
        assert_eq!(of("vibrobot_agent_failsafes_total", robot), 0.0, "{text}");
        assert_eq!(
            m[&format!(r#"vibrobot_agent_mode{{robot="{robot}",mode="failsafe"}}"#)],
            0.0
        );
        assert!(
            of("vibrobot_agent_drive_frequency_hertz", robot) > 0.0,
            "{text}"
        );
        assert!(of("vibrobot_agent_states_published_total", robot) > 0.0);
    }
    // Every tick of the three robots, in one histogram for the process.
    assert!(m["vibrobot_agent_tick_lateness_seconds_count"] > 30.0);
    // The process stops: every robot's motor, then every presence token.
    child.terminate();
    let deadline = Instant::now() + WAIT;
    while ["r1", "r2", "r3"]
        .iter()
        .any(|r| a.handle.fleet.online(r) != Some(false))
    {
        assert!(Instant::now() < deadline, "robots still present");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    for robot in ["r1", "r2"] {
        let state = a.handle.fleet.get(robot).unwrap().state.unwrap();
        assert_eq!(
            state.drive_freq_hz, 0.0,
            "{robot}'s motor was not stopped: {state:?}"
        );
    }
    assert!(child.0.wait().unwrap().success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_fleet_file_runs_groups_of_different_robots_under_their_own_ids() {
    use vibrobot_tests::station::TestStation;
    let scratch = scratch_dir("robot-agent-fleet-file");
    let dir = scratch.path();
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/table1-b.toml"),
        dir.join("b.toml"),
    )
    .unwrap();
    let fleet = dir.join("fleet.toml");
    std::fs::write(
        &fleet,
        "[[robots]]\ncount = 1\nprefix = \"a\"\n\n[[robots]]\ncount = 1\nrobot = \"b.toml\"\nsurface = \"tarmac\"\nprefix = \"b\"\n",
    )
    .unwrap();
    let ns = "t-agent-fleet-file";
    let fleet = fleet.to_str().unwrap();
    // A fleet takes --realtime-priority (refused until 2026-12-24).
    let (child, endpoint) = listening_agent(&[
        "--backend",
        "sim",
        "--namespace",
        ns,
        "--fleet-file",
        fleet,
        "--realtime-priority",
        "10",
    ]);
    let station = TestStation::start(&endpoint, ns, "gs-a", |_| {}).await;
    let http = reqwest::Client::new();
    for robot in ["a1", "b1"] {
        station.wait_online(robot).await;
        let (status, ack) = vibrobot_tests::station::post(
            &http,
            &format!("{}/robots/{robot}/command", station.base),
            r#"{"direction":"forward","speed":1.0}"#,
        )
        .await;
        assert_eq!(status, 200, "{robot}: {ack}");
    }
    // Each says what it is: its own robot.toml and ground.
    for (robot, mass, ground) in [("a1", 1.0, "pv"), ("b1", 1.6, "tarmac")] {
        let (status, info) =
            vibrobot_tests::station::get(&http, &format!("{}/robots/{robot}/info", station.base))
                .await;
        assert_eq!(status, 200, "{robot}: {info}");
        assert_eq!(
            info["robot"]["oscillating_mass_kg"], mass,
            "{robot}: {info}"
        );
        let mu = robot_model::surface::preset(ground).unwrap().mu_static;
        assert_eq!(
            info["simulated_surface"]["mu_static"], mu,
            "{robot}: {info}"
        );
    }
    // Each robot identifies its own resonance: the heavier B's free-free mode is lower.
    let natural = |robot: &str| {
        station
            .handle
            .fleet
            .get(robot)
            .and_then(|r| r.state)
            .filter(|s| s.mode == Mode::Tracking)
            .map(|s| s.natural_freq_hz)
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let (Some(a), Some(b)) = (natural("a1"), natural("b1")) {
            if a > b + 1.0 {
                break;
            }
        }
        assert!(
            Instant::now() < deadline,
            "a1 {:?} Hz, b1 {:?} Hz",
            natural("a1"),
            natural("b1")
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    // Its pool runs under SCHED_FIFO where this machine allows it, else as before.
    let allowed = std::thread::spawn(|| robot_agent::link::realtime::enter(10).is_ok())
        .join()
        .unwrap();
    let policies = thread_policies(child.0.id(), "control-pool");
    assert!(!policies.is_empty(), "no control-pool thread");
    let expected = if allowed { 1 } else { 0 };
    assert!(
        policies.iter().all(|p| *p == expected),
        "policies {policies:?}, allowed: {allowed}"
    );
    child.stops_cleanly();
}

/// The scheduling policy (0 normal, 1 FIFO) of each of process `pid`'s threads whose
/// name starts with `prefix`.
fn thread_policies(pid: u32, prefix: &str) -> Vec<u32> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).unwrap();
    tasks
        .filter_map(|task| {
            let path = task.ok()?.path();
            let name = std::fs::read_to_string(path.join("comm")).ok()?;
            if !name.starts_with(prefix) {
                return None;
            }
            let stat = std::fs::read_to_string(path.join("stat")).ok()?;
            vibrobot_tests::stats::scheduling_policy(&stat)
        })
        .collect()
}

#[test]
fn a_bad_fleet_file_is_one_line_and_exit_code_2() {
    let scratch = scratch_dir("robot-agent-bad-fleet-file");
    let fleet = scratch.path().join("fleet.toml");
    std::fs::write(&fleet, "[[robots]]\ncount = 1\nsurface = \"ice\"\n").unwrap();
    let fleet = fleet.to_str().unwrap();
    for (args, expected) in [
        (
            vec!["--backend", "sim", "--fleet-file", fleet],
            "unknown surface",
        ),
        (
            vec!["--backend", "sim", "--fleet-file", fleet, "--fleet", "2"],
            "--fleet-file",
        ),
        (
            vec!["--backend", "sim", "--fleet-file", "/nonexistent/f.toml"],
            "cannot read",
        ),
    ] {
        let output = output_within(agent_command().args(&args), REFUSAL_WITHIN);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}

/// The `robot-agent` program with `args`, listening on a free loopback port (once it
/// listens): the process and the endpoint.
fn listening_agent(args: &[&str]) -> (vibrobot_tests::process::Reaped, String) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let child = agent_command()
        .args(args)
        .args(["--listen", &endpoint, "--no-multicast-scouting"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = vibrobot_tests::process::Reaped(child);
    let port: u16 = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    vibrobot_tests::process::wait_for_child_port(&mut child.0, port).unwrap();
    (child, endpoint)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_log_says_when_the_link_comes_and_goes_and_which_name_does_not_resolve() {
    let router = format!("tcp/127.0.0.1:{}", free_port());
    let unresolvable = "tcp/no-such-host.invalid:7447";
    let mut child = vibrobot_tests::process::Reaped(
        agent_command()
            .args(["--id", "lw1", "--backend", "sim", "--namespace", "t-lw"])
            .args(["--connect", &router, "--connect", unresolvable])
            .args(["--no-multicast-scouting"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let lines = vibrobot_tests::process::stderr_lines(&mut child.0);
    // Nothing listens at either endpoint: Zenoh retries them quietly in peer mode.
    let alone = vibrobot_tests::process::line_with(&lines, "no Zenoh link for 5 s", WAIT).unwrap();
    assert!(alone.contains("WARN"), "{alone}");
    assert!(
        alone.contains(&router) && alone.contains(unresolvable),
        "{alone}"
    );
    assert!(
        alone.contains("cannot resolve no-such-host.invalid"),
        "{alone}"
    );
    assert!(!alone.contains("cannot resolve 127.0.0.1"), "{alone}");

    let config =
        fleet_link::loopback::loopback_hub_config(fleet_link::ZenohMode::Router, &router).unwrap();
    let hub = zenoh::open(config).await.unwrap();
    let linked =
        vibrobot_tests::process::line_with(&lines, "linked to the Zenoh network", WAIT).unwrap();
    assert!(linked.contains("1 router(s)"), "{linked}");

    hub.close().await.unwrap();
    let lost = vibrobot_tests::process::line_with(&lines, "lost every Zenoh link", WAIT).unwrap();
    assert!(lost.contains("WARN") && lost.contains(&router), "{lost}");
}

/// The program answers `NS/robots/{id}/info` with what it was started as: its flags and
/// its robot.toml, on its own key, to a query for every robot too.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_agent_says_what_it_was_started_as_when_asked() {
    let ns = "t-agent-info";
    let table1_b = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/table1-b.toml");
    let (child, endpoint) = listening_agent(&[
        "--id",
        "info1",
        "--backend",
        "sim",
        "--namespace",
        ns,
        "--robot",
        table1_b,
        "--surface",
        "tarmac",
        "--travel-limits=-0.5,2.0",
        "--telemetry-hz",
        "20",
        "--failsafe-timeout-ms",
        "800",
        "--backslip-limit",
        "0.05",
    ]);
    let asker = vibrobot_tests::agent::session(None, Some(&endpoint)).await;
    // The queryable is declared with the presence token: wait for the robot to be there.
    let deadline = Instant::now() + WAIT;
    let (key, info) = loop {
        let replies = asker
            .get(keys::robot_info(ns, "*"))
            .timeout(Duration::from_millis(500))
            .await
            .unwrap();
        if let Ok(reply) = replies.recv_async().await {
            let sample = reply.result().unwrap();
            let info = proto::decode::<proto::RobotInfo>(&sample.payload().to_bytes()).unwrap();
            break (sample.key_expr().as_str().to_owned(), info);
        }
        assert!(Instant::now() < deadline, "no info answer");
    };
    assert_eq!(key, keys::robot_info(ns, "info1"));
    assert!(info.is_plausible(), "{info:?}");
    assert_eq!(info.agent_version, env!("CARGO_PKG_VERSION"));
    assert_eq!(info.backend, proto::BackendKind::Sim);
    assert_eq!(
        (
            info.telemetry_hz,
            info.failsafe_timeout_s,
            info.backslip_limit,
            info.control_period_s
        ),
        (20.0, 0.8, 0.05, 0.01)
    );
    assert_eq!(
        info.travel_limits,
        Some(proto::TravelLimits {
            min_m: -0.5,
            max_m: 2.0
        })
    );
    let b: robot_model::RobotFile =
        robot_model::RobotFile::load(std::path::Path::new(table1_b)).unwrap();
    assert_eq!(info.robot.oscillating_mass_kg, b.robot.oscillating_mass_kg);
    assert_eq!(info.robot.chassis_mass_kg, b.robot.chassis_mass_kg);
    assert_eq!(info.robot.motor_max_power_w, b.motor.max_power_w);
    let tarmac = robot_model::surface::preset("tarmac").unwrap();
    assert_eq!(
        info.simulated_surface.map(|s| s.mu_static),
        Some(tarmac.mu_static)
    );
    child.stops_cleanly();
}
