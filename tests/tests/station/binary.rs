//! The `ground-station` program as a new user runs it.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vibrobot_tests::free_port;
use vibrobot_tests::process::{free_ports, wait_for_child_port, Reaped};
use vibrobot_tests::station::{get_as, post_as, scratch_dir};

fn station() -> Command {
    Command::new(vibrobot_tests::bins::path("ground-station"))
}

/// `demo` with `robots` on `port`, its missions in `dir`, its stdout piped.
fn demo(robots: usize, port: u16, dir: &std::path::Path) -> std::process::Child {
    vibrobot_tests::station::demo_command(robots, port, dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_starts_serves_drives_and_stops_cleanly() {
    let scratch = scratch_dir("gs-demo");
    let dir = scratch.path().join("missions");
    let port = free_port();
    let mut child = demo(2, port, &dir);
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let token = loop {
        // Ready, not merely alive: while it starts, the API answers 503 `starting`.
        if let Ok(token) = std::fs::read_to_string(dir.join(".token")) {
            let ready = http.get(format!("{base}/ready")).send().await;
            if ready.is_ok_and(|r| r.status() == reqwest::StatusCode::OK) {
                break token.trim().to_owned();
            }
        }
        assert!(Instant::now() < deadline, "demo never came up");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(dir.join(".token"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
    }
    // Both robots appear.
    let robots = loop {
        let (_, robots) = get_as(&http, &format!("{base}/robots"), &token).await;
        if robots
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["online"] == true)
            .count()
            == 2
        {
            break robots;
        }
        assert!(Instant::now() < deadline, "robots never online: {robots}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(robots[0]["id"], "r1");
    let (_, ack) = post_as(
        &http,
        &format!("{base}/robots/r2/command"),
        &token,
        r#"{"direction":"forward","speed":0.7}"#,
    )
    .await;
    assert_eq!(ack["result"], "accepted", "{ack}");
    tokio::time::sleep(Duration::from_secs(2)).await;
    let (_, robot) = get_as(&http, &format!("{base}/robots/r2"), &token).await;
    assert!(
        robot["state"]["odometry_m"].as_f64().unwrap() > 0.05,
        "{robot}"
    );

    assert!(Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let exit = child.wait().unwrap();
    assert!(exit.success(), "{exit:?}");
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    assert!(
        stdout.contains(".token") && stdout.contains("curl"),
        "{stdout}"
    );
}

#[test]
fn unsafe_or_bad_invocations_are_one_line_and_exit_code_2() {
    let port = free_port().to_string();
    let public = format!("0.0.0.0:{port}");
    // A good token, for the cases about something else (it is read before the archive
    // folder is made).
    let tokens = scratch_dir("gs-bad-invocations");
    let token_file = |name: &str, token: &str| {
        let path = tokens.path().join(name);
        std::fs::write(&path, format!("{token}\n")).unwrap();
        std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o600))
            .unwrap();
        path.to_str().unwrap().to_owned()
    };
    let good_token = &token_file("token", "a-long-random-secret-token-0123");
    let short_token = &token_file("short", "short");
    let short_said =
        format!("--viewer-token-file {short_token}: the token must be at least 16 characters");
    let cases: [(&[&str], &str); 27] = [
        (
            &["serve", "--mission-label", "gravel run"],
            "--mission-label \"gravel run\" may hold only ASCII letters",
        ),
        (
            &["demo", "--mission-label", ""],
            "--mission-label \"\" must be 1 to 64",
        ),
        (
            &["serve", "--split-duration-s", "1e300"],
            "--split-duration-s",
        ),
        (
            &["serve", "--archive-max-gb", "0"],
            "--archive-max-gb must be above 0",
        ),
        (
            &["serve", "--archive-max-gb", "nan"],
            "--archive-max-gb must be above 0",
        ),
        (&["serve", "--split-size-mb", "1e300"], "--split-size-mb"),
        (
            &["replay", "--start-offset-s", "1e300", "no-such.mcap"],
            "--start-offset-s",
        ),
        (
            &[
                "serve",
                "--token-file",
                good_token,
                "--archive-dir",
                "/proc/vibrobot-missions",
            ],
            "--archive-dir",
        ),
        (&["serve", "--bind", &public], "--token-file"),
        // Said as the flag: the path alone did not say it was the token's.
        (
            &["serve", "--token-file", "/nonexistent/token"],
            "--token-file /nonexistent/token: No such file",
        ),
        (&["serve", "--viewer-token-file", short_token], &short_said),
        (&["demo", "--robots", "0"], "--robots"),
        (&["serve", "--namespace", "a b"], "namespace"),
        (&["replay", "no-such-mission.mcap"], "cannot read"),
        // Said in one line: the warning that a file is being recorded came first.
        (&["replay", "/etc/hostname"], "is not an MCAP file"),
        // Read for ever, until memory ran out.
        (&["replay", "/dev/zero"], "is not a regular file"),
        (&["report", "/dev/zero"], "is not a regular file"),
        (
            &[
                "serve",
                "--tls-cert",
                "/nonexistent.pem",
                "--tls-key",
                "/nonexistent.pem",
            ],
            "/nonexistent.pem",
        ),
        (&["serve", "--tls-cert", "/etc/hostname"], "--tls-key"),
        (
            &[
                "serve",
                "--tls-cert",
                "/etc/hostname",
                "--tls-key",
                "/etc/hostname",
            ],
            "no PEM certificate",
        ),
        (&["serve", "--allow-origin", "evil"], "--allow-origin"),
        (
            &["serve", "--zenoh-tls-cert", "/etc/hostname"],
            "go together",
        ),
        (
            &[
                "serve",
                "--zenoh-user",
                "station",
                "--zenoh-password-file",
                "/nonexistent",
            ],
            "/nonexistent",
        ),
        (&["router", "--mode", "peer"], "router mode"),
        (&["serve", "--acl", "/etc/hostname"], "--mode router"),
        (
            &["router", "--listen", "tls/127.0.0.1:1"],
            "needs --zenoh-tls-cert",
        ),
        (&["router", "--acl", "/nonexistent-acl.toml"], "cannot read"),
    ];
    for (args, needle) in cases {
        let out = vibrobot_tests::process::output_within(
            station().args(args),
            std::time::Duration::from_secs(20),
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    // Refused input leaves nothing behind: no archive folder, no token file.
    let scratch = scratch_dir("gs-untouched");
    let untouched = scratch.path().join("missions");
    // (The last three made the folder, then refused.)
    let same = scratch.path().join("same-token");
    std::fs::write(&same, "one-token-for-everyone-0123\n").unwrap();
    let same = same.to_str().unwrap();
    for bad in [
        &["--namespace", "a b"][..],
        &["--allow-origin", "evil"],
        &["--bind", &public],
        &["--token-file", "/nonexistent/token"],
        &["--token-file", same, "--viewer-token-file", same],
    ] {
        let out = station()
            .arg("serve")
            .args(bad)
            .arg("--archive-dir")
            .arg(&untouched)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2));
        assert!(
            !untouched.exists(),
            "{bad:?} created {}",
            untouched.display()
        );
    }
    // An archive "folder" that is a file is named as such, not as ".token: File exists".
    let file = scratch.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let out = station()
        .arg("serve")
        .arg("--archive-dir")
        .arg(&file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("is not a directory"), "{stderr}");
    let out = station()
        .arg("serve")
        .arg("--token-file")
        .arg(same)
        .arg("--viewer-token-file")
        .arg(same)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("different one"), "{stderr}");
    // A token no client can send (two lines, a space, a tab: a header value carries
    // none of them) made a station that answered every request 401.
    for (name, text) in [
        ("two-lines", "a-long-random-secret-token\nits-second-line\n"),
        ("a-space", "a-long-random secret-token\n"),
        ("a-tab", "a-long-random\tsecret-token\n"),
    ] {
        let path = scratch.path().join(name);
        std::fs::write(&path, text).unwrap();
        for flag in ["--token-file", "--viewer-token-file"] {
            let mut command = station();
            // Should it start after all, on no fixed port and not in the test's folder.
            command.args(["serve", "--bind", "127.0.0.1:0", "--archive-dir"]);
            command
                .arg(scratch.path().join("missions"))
                .arg(flag)
                .arg(&path);
            if flag == "--viewer-token-file" {
                command.arg("--token-file").arg(same);
            }
            let out = vibrobot_tests::process::output_within(
                &mut command,
                std::time::Duration::from_secs(20),
            );
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{flag} {name}: {stderr}");
            assert!(
                stderr.contains("one line of printable characters, no spaces"),
                "{flag} {name}: {stderr}"
            );
        }
    }
    let out = station().arg("--frobnicate").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    for flag in ["--help", "--version"] {
        assert!(station().arg(flag).output().unwrap().status.success());
    }
}

#[test]
fn a_value_out_of_range_is_blamed_on_the_file_line_or_the_variable_it_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_file(
        dir.path(),
        "station.toml",
        "[demo]\nrobots = 5000\n\n[replay]\nrate = 0\n",
    );
    let blamed = |args: &[&str], variable: Option<(&str, &str)>| {
        let mut command = station();
        command.args(args).arg("--config").arg(&config);
        if let Some((name, value)) = variable {
            command.env(name, value);
        }
        let out = command.output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        stderr
    };
    let file = config.display();
    let said = blamed(&["demo"], None);
    assert!(
        said.contains(&format!(
            "config file {file}, line 2: key `robots` must be between 1 and 1000, got 5000"
        )),
        "{said}"
    );
    let said = blamed(&["replay", "no-such.mcap"], None);
    assert!(
        said.contains(&format!(
            "config file {file}, line 5: key `rate` must be a positive number, got 0"
        )),
        "{said}"
    );
    let said = blamed(&["demo"], Some(("VIBROBOT_ROBOTS", "0")));
    assert!(
        said.contains("environment variable VIBROBOT_ROBOTS must be between 1 and 1000, got 0"),
        "{said}"
    );
    let said = blamed(&["demo", "--robots", "0"], None);
    assert!(
        said.contains("error: --robots must be between 1 and 1000, got 0"),
        "{said}"
    );
}

fn write_file(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Client-mode flags that log in to the router at `endpoint` as `user`.
fn login_args(
    endpoint: &str,
    user: &str,
    password_file: std::path::PathBuf,
) -> fleet_link::ZenohArgs {
    fleet_link::ZenohArgs {
        mode: Some(fleet_link::ZenohMode::Client),
        connect: vec![endpoint.to_owned()],
        no_multicast_scouting: true,
        zenoh_user: Some(user.into()),
        zenoh_password_file: Some(password_file),
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_site_router_with_logins_and_an_acl_carries_commands() {
    let scratch = scratch_dir("gs-site");
    let dir = scratch.path();
    let file = |name: &str, text: &str| write_file(dir, name, text);
    let users = file("users.txt", "station:station-pw\nrobot-r1:r1-pw\n");
    let acl = file(
        "fleet-acl.toml",
        "stations = [\"station\"]\n[robots]\nr1 = \"robot-r1\"\n",
    );
    let station_password = file("station.password", "station-pw\n");
    let token = file("token", SITE_TOKEN);

    // What zenohd would be given: the printed section is valid Zenoh configuration.
    let printed = station().arg("acl").arg(&acl).output().unwrap();
    assert!(printed.status.success());
    let section: serde_json::Value = serde_json::from_slice(&printed.stdout).unwrap();
    let mut config = zenoh::Config::default();
    config
        .insert_json5("access_control", &section["access_control"].to_string())
        .unwrap();

    let router_port = free_port();
    let router_endpoint = format!("tcp/127.0.0.1:{router_port}");
    // The router's flags from a config file whose paths are relative to it; the fleet
    // file names no namespace, so the router's applies.
    let router_config = file(
        "router.toml",
        &format!(
            "listen = [\"{router_endpoint}\"]\nno_multicast_scouting = true\nnamespace = \"site\"\nzenoh_users_file = \"users.txt\"\nacl = \"fleet-acl.toml\"\n"
        ),
    );
    assert!(users.exists() && acl.exists());
    let mut router = Reaped(
        station()
            .arg("router")
            .arg("--config")
            .arg(&router_config)
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    wait_for_child_port(&mut router.0, router_port).unwrap_or_else(|e| panic!("the router {e}"));
    let agent = logged_in_agent(&router_endpoint, file("r1.password", "r1-pw"), "site").await;
    // The same login with a wrong password is turned away.
    let wrong = login_args(
        &router_endpoint,
        "robot-r1",
        file("wrong.password", "guess"),
    );
    assert!(zenoh::open(wrong.to_config().unwrap()).await.is_err());

    let http_port = free_port();
    let _station = Reaped(
        station()
            .args(["serve", "--bind", &format!("127.0.0.1:{http_port}")])
            .args(["--mode", "client", "--connect", &router_endpoint])
            .args(["--no-multicast-scouting", "--namespace", "site"])
            .args(["--zenoh-user", "station", "--zenoh-password-file"])
            .arg(&station_password)
            .arg("--token-file")
            .arg(&token)
            .arg("--archive-dir")
            .arg(dir.join("missions"))
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    drive_r1_through(http_port, &agent, deadline).await;
    agent.stop().await;
}

/// Waits for r1 at the station on `http_port`, commands it over REST and sees it drive.
async fn drive_r1_through(
    http_port: u16,
    agent: &robot_agent::sim_agent::SimAgent,
    deadline: Instant,
) {
    let base = format!("http://127.0.0.1:{http_port}/api/v1");
    let http = reqwest::Client::new();
    // The station may still be starting: connection errors count as "not yet".
    let online = loop {
        let response = http
            .get(format!("{base}/robots/r1"))
            .bearer_auth(SITE_TOKEN)
            .send()
            .await;
        if let Ok(response) = response {
            let robot: serde_json::Value = response.json().await.unwrap_or_default();
            if robot["online"] == true && !robot["state"].is_null() {
                break robot;
            }
        }
        assert!(
            Instant::now() < deadline,
            "r1's telemetry never reached the station"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(online["state"]["backend"], "sim");
    let (_, ack) = post_as(
        &http,
        &format!("{base}/robots/r1/command"),
        SITE_TOKEN,
        r#"{"direction":"forward","speed":0.7}"#,
    )
    .await;
    assert_eq!(ack["result"], "accepted", "{ack}");
    while agent.sim.lock().rotor_setpoint_hz() < 5.0 {
        assert!(Instant::now() < deadline, "r1 never drove");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

const SITE_TOKEN: &str = "site-token-0123456789abcdef";

/// A robot agent in this process, logged in to the router at `endpoint`.
async fn logged_in_agent(
    endpoint: &str,
    password_file: std::path::PathBuf,
    namespace: &str,
) -> robot_agent::sim_agent::SimAgent {
    let args = login_args(endpoint, "robot-r1", password_file);
    // The router's port may open a moment before it takes logins.
    let deadline = Instant::now() + Duration::from_secs(10);
    let session = loop {
        match zenoh::open(args.to_config().unwrap()).await {
            Ok(session) => break session,
            Err(e) if Instant::now() < deadline => {
                eprintln!("login to {endpoint} failed, retrying: {e}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => panic!("cannot log in to {endpoint}: {e}"),
        }
    };
    robot_agent::sim_agent::SimAgent::spawn_on(
        session,
        namespace,
        "r1",
        sim_backend::SimConfig::default(),
    )
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_station_can_be_the_sites_router_and_enforce_the_acl() {
    let scratch = scratch_dir("gs-own-router");
    let dir = scratch.path();
    let file = |name: &str, text: &str| write_file(dir, name, text);
    let users = file("users.txt", "robot-r1:r1-pw\nrobot-r2:r2-pw\n");
    let acl = file(
        "fleet-acl.toml",
        "[robots]\nr1 = \"robot-r1\"\nr2 = \"robot-r2\"\n",
    );
    let token = file("token", SITE_TOKEN);
    let zenoh_port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{zenoh_port}");
    let http_port = free_port();
    let mut own_router = Reaped(
        station()
            .args(["serve", "--bind", &format!("127.0.0.1:{http_port}")])
            .args([
                "--mode",
                "router",
                "--listen",
                &endpoint,
                "--no-multicast-scouting",
            ])
            .arg("--zenoh-users-file")
            .arg(&users)
            .arg("--acl")
            .arg(&acl)
            .arg("--token-file")
            .arg(&token)
            .arg("--archive-dir")
            .arg(dir.join("missions"))
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(20);
    wait_for_child_port(&mut own_router.0, zenoh_port)
        .unwrap_or_else(|e| panic!("the station's router {e}"));
    let agent = logged_in_agent(&endpoint, file("r1.password", "r1-pw"), "vibrobot").await;
    drive_r1_through(http_port, &agent, deadline).await;
    // Another robot's identity, on the station's router, cannot command r1.
    let args = login_args(&endpoint, "robot-r2", file("r2.password", "r2-pw"));
    let impostor = zenoh::open(args.to_config().unwrap()).await.unwrap();
    let stop = proto::Command {
        command_id: 7,
        station_id: "impostor".into(),
        kind: proto::CommandKind::Stop,
        sent_unix_ns: 0,
    };
    let replies = impostor
        .get(proto::keys::robot_command(
            "vibrobot",
            "r1",
            &stop.station_id,
        ))
        .payload(proto::encode(&stop).unwrap())
        .timeout(Duration::from_millis(500))
        .await
        .unwrap();
    assert!(
        replies.recv_async().await.is_err(),
        "r1 took robot-r2's stop"
    );
    assert!(
        agent.sim.lock().rotor_setpoint_hz() > 5.0,
        "r1 was stopped by robot-r2"
    );
    impostor.close().await.unwrap();
    agent.stop().await;
}

/// The TOML examples of `docs/deployment.md`, found by a line each contains.
fn deployment_example(marker: &str) -> tempfile::NamedTempFile {
    let block = vibrobot_tests::deployment_example(marker);
    let file = tempfile::Builder::new()
        .prefix("deployment-")
        .suffix(".toml")
        .tempfile()
        .unwrap();
    std::fs::write(file.path(), block).unwrap();
    file
}

#[test]
fn the_deployment_guide_examples_are_understood() {
    let acl = deployment_example("identify_by");
    let out = station().arg("acl").arg(acl.path()).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(printed["access_control"]["default_permission"], "deny");
    // Every key of the station's example is known: it gets as far as the missing files.
    let serve = deployment_example("archive_dir");
    let out = station()
        .arg("serve")
        .arg("--config")
        .arg(serve.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("/etc/vibrobot/"), "{stderr}");
}

/// How `child` exited, if it did within `limit`; killed if not.
fn exited_within(
    child: &mut std::process::Child,
    limit: Duration,
) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_second_station_under_the_same_id_exits_at_once_and_leaves_no_mission() {
    let scratch = scratch_dir("gs-dup-id");
    let serve = |http_port: u16, archive: &str, zenoh: [&str; 2]| {
        let mut command = station();
        command
            .args(["serve", "--station-id", "gs-ops", "--namespace", "t-dup"])
            .args(["--bind", &format!("127.0.0.1:{http_port}")])
            .arg("--archive-dir")
            .arg(scratch.path().join(archive))
            .args(zenoh)
            .arg("--no-multicast-scouting")
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        command
    };
    // A port found free can be taken (say, as another test's outgoing local port) before
    // the station binds it: then try other ports.
    let mut attempts = 0;
    let (mut first, zenoh_endpoint, second_port) = loop {
        let [zenoh_port, first_port, second_port] = free_ports();
        let zenoh_endpoint = format!("tcp/127.0.0.1:{zenoh_port}");
        let mut first = serve(first_port, "first", ["--listen", &zenoh_endpoint])
            .spawn()
            .unwrap();
        match wait_for_child_port(&mut first, first_port) {
            Ok(()) => break (first, zenoh_endpoint, second_port),
            Err(e) if e.contains("in use") && attempts < 3 => attempts += 1,
            Err(e) => panic!("the first station {e}"),
        }
    };
    // The first must be up, beating, before the second starts: two stations starting at
    // once both hear nobody (the first's own probe took 1.5 s here, its port open all
    // along), which the runtime warning covers, not this exit.
    let (up_tx, up_rx) = std::sync::mpsc::channel();
    let first_log = std::io::BufReader::new(first.stderr.take().unwrap());
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(first_log).map_while(Result::ok) {
            if line.contains("API on http") {
                let _ = up_tx.send(());
            }
        }
    });
    up_rx
        .recv_timeout(Duration::from_secs(20))
        .expect("the first station came up");
    let mut second = serve(second_port, "second", ["--connect", &zenoh_endpoint])
        .spawn()
        .unwrap();
    // It gives up by itself; it must not sit there until someone presses Ctrl-C.
    let status = exited_within(&mut second, Duration::from_secs(15));
    let _ = first.kill();
    let _ = first.wait();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut second.stderr.take().unwrap(), &mut stderr).unwrap();
    let status = status.unwrap_or_else(|| panic!("the second gs-ops kept running: {stderr}"));
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("already beats as \"gs-ops\""), "{stderr}");
    let missions: Vec<_> = std::fs::read_dir(scratch.path().join("second"))
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .map(|e| e.file_name())
                .collect()
        })
        .unwrap_or_default();
    assert!(
        missions
            .iter()
            .all(|name| !name.to_string_lossy().ends_with(".mcap")),
        "{missions:?}"
    );
}

/// A newcomer's `demo` on a port another program has: said so, with the flag that
/// picks another (it said only "Address already in use").
#[test]
fn a_port_another_program_has_is_said_with_the_flag_to_choose_another() {
    let scratch = scratch_dir("gs-port-taken");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let out = vibrobot_tests::process::output_within(
        station()
            .args([
                "demo",
                "--bind",
                &format!("127.0.0.1:{port}"),
                "--archive-dir",
            ])
            .arg(scratch.path().join("missions")),
        Duration::from_secs(30),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let last = stderr.trim_end().lines().last().unwrap_or_default();
    assert!(last.contains("another program has this port"), "{stderr}");
    assert!(last.contains("--bind 127.0.0.1:PORT"), "{stderr}");
    drop(taken);
}

/// Two stations on one `--archive-dir`: the second took the first one's mission, being
/// recorded, for a truncated one, renamed it `NAME.mcap.truncated` (which the first went
/// on writing into) and put a stale copy under its name. It now exits at once, saying
/// which process holds the directory, once; the first's mission is left to it.
#[test]
fn a_second_station_on_the_same_archive_directory_exits_and_leaves_the_mission() {
    let scratch = scratch_dir("gs-same-archive");
    let archive = scratch.path().join("missions");
    let serve = |http_port: u16, id: &str| {
        let mut command = station();
        command
            .args(["serve", "--station-id", id, "--namespace", id])
            .args(["--bind", &format!("127.0.0.1:{http_port}")])
            .arg("--archive-dir")
            .arg(&archive)
            .args(["--listen", "tcp/127.0.0.1:0", "--no-multicast-scouting"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        command
    };
    let [first_port, second_port] = free_ports();
    let mut first = Reaped(serve(first_port, "t-archive-first").spawn().unwrap());
    wait_for_child_port(&mut first.0, first_port).unwrap();
    let mission = || -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(&archive)
            .unwrap()
            .filter_map(Result::ok)
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".mcap"))
            .collect();
        names.sort();
        names
    };
    // The API answers (503 `starting`) before the archive is open.
    let deadline = Instant::now() + Duration::from_secs(20);
    while mission().is_empty() {
        assert!(
            Instant::now() < deadline,
            "the first station never recorded"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let recording = mission();
    assert_eq!(recording.len(), 1, "{recording:?}");
    let mut second = serve(second_port, "t-archive-second").spawn().unwrap();
    let status = exited_within(&mut second, Duration::from_secs(15));
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut second.stderr.take().unwrap(), &mut stderr).unwrap();
    let status = status.unwrap_or_else(|| panic!("the second station kept running: {stderr}"));
    assert_eq!(status.code(), Some(1), "{stderr}");
    let said = format!("in use by another station (process {})", first.0.id());
    assert_eq!(stderr.matches(&said).count(), 1, "{stderr}");
    assert_eq!(
        mission(),
        recording,
        "the first station's mission was touched"
    );
    let _ = Command::new("kill")
        .args(["-TERM", &first.0.id().to_string()])
        .status();
    let _ = first.0.wait();
    let file = archive.join(&recording[0]);
    assert!(ground_station::archive::recover::is_complete(&file).unwrap());
}

/// `demo` with `robots` on `port`, its missions in `dir`, started by `sh` after
/// `limits` (`ulimit -n 256`, say), its stderr to `stderr`.
#[cfg(unix)]
fn demo_in_a_shell(
    limits: &str,
    robots: usize,
    port: u16,
    dir: &std::path::Path,
    stderr: Stdio,
) -> Reaped {
    let program = vibrobot_tests::bins::path("ground-station");
    Reaped(
        Command::new("sh")
            .arg("-c")
            .arg(format!(
                "{limits} && exec '{}' demo --robots {robots} --bind 127.0.0.1:{port} --archive-dir '{}'",
                program.display(),
                dir.display()
            ))
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .unwrap(),
    )
}

/// A mission file that cannot grow (a full disk in the field; here a file size limit)
/// used to stop the recording until the station restarted, `/ready` still "ready" and
/// the log saying only "I/O error from writing". Now the archive stalls, says why, and
/// goes on in a new file once there is room.
#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_file_that_cannot_grow_stalls_the_archive_and_a_new_file_takes_over() {
    let scratch = scratch_dir("gs-fsize");
    let dir = scratch.path().join("missions");
    let port = free_port();
    // Files of at most 400 blocks of 512 bytes; writing past that fails (EFBIG) rather
    // than killing the station with SIGXFSZ.
    let mut child = demo_in_a_shell("trap '' XFSZ; ulimit -f 400", 10, port, &dir, Stdio::null());
    wait_for_child_port(&mut child.0, port).unwrap();
    let base = format!("http://127.0.0.1:{port}");
    let token = std::fs::read_to_string(dir.join(".token")).unwrap();
    let token = token.trim();
    let http = reqwest::Client::new();
    let metrics = |name: &'static str| {
        let (http, url) = (http.clone(), format!("{base}/metrics"));
        let token = token.to_owned();
        async move {
            let text = http
                .get(url)
                .bearer_auth(token)
                .send()
                .await
                .unwrap()
                .text()
                .await
                .unwrap();
            vibrobot_tests::exposition_samples(&text)[name]
        }
    };
    // The first file reaches the limit: not ready, and why.
    let deadline = Instant::now() + Duration::from_secs(90);
    let reasons = loop {
        let (status, ready) = get_as(&http, &format!("{base}/api/v1/ready"), token).await;
        let reasons = ready["reasons"].to_string();
        // Not ready while it starts, too.
        if status == reqwest::StatusCode::SERVICE_UNAVAILABLE && reasons.contains("archive") {
            break reasons;
        }
        assert!(Instant::now() < deadline, "never stalled: {ready}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(
        reasons.contains("the archive cannot write") && reasons.contains("File too large"),
        "{reasons}"
    );
    assert_eq!(metrics("vibrobot_archive_stalled").await, 1.0);
    let (status, refused) = post_as(
        &http,
        &format!("{base}/api/v1/missions/current/markers"),
        token,
        r#"{"label":"lost"}"#,
    )
    .await;
    assert_eq!(
        status,
        reqwest::StatusCode::SERVICE_UNAVAILABLE,
        "{refused}"
    );
    assert_eq!(refused["error"]["code"], "archive_stalled");
    // What comes meanwhile is counted lost; then a new file takes the mission on.
    let written_at_stall = metrics("vibrobot_archive_messages_written_total").await;
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let files = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "mcap"))
            })
            .count();
        let written = metrics("vibrobot_archive_messages_written_total").await;
        if files >= 2 && written > written_at_stall {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no new file took over: {files} file(s), {written} written against {written_at_stall}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(metrics("vibrobot_archive_messages_lost_total").await > 0.0);
}

/// 240 silent sockets under a 256-descriptor limit used to leave `accept` failing (too
/// many open files) and the stop hanging while the robot drove.
#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_a_256_descriptor_limit_silent_sockets_cannot_hold_off_a_stop() {
    let scratch = scratch_dir("gs-fdlimit");
    let dir = scratch.path().join("missions");
    let port = free_port();
    let mut child = demo_in_a_shell("ulimit -n 256", 1, port, &dir, Stdio::piped());
    wait_for_child_port(&mut child.0, port).unwrap();
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let token = std::fs::read_to_string(dir.join(".token")).unwrap();
    let token = token.trim();
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let (_, ack) = post_as(
            &http,
            &format!("{base}/robots/r1/command"),
            token,
            r#"{"direction":"forward","speed":0.7}"#,
        )
        .await;
        if ack["result"] == "accepted" {
            break;
        }
        assert!(Instant::now() < deadline, "r1 never drove: {ack}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let mut silent = Vec::new();
    for _ in 0..240 {
        match tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
            Ok(socket) => silent.push(socket),
            Err(e) => panic!("connect failed after {}: {e}", silent.len()),
        }
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let operator = reqwest::Client::new();
    let stop = tokio::time::timeout(
        Duration::from_secs(5),
        operator
            .post(format!("{base}/robots/r1/stop"))
            .bearer_auth(token)
            .send(),
    )
    .await
    .expect("POST /stop hung behind 240 silent sockets")
    .unwrap();
    assert_eq!(stop.status(), reqwest::StatusCode::OK);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_, robot) = get_as(&http, &format!("{base}/robots/r1"), token).await;
    assert_eq!(robot["state"]["mode"], "idle", "{robot}");
    drop(silent);
}

/// `report` (like `replay` and `recover`, which read the same way) reads a mission
/// message by message: a file of 256 MiB, most of it on a topic the report skips, is
/// summarised in a small fraction of that memory. It read the whole file into memory
/// first (a peak of 260 MiB).
#[test]
fn report_reads_a_large_mission_without_holding_it_in_memory() {
    const MIB: usize = 1024 * 1024;
    let scratch = scratch_dir("gs-large-report");
    let path = scratch.path().join("large.mcap");
    let mut writer = mcap::WriteOptions::new()
        .compression(None)
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let state = writer
        .add_channel(0, "/robots/r1/state", "json", &Default::default())
        .unwrap();
    let blob = writer
        .add_channel(0, "/robots/r1/camera", "raw", &Default::default())
        .unwrap();
    let image = vec![0x5a_u8; MIB];
    for i in 0..256_u32 {
        let header = |channel_id| mcap::records::MessageHeader {
            channel_id,
            sequence: i,
            log_time: u64::from(i) * 20_000_000,
            publish_time: u64::from(i) * 20_000_000,
        };
        writer
            .write_to_known_channel(&header(blob), &image)
            .unwrap();
        let sample = proto::State {
            seq: u64::from(i),
            ..proto::State::default()
        };
        let sample = serde_json::to_vec(&sample).unwrap();
        writer
            .write_to_known_channel(&header(state), &sample)
            .unwrap();
    }
    writer.finish().unwrap();
    drop(writer);
    assert!(std::fs::metadata(&path).unwrap().len() >= 256 * MIB as u64);

    let (output, peak_kib) = vibrobot_tests::process::output_and_peak_kib(
        station().arg("report").arg(&path),
        Duration::from_secs(120),
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(stdout.contains("r1"), "{stdout}");
    // The report's own peak (~30 MiB); holding the file would take more than its
    // 256 MiB. (It was the peak of every child this test program had reaped, which the
    // other tests' stations once took past the bound.)
    let peak_mib = peak_kib / 1024;
    assert!(
        (1..160).contains(&peak_mib),
        "the report peaked at {peak_mib} MiB resident reading a 256 MiB mission"
    );
}

#[test]
fn a_station_alone_says_which_endpoints_it_is_still_trying() {
    let scratch = scratch_dir("gs-alone");
    let nobody = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = Reaped(
        station()
            .args(["serve", "--bind", "127.0.0.1:0", "--connect", &nobody])
            .args(["--no-multicast-scouting", "--archive-dir"])
            .arg(scratch.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let lines = vibrobot_tests::process::stderr_lines(&mut child.0);
    let alone = vibrobot_tests::process::line_with(
        &lines,
        "no Zenoh link for 5 s",
        Duration::from_secs(20),
    )
    .unwrap();
    assert!(
        alone.contains("WARN") && alone.contains(&format!("still trying {nobody}")),
        "{alone}"
    );
}

/// The `curl` lines `demo` prints for a newcomer to paste work as printed: each answers
/// 200 (health, the list, drives, a robot's state and info, its stop, the fleet's stop),
/// or 201 (a mission started).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_curl_commands_the_demo_prints_work_as_printed() {
    use std::io::BufRead;
    let scratch = scratch_dir("gs-demo-curl");
    let dir = scratch.path().join("missions");
    let port = free_port();
    let mut child = Reaped(demo(1, port, &dir));
    let stdout = std::io::BufReader::new(child.0.stdout.take().unwrap());
    let (lines, printed) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in stdout.lines().map_while(Result::ok) {
            if lines.send(line).is_err() {
                break;
            }
        }
    });
    // The commands come first, before "Ctrl-C stops …".
    let mut commands = Vec::new();
    loop {
        let line = printed
            .recv_timeout(Duration::from_secs(20))
            .expect("demo printed no commands");
        if line.starts_with("Ctrl-C") {
            break;
        }
        if let Some(command) = line.trim_start().strip_prefix("curl ") {
            commands.push(command.to_owned());
        }
    }
    assert!(commands.len() >= 8, "{commands:?}");
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let ready = http.get(format!("{base}/ready")).send().await;
        let (_, robots) = match ready {
            Ok(r) if r.status() == reqwest::StatusCode::OK => {
                let token = std::fs::read_to_string(dir.join(".token")).unwrap();
                get_as(&http, &format!("{base}/robots"), token.trim()).await
            }
            _ => (
                reqwest::StatusCode::SERVICE_UNAVAILABLE,
                serde_json::Value::Null,
            ),
        };
        if robots[0]["online"] == true {
            break;
        }
        assert!(Instant::now() < deadline, "demo never came up");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    for command in &commands {
        // As a user pastes it, in a shell (the token comes from `$(cat …)`), asking curl
        // only to say the status.
        let output = Command::new("sh")
            .arg("-c")
            .arg(format!(
                "curl -s -o /dev/null -w '%{{http_code}}' {command}"
            ))
            .output()
            .unwrap();
        let status = String::from_utf8_lossy(&output.stdout);
        let expected = if command.contains("/api/v1/missions") {
            "201"
        } else {
            "200"
        };
        assert_eq!(status, expected, "curl {command}");
    }
    let labelled = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.unwrap().file_name().into_string().ok())
        .filter(|n| n.ends_with("-gravel-3.mcap"))
        .count();
    assert_eq!(labelled, 1, "the printed mission start named no file");
}

/// A mission of `states` states of r1, 1 ms apart, as the station writes them.
fn mission_of_states(path: &std::path::Path, states: u64) {
    let recorder = ground_station::archive::Recorder::create(path, 0, Default::default()).unwrap();
    let state = serde_json::to_vec(&proto::State::default()).unwrap();
    for i in 0..states {
        let ns = i * 1_000_000;
        assert!(recorder.record_waiting(
            "r1",
            ground_station::archive::Topic::State,
            ns,
            ns,
            state.clone()
        ));
    }
    recorder.finish().unwrap();
}

/// The peak resident set (KiB) of `ground-station replay FILE --rate 1000`, played to
/// its end.
fn replay_peak_kib(file: &std::path::Path) -> u64 {
    let (output, peak) = vibrobot_tests::process::output_and_peak_kib(
        station()
            .arg("replay")
            .arg(file)
            .args(["--rate", "1000", "--no-multicast-scouting"])
            .args(["--listen", "tcp/127.0.0.1:0"]),
        Duration::from_secs(120),
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("replayed"), "{stderr}");
    peak
}

/// `replay` reads its mission as it plays it: 200,000 states more take it a few MiB
/// more, not the ~60 MiB of holding them all (it held them all, 477 MiB for a 1.7
/// million-state mission, and began to play only once it had read them).
/// The peak memory (MiB) of a demo station that replays, at 1000 times its speed, a
/// mission of `states` it found in its archive.
async fn station_replay_peak_mib(states: u64) -> f64 {
    let scratch = scratch_dir("gs-station-replay-memory");
    let dir = scratch.path().join("missions");
    std::fs::create_dir_all(&dir).unwrap();
    mission_of_states(&dir.join("large.mcap"), states);
    let port = free_port();
    let mut child = Reaped(
        vibrobot_tests::station::demo_command(1, port, &dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_for_child_port(&mut child.0, port).unwrap();
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let token = std::fs::read_to_string(dir.join(".token")).unwrap();
    let token = token.trim();
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    let replay = loop {
        let (status, replay) = post_as(
            &http,
            &format!("{base}/replays"),
            token,
            r#"{"mission":"large.mcap","rate":1000}"#,
        )
        .await;
        if status == reqwest::StatusCode::CREATED {
            break replay;
        }
        // 503 while the station starts.
        assert!(Instant::now() < deadline, "{status} {replay}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let id = replay["id"].as_u64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let (_, all) = get_as(&http, &format!("{base}/replays"), token).await;
        let finished = all
            .as_array()
            .and_then(|all| all.iter().find(|r| r["id"] == id))
            .is_some_and(|r| r["finished"] == true);
        if finished {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "replay {id} never finished: {all}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    vibrobot_tests::stats::memory_mib(&child.0.id().to_string(), "VmHWM:").unwrap()
}

/// A station's replay reads its mission as it plays: three times the mission, about
/// the same memory (the chunks read at once, not the mission). Until 2026-12-25 it held
/// every state (~290 bytes each: 116 MB more for these 400,000 more), so a thousand
/// robots' mission of more than 20 s could not be replayed at all.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_station_replays_a_large_mission_without_holding_it_in_memory() {
    let base = station_replay_peak_mib(201_000).await;
    let peak = station_replay_peak_mib(601_000).await;
    assert!(
        base > 0.0 && peak < base + 20.0,
        "{peak:.1} MiB replaying 601,000 states, {base:.1} MiB replaying 201,000"
    );
}

#[test]
fn replay_plays_a_large_mission_without_holding_it_in_memory() {
    let scratch = scratch_dir("gs-large-replay");
    let small = scratch.path().join("small.mcap");
    let large = scratch.path().join("large.mcap");
    mission_of_states(&small, 1_000);
    mission_of_states(&large, 201_000);
    let base = replay_peak_kib(&small);
    let peak = replay_peak_kib(&large);
    assert!(
        base > 0 && peak < base + 20 * 1024,
        "{peak} KiB replaying 201,000 states, {base} KiB replaying 1,000"
    );
}
