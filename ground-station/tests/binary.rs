//! The `ground-station` program as a new user runs it.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn station() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ground-station"))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn demo_starts_serves_drives_and_stops_cleanly() {
    let dir = std::env::temp_dir().join(format!("gs-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let port = free_port();
    let mut child = station()
        .args([
            "demo",
            "--robots",
            "2",
            "--bind",
            &format!("127.0.0.1:{port}"),
        ])
        .arg("--archive-dir")
        .arg(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let token = loop {
        if let Ok(token) = std::fs::read_to_string(dir.join(".token")) {
            if http.get(format!("{base}/health")).send().await.is_ok() {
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
        let robots: serde_json::Value = http
            .get(format!("{base}/robots"))
            .bearer_auth(&token)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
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
    let ack: serde_json::Value = http
        .post(format!("{base}/robots/r2/command"))
        .bearer_auth(&token)
        .body(r#"{"direction":"forward","speed":0.7}"#)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(ack["result"], "accepted", "{ack}");
    tokio::time::sleep(Duration::from_secs(2)).await;
    let robot: serde_json::Value = http
        .get(format!("{base}/robots/r2"))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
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
    let cases: [(&[&str], &str); 5] = [
        (&["serve", "--bind", &public], "--token-file"),
        (
            &["serve", "--token-file", "/nonexistent/token"],
            "/nonexistent/token",
        ),
        (&["demo", "--robots", "0"], "--robots"),
        (&["serve", "--namespace", "a b"], "namespace"),
        (&["replay", "no-such-mission.mcap"], "cannot read"),
    ];
    for (args, needle) in cases {
        let out = station().args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    let out = station().arg("--frobnicate").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    for flag in ["--help", "--version"] {
        assert!(station().arg(flag).output().unwrap().status.success());
    }
}
