//! Replaying archived missions: at a rate, over Zenoh and into the station's WebSocket view.

use futures_util::StreamExt;
use ground_station::archive::replay::{self, Payload, ReplayControl, ReplayOptions};
use proto::{keys, State};
use reqwest::StatusCode;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{post, scratch_dir, Rig, TOKEN, WAIT};

/// A rig whose station recorded `seconds` of r1 driving; returns it, the mission file and
/// the folder that holds it (removed when dropped).
pub(crate) async fn recorded_mission(ns: &str, seconds: u64) -> (Rig, PathBuf, tempfile::TempDir) {
    let (rig, folder) = recording_r1_driving(ns).await;
    let dir = folder.path().to_path_buf();
    tokio::time::sleep(Duration::from_secs(seconds)).await;
    let (_, stopped) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    let file = dir.join(stopped["name"].as_str().unwrap());
    // Keep recording into a new mission so that the API's archive stays usable.
    let (status, _) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED);
    (rig, file, folder)
}

/// A rig whose station records into a scratch folder (removed when dropped), r1 driving.
async fn recording_r1_driving(ns: &str) -> (Rig, tempfile::TempDir) {
    let folder = scratch_dir(&format!("gs-replay-{ns}"));
    let archive_dir = folder.path().to_path_buf();
    let rig = Rig::start_with(ns, 1, move |o| o.archive_dir = Some(archive_dir)).await;
    let (status, _) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":0.7}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    (rig, folder)
}

/// Starts replaying mission `name` at rate 1 into the rig's station; returns its id.
async fn start_replay(rig: &Rig, name: &str) -> u64 {
    let (status, started) = post(
        &rig.http,
        &rig.url("/replays"),
        &format!(r#"{{"mission":"{name}","rate":1.0}}"#),
    )
    .await;
    assert_eq!(status, StatusCode::CREATED, "{started}");
    assert_eq!(started["loading"], false, "{started}");
    started["id"].as_u64().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_replay_at_rate_4_takes_a_quarter_of_the_recorded_span() {
    let (_rig, file, _folder) = recorded_mission("t-rate", 4).await;
    let messages = replay::load(&file, Some("r1"), usize::MAX, replay::Ending::Complete).unwrap();
    let span = messages.last().unwrap().offset_ns as f64 * 1e-9;
    assert!(span > 3.0, "{span}");
    let control = ReplayControl::default();
    let options = ReplayOptions {
        rate: 4.0,
        looped: false,
        start_offset: Duration::ZERO,
    };
    let started = Instant::now();
    let mut seen = Vec::new();
    let sent = replay::play(
        &mut replay::Loaded::new(&messages),
        options,
        &control,
        |m| seen.push(m.offset_ns),
    )
    .await;
    let wall = started.elapsed().as_secs_f64();
    eprintln!("span {span:.2} s replayed in {wall:.2} s at rate 4");
    assert_eq!(sent as usize, messages.len());
    assert!(seen.windows(2).all(|w| w[1] >= w[0]));
    assert!(
        (wall - span / 4.0).abs() < 0.1 * span / 4.0 + 0.05,
        "{wall:.3} s for a {span:.3} s mission"
    );

    // A start offset skips the beginning.
    let skipped = replay::play(
        &mut replay::Loaded::new(&messages),
        ReplayOptions {
            rate: 100.0,
            looped: false,
            start_offset: Duration::from_secs(2),
        },
        &control,
        |m| assert!(m.offset_ns >= 2_000_000_000),
    )
    .await;
    assert!(skipped > 0 && (skipped as usize) < messages.len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_replay_command_republishes_under_the_replay_namespace() {
    let (rig, file, _folder) = recorded_mission("t-cli", 2).await;
    let recorded: Vec<State> =
        replay::load(&file, Some("r1"), usize::MAX, replay::Ending::Complete)
            .unwrap()
            .into_iter()
            .filter_map(|m| match m.payload {
                Payload::State(s) => Some(s),
                Payload::Event(_) => None,
            })
            .collect();
    let replayed = rig
        .hub
        .declare_subscriber(keys::robot_state("t-cli/replay", "r1"))
        .await
        .unwrap();
    // Live keys stay quiet about the replay: nothing on the real robot's command key.
    let child = tokio::process::Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("replay")
        .arg(&file)
        .args([
            "--rate",
            "2",
            "--robot",
            "r1",
            "--namespace",
            "t-cli",
            "--no-multicast-scouting",
        ])
        .args(["--connect", &rig.hub_endpoint])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut got = Vec::new();
    let collect = async {
        while let Ok(sample) = replayed.recv_async().await {
            got.push(proto::decode::<State>(&sample.payload().to_bytes()).unwrap());
        }
    };
    let status = tokio::select! {
        status = child.wait_with_output() => status.unwrap().status,
        () = collect => unreachable!(),
    };
    assert!(status.success(), "{status:?}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    while let Ok(Some(sample)) = replayed.try_recv() {
        got.push(proto::decode::<State>(&sample.payload().to_bytes()).unwrap());
    }
    // The session needs a moment to reach the hub; everything after that arrives intact.
    assert!(
        got.len() >= recorded.len() * 9 / 10,
        "{} of {}",
        got.len(),
        recorded.len()
    );
    let first = recorded
        .iter()
        .position(|s| s == &got[0])
        .expect("replayed state not in the archive");
    assert_eq!(&recorded[first..first + got.len()], &got[..]);

    // A start past the end is one line and exit code 2, looped or not.
    let past_the_end = vibrobot_tests::process::output_within(
        std::process::Command::new(vibrobot_tests::bins::path("ground-station"))
            .arg("replay")
            .arg(&file)
            .args(["--loop", "--start-offset-s", "600"])
            .arg("--no-multicast-scouting"),
        WAIT,
    );
    let stderr = String::from_utf8_lossy(&past_the_end.stderr);
    assert_eq!(past_the_end.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--start-offset-s 600 is past the end of the mission"),
        "{stderr}"
    );
}

/// Replayed state frames of r1 seen within `window`.
async fn replay_frames<S, E>(socket: &mut S, window: Duration) -> usize
where
    S: futures_util::Stream<Item = Result<Message, E>> + Unpin,
{
    let until = tokio::time::Instant::now() + window;
    let mut count = 0;
    while let Ok(Some(Ok(Message::Text(text)))) =
        tokio::time::timeout_at(until, socket.next()).await
    {
        let frame: serde_json::Value = serde_json::from_str(&text).unwrap();
        if frame["robot_id"] == "replay.r1" && frame["type"] == "state" {
            count += 1;
        }
    }
    count
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_station_replays_into_its_websocket_view_and_the_replay_is_not_commandable() {
    let (rig, file, _folder) = recorded_mission("t-ws", 3).await;
    let name = file.file_name().unwrap().to_str().unwrap().to_owned();
    let mut request = rig
        .url("/ws")
        .replace("http://", "ws://")
        .as_str()
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    let (mut socket, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    // A start past the mission's end is refused (looped, it spun a core playing nothing),
    // and takes no place.
    let past_the_end = format!(r#"{{"mission":"{name}","loop":true,"start_offset_s":600}}"#);
    let (status, body) = post(&rig.http, &rig.url("/replays"), &past_the_end).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.starts_with("start_offset_s: is past the end of the mission"),
        "{body}"
    );
    // A huge number is quoted as sent, not in its three hundred digits (until 2026-12-25).
    for (field, huge) in [("rate", "1e300"), ("start_offset_s", "1e300")] {
        let start = format!(r#"{{"mission":"{name}","{field}":{huge}}}"#);
        let (status, body) = post(&rig.http, &rig.url("/replays"), &start).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.starts_with(&format!("{field}: must be")), "{body}");
        assert!(message.ends_with("got 1e300"), "{body}");
    }
    let (_, running) = vibrobot_tests::station::get(&rig.http, &rig.url("/replays")).await;
    assert_eq!(running.as_array().map(Vec::len), Some(0), "{running}");
    let id = start_replay(&rig, &name).await;

    let playing = replay_frames(&mut socket, Duration::from_millis(800)).await;
    assert!(playing >= 25, "{playing} replayed states in 0.8 s");
    let (status, paused) = post(&rig.http, &rig.url(&format!("/replays/{id}/pause")), "").await;
    assert_eq!(
        (status, paused["paused"].as_bool()),
        (StatusCode::OK, Some(true))
    );
    // Frames already on their way when the pause landed may still arrive; then silence.
    let _in_flight = replay_frames(&mut socket, Duration::from_millis(300)).await;
    let while_paused = replay_frames(&mut socket, Duration::from_millis(500)).await;
    assert_eq!(while_paused, 0);
    let (status, _) = post(
        &rig.http,
        &rig.url(&format!("/replays/{id}/seek")),
        r#"{"offset_s":0.5}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    // A seek past the end of a complete mission is refused as a start there is, and the
    // replay stays where it was (until 2026-12-25 it was taken, and ended the replay).
    let (status, body) = post(
        &rig.http,
        &rig.url(&format!("/replays/{id}/seek")),
        r#"{"offset_s":600}"#,
    )
    .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.starts_with("offset_s: is past the end of the mission"),
        "{body}"
    );
    // One replay by its id, as the list shows it.
    let (status, one) =
        vibrobot_tests::station::get(&rig.http, &rig.url(&format!("/replays/{id}"))).await;
    assert_eq!(status, StatusCode::OK, "{one}");
    assert_eq!(one["id"], id, "{one}");
    assert_eq!(one["position_s"], 0.5, "{one}");
    assert_eq!(one["finished"], false, "{one}");
    let (status, _) = post(&rig.http, &rig.url(&format!("/replays/{id}/resume")), "").await;
    assert_eq!(status, StatusCode::OK);
    assert!(replay_frames(&mut socket, Duration::from_millis(500)).await > 10);

    let (status, body) = post(
        &rig.http,
        &rig.url("/robots/replay.r1/command"),
        r#"{"direction":"forward","speed":0.5}"#,
    )
    .await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    let (status, stopped) = post(&rig.http, &rig.url(&format!("/replays/{id}/stop")), "").await;
    assert_eq!(
        (status, stopped["finished"].as_bool()),
        (StatusCode::OK, Some(true))
    );
    let (status, _) = post(
        &rig.http,
        &rig.url("/replays"),
        r#"{"mission":"nope.mcap"}"#,
    )
    .await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (status, _) = post(
        &rig.http,
        &rig.url("/replays"),
        &format!(r#"{{"mission":"{name}","rate":-1}}"#),
    )
    .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    // A replay id that is not a number is a replay that does not exist, said in the
    // API's words (until 2026-12-25: 400 `bad_request`, "Invalid URL: Cannot parse value
    // at index 0 with value `abc` to a `u64`", axum's).
    for id in ["abc", "99999999999999999999999", "-1", "12345"] {
        let (status, body) =
            vibrobot_tests::station::get(&rig.http, &rig.url(&format!("/replays/{id}"))).await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{id}: {body}");
        assert_eq!(body["error"]["code"], "unknown_replay", "{id}: {body}");
        let (status, body) = post(&rig.http, &rig.url(&format!("/replays/{id}/stop")), "").await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{id}: {body}");
        assert_eq!(body["error"]["code"], "unknown_replay", "{id}: {body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(
            message.contains(id) && message.contains("GET /replays"),
            "{body}"
        );
    }
    let _ = WAIT;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_mission_being_recorded_replays_what_it_holds_so_far() {
    let (rig, _folder) = recording_r1_driving("t-live").await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let (_, missions) = vibrobot_tests::station::get(&rig.http, &rig.url("/missions")).await;
    let recording = missions
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["recording"] == true)
        .unwrap_or_else(|| panic!("no mission being recorded: {missions}"));
    let name = recording["name"].as_str().unwrap().to_owned();
    // Its file ends in the middle of the writer's next chunk: a closed file that ended
    // so would be damaged (422 unreadable_mission), this one is still being written.
    start_replay(&rig, &name).await;
    let deadline = Instant::now() + WAIT;
    loop {
        let (status, robot) =
            vibrobot_tests::station::get(&rig.http, &rig.url("/robots/replay.r1")).await;
        if status == StatusCode::OK && robot["state"].is_object() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "no replayed state: {status} {robot}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The nice value of each of this process's threads named `replay-*`.
fn replay_threads_nice() -> Vec<(String, i64)> {
    let mut found = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if !comm.starts_with("replay-") {
            continue;
        }
        let stat = std::fs::read_to_string(task.path().join("stat")).unwrap_or_default();
        // After the command's closing parenthesis: state is field 3, nice field 19.
        let Some(fields) = stat.rfind(')').map(|at| &stat[at + 2..]) else {
            continue;
        };
        if let Some(nice) = fields.split_whitespace().nth(16) {
            found.push((comm.trim().to_owned(), nice.parse().unwrap()));
        }
    }
    found
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_station_replays_at_the_lowest_priority_so_that_live_work_comes_first() {
    let (rig, file, _folder) = recorded_mission("t-nice", 2).await;
    let name = file.file_name().unwrap().to_str().unwrap().to_owned();
    let (status, started) = post(
        &rig.http,
        &rig.url("/replays"),
        &format!(r#"{{"mission":"{name}","rate":1.0,"loop":true}}"#),
    )
    .await;
    assert_eq!(status, StatusCode::CREATED, "{started}");
    // Its thread starts as the answer comes; every replay thread of this process (other
    // tests' too) runs at nice 19.
    let deadline = Instant::now() + WAIT;
    let threads = loop {
        let threads = replay_threads_nice();
        if !threads.is_empty() && threads.iter().all(|(_, nice)| *nice == 19) {
            break threads;
        }
        assert!(Instant::now() < deadline, "replay threads: {threads:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    eprintln!("{threads:?}");
    let id = started["id"].as_u64().unwrap();
    let (status, _) = post(&rig.http, &rig.url(&format!("/replays/{id}/stop")), "").await;
    assert_eq!(status, StatusCode::OK);
}
