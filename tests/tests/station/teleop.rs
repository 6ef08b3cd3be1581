//! `ground-station teleop` under a real pseudo-terminal: keys drive the simulated robot
//! of a station, releasing them stops it, quitting stops it first and gives the terminal
//! back; a viewer token watches only.

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vibrobot_tests::process::Reaped;
use vibrobot_tests::station::{scratch_dir, Rig, TOKEN, WAIT};

const VIEWER: &str = "viewer-token-0123456789abcdef";

/// The console in a 120×36 pseudo-terminal: its keyboard, and all it wrote.
struct Console {
    child: Reaped,
    keyboard: std::fs::File,
    screen: Arc<Mutex<Vec<u8>>>,
}

impl Console {
    fn start(rig: &Rig, token_file: &std::path::Path) -> Console {
        let size = nix::pty::Winsize {
            ws_row: 36,
            ws_col: 120,
            ws_xpixel: 0,
            ws_ypixel: 0,
        };
        let pty = nix::pty::openpty(Some(&size), None).unwrap();
        let url = format!("http://{}", rig.station.handle.local_addr);
        let child = Command::new(vibrobot_tests::bins::path("ground-station"))
            .args(["teleop", "--url", &url, "--robot", "r1", "--token-file"])
            .arg(token_file)
            .env("TERM", "xterm-256color")
            .stdin(Stdio::from(pty.slave.try_clone().unwrap()))
            .stdout(Stdio::from(pty.slave.try_clone().unwrap()))
            .stderr(Stdio::from(pty.slave))
            .spawn()
            .unwrap();
        let master = std::fs::File::from(pty.master);
        let mut reader = master.try_clone().unwrap();
        let screen = Arc::new(Mutex::new(Vec::new()));
        let sink = screen.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n) = reader.read(&mut buf) {
                if n == 0 {
                    break;
                }
                sink.lock().unwrap().extend_from_slice(&buf[..n]);
            }
        });
        Console {
            child: Reaped(child),
            keyboard: master,
            screen,
        }
    }

    /// Everything the console wrote, escape sequences and all.
    fn shown(&self) -> String {
        String::from_utf8_lossy(&self.screen.lock().unwrap()).into_owned()
    }

    /// The screen as a terminal shows it now (a terminal emulator reads the bytes).
    fn screen(&self) -> String {
        let mut terminal = vt100::Parser::new(36, 120, 0);
        terminal.process(&self.screen.lock().unwrap());
        terminal.screen().contents()
    }

    async fn wait_for(&self, text: &str) {
        let deadline = Instant::now() + WAIT;
        while !self.screen().contains(text) {
            assert!(
                Instant::now() < deadline,
                "never showed {text:?}:\n{}",
                self.screen()
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    fn press(&mut self, keys: &[u8]) {
        self.keyboard.write_all(keys).unwrap();
        self.keyboard.flush().unwrap();
    }

    /// `key` every 40 ms for `how_long`, as a terminal repeats a held key.
    async fn hold(&mut self, key: u8, how_long: Duration) {
        let until = Instant::now() + how_long;
        while Instant::now() < until {
            self.press(&[key]);
            tokio::time::sleep(Duration::from_millis(40)).await;
        }
    }
}

fn setpoint(rig: &Rig) -> f64 {
    rig.station
        .handle
        .fleet
        .get("r1")
        .and_then(|r| r.state)
        .map_or(0.0, |s| s.speed_setpoint)
}

/// How long until r1's set-point reads 0 (at most `within`).
async fn stops_within(rig: &Rig, within: Duration) -> Duration {
    let started = Instant::now();
    while setpoint(rig) != 0.0 {
        assert!(
            started.elapsed() < within,
            "r1 still driving after {within:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    started.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn keys_drive_the_robot_release_stops_it_and_quitting_stops_it_first() {
    let scratch = scratch_dir("gs-teleop");
    let rig = Rig::start_with("t-teleop", 1, |o| o.viewer_token = Some(VIEWER.to_owned())).await;
    let token_file = scratch.path().join("token");
    std::fs::write(&token_file, TOKEN).unwrap();
    let mut console = Console::start(&rig, &token_file);
    console.wait_for("driving enabled").await;
    console.wait_for("robot r1").await;
    // Which agent drives it, as r1 told the station (Table 1's robot A, simulated).
    let agent = format!(
        "robot-agent       {} (sim), M 1 kg",
        env!("CARGO_PKG_VERSION")
    );
    console.wait_for(&agent).await;

    // Held: the robot drives at the console's 50 %.
    console.hold(b'i', Duration::from_secs(2)).await;
    assert_eq!(setpoint(&rig), 0.5, "the held key did not drive r1");
    let state = rig.station.handle.fleet.get("r1").unwrap().state.unwrap();
    assert_eq!(state.direction, proto::Direction::Forward);
    // Released: stopped by the deadman (0.5 s), not at once and not much later.
    let stopped_after = stops_within(&rig, Duration::from_secs(2)).await;
    assert!(
        stopped_after >= Duration::from_millis(300),
        "stopped after {stopped_after:?}: before the deadman"
    );

    // `q` twice: 70 %; then drive, and quit while driving.
    console.press(b"qq");
    console.hold(b'i', Duration::from_secs(1)).await;
    assert!((setpoint(&rig) - 0.7).abs() < 1e-9, "{}", setpoint(&rig));
    console.press(&[0x03]);
    // Quitting stops the robot first, then the console exits and gives the terminal back.
    stops_within(&rig, Duration::from_secs(2)).await;
    let deadline = Instant::now() + WAIT;
    let status = loop {
        if let Some(status) = console.child.0.try_wait().unwrap() {
            break status;
        }
        assert!(Instant::now() < deadline, "the console did not exit");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(status.success(), "{status:?}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    let shown = console.shown();
    let left = shown
        .rfind("\x1b[?1049l")
        .expect("the alternate screen was left");
    assert!(left > shown.rfind("\x1b[?1049h").unwrap());
    assert!(
        shown.contains("\x1b[?25h"),
        "the cursor was not shown again"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_viewer_token_watches_and_cannot_drive() {
    let scratch = scratch_dir("gs-teleop-viewer");
    let rig = Rig::start_with("t-teleop-viewer", 1, |o| {
        o.viewer_token = Some(VIEWER.to_owned())
    })
    .await;
    let token_file = scratch.path().join("viewer-token");
    std::fs::write(&token_file, VIEWER).unwrap();
    let mut console = Console::start(&rig, &token_file);
    console.wait_for("WATCHING ONLY (viewer token)").await;
    console.hold(b'i', Duration::from_secs(1)).await;
    assert_eq!(setpoint(&rig), 0.0, "a viewer drove");
    console.wait_for("may watch but not drive").await;
    // SIGTERM gives the terminal back too.
    let pid = console.child.0.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let deadline = Instant::now() + WAIT;
    while console.child.0.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "SIGTERM did not end the console");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(
        console.shown().contains("\x1b[?1049l"),
        "the terminal was not restored"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_station_that_stops_is_said_so_not_shown_as_a_lost_link() {
    let scratch = scratch_dir("gs-teleop-going");
    let rig = Rig::start("t-teleop-going", 1).await;
    let token_file = scratch.path().join("token");
    std::fs::write(&token_file, TOKEN).unwrap();
    let console = Console::start(&rig, &token_file);
    console.wait_for("robot r1").await;
    rig.station.kill().await;
    // Until 2026-12-25 the socket was dropped: "WebSocket protocol error: Connection
    // reset without closing handshake", as a cut cable would be.
    console
        .wait_for("the station closed the connection: the station is stopping")
        .await;
}

/// `K`: the whole fleet's stop from the console (the station's `/fleet/stop` service),
/// while robots the console does not drive are driving, and what the station answered.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn shift_k_stops_every_robot_and_shows_what_the_station_answered() {
    let scratch = scratch_dir("gs-teleop-fleet");
    let rig = Rig::start("t-teleop-fleet", 2).await;
    let token_file = scratch.path().join("token");
    std::fs::write(&token_file, TOKEN).unwrap();
    for id in ["r1", "r2"] {
        let url = rig.url(&format!("/robots/{id}/command"));
        let forward = r#"{"direction":"forward","speed":0.6}"#;
        let (status, body) = vibrobot_tests::station::post(&rig.http, &url, forward).await;
        assert_eq!(status, reqwest::StatusCode::OK, "{body}");
    }
    let mut console = Console::start(&rig, &token_file);
    console.wait_for("driving enabled").await;
    console.press(b"K");
    console.wait_for("stopped 2 of 2 online robots").await;
    for agent in &rig.agents {
        let deadline = Instant::now() + WAIT;
        while agent.sim.lock().rotor_setpoint_hz() != 0.0 {
            assert!(Instant::now() < deadline, "{} drives on", agent.id);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    console.press(&[0x03]);
}
