//! The mission archive: what was published is what the MCAP file holds, crashes lose at
//! most about a second, and standard readers open the files: the mcap crate, and
//! Foxglove's Python reader, another implementation, that checks CRCs and schemas too.

use proto::{keys, State};
use reqwest::StatusCode;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vibrobot_tests::free_port;
use vibrobot_tests::station::{self as rig, get, post, Rig, WAIT};

/// What Foxglove's Python MCAP reader (`tests/tools/check_mcap.py`) makes of `path`:
/// messages per topic in order and in the summary's statistics, each topic's schema name.
/// Fails the test on any CRC, decoding or schema error it reports.
fn read_mcap_in_python(path: &Path) -> serde_json::Value {
    let output = Command::new(vibrobot_tests::python::readers_python())
        .arg(vibrobot_tests::tool("check_mcap.py"))
        .arg(path)
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "the Python MCAP reader failed on {}:\n{printed}\n{}",
        path.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_str(&printed).unwrap()
}

/// Messages per topic, in file order: (log_time, publish_time, JSON).
fn read_mcap(path: &Path) -> BTreeMap<String, Vec<(u64, u64, serde_json::Value)>> {
    let buf = std::fs::read(path).unwrap();
    let mut topics: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&buf).unwrap() {
        let message = message.unwrap();
        assert_eq!(message.channel.message_encoding, "json");
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let json: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        topics
            .entry(message.channel.topic.clone())
            .or_default()
            .push((message.log_time, message.publish_time, json));
    }
    topics
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_archive_holds_exactly_what_was_published() {
    let folder = rig::scratch_dir("gs-archive-match");
    let dir = folder.path().to_path_buf();
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-arch", 1, move |o| o.archive_dir = Some(archive_dir)).await;
    // Watch r1's states the way any Zenoh subscriber would.
    let states = rig
        .hub
        .declare_subscriber(keys::robot_state(&rig.ns, "r1"))
        .await
        .unwrap();
    let (status, ack) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":0.7}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{ack}");
    let mut seen: BTreeMap<u64, State> = BTreeMap::new();
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(3) {
        let sample = tokio::time::timeout(WAIT, states.recv_async())
            .await
            .unwrap()
            .unwrap();
        let state: State = proto::decode(&sample.payload().to_bytes()).unwrap();
        seen.insert(state.seq, state);
    }
    // The mission being recorded is `current`, as its stop and its markers say (until
    // 2026-12-25 GET /missions/current was "no mission \"current\"").
    let (status, current) = get(&rig.http, &rig.url("/missions/current")).await;
    assert_eq!(status, StatusCode::OK, "{current}");
    assert_eq!(current["recording"], true, "{current}");
    let (status, stopped) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    assert_eq!(status, StatusCode::OK, "{stopped}");
    assert_eq!(stopped["recording"], false);
    let name = stopped["name"].as_str().unwrap().to_owned();
    assert_eq!(current["name"], name.as_str());
    let (status, none) = get(&rig.http, &rig.url("/missions/current")).await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{none}");
    assert_eq!(none["error"]["code"], "no_current_mission", "{none}");
    assert!(stopped["robots"].as_array().unwrap().contains(&"r1".into()));
    assert_eq!(stopped["lost_messages"], 0);

    let topics = read_mcap(&dir.join(&name));
    // Foxglove's Python reader finds the same messages, in order and in the summary,
    // each fitting its channel's schema.
    let python = read_mcap_in_python(&dir.join(&name));
    for (topic, messages) in &topics {
        assert_eq!(python["topics"][topic], messages.len(), "{topic}: {python}");
        assert_eq!(
            python["statistics"][topic],
            messages.len(),
            "{topic}: {python}"
        );
    }
    assert_eq!(python["schemas"]["/robots/r1/state"], "vibrobot.State");
    assert_eq!(python["schemas"]["/robots/r1/events"], "foxglove.Log");
    let recorded = &topics["/robots/r1/state"];
    // Order: log times never go back, sequence numbers increase by one.
    assert!(recorded.windows(2).all(|w| w[1].0 >= w[0].0));
    let seqs: Vec<u64> = recorded
        .iter()
        .map(|(_, _, j)| j["seq"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "gaps in {seqs:?}"
    );
    // Content: every state the subscriber saw while the file was open is in it, equal.
    let (first, last) = (seqs[0], *seqs.last().unwrap());
    let mut compared = 0;
    for (_, publish_time, json) in recorded {
        let state: State = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(*publish_time, state.t_ns);
        if let Some(observed) = seen.get(&state.seq) {
            assert_eq!(&state, observed);
            compared += 1;
        }
    }
    let observed_in_span = seen.keys().filter(|s| (first..=last).contains(s)).count();
    assert_eq!(compared, observed_in_span);
    assert!(compared >= 120, "only {compared} states compared");

    // Events as foxglove.Log, and the command with its sender and ack.
    let events = &topics["/robots/r1/events"];
    assert!(events
        .iter()
        .any(|(_, _, log)| log["message"].as_str().unwrap().contains("identifying")));
    // Each stamped with the robot's time, as the live feed stamps it (it was the
    // station's receipt in the archive and the robot's time live).
    for (_, publish_time, log) in events {
        let stamp = ground_station::archive::schema::log_stamp_ns(log);
        assert_eq!(stamp, Some(*publish_time), "{log}");
        assert!(log["level"].is_u64(), "{log}");
    }
    let commands = &topics["/robots/r1/commands"];
    assert_eq!(commands.len(), 1);
    let command = &commands[0].2;
    assert_eq!(
        (command["kind"].as_str(), command["result"].as_str()),
        (Some("drive"), Some("accepted"))
    );
    assert_eq!(command["station_id"], "gs-a");
    assert_eq!(command["speed"], 0.7);
    assert!(command["client"].as_str().unwrap().starts_with("127.0.0.1"));

    // The REST view of the archive.
    let (_, list) = get(&rig.http, &rig.url("/missions")).await;
    assert!(list
        .as_array()
        .unwrap()
        .iter()
        .any(|m| m["name"] == name.as_str()));
    let (status, summary) = get(&rig.http, &rig.url(&format!("/missions/{name}"))).await;
    assert_eq!(status, StatusCode::OK);
    assert!(summary["started"].as_str().unwrap().ends_with('Z'));
    assert!(summary["messages"].as_u64().unwrap() >= recorded.len() as u64);
    let download = rig
        .http
        .get(rig.url(&format!("/missions/{name}/mcap")))
        .bearer_auth(rig::TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(download.status(), StatusCode::OK);
    assert_eq!(download.headers()["accept-ranges"], "bytes");
    let whole = std::fs::read(dir.join(&name)).unwrap();
    assert_eq!(download.bytes().await.unwrap(), whole);
    // A download cut off resumes where it stopped (`curl -C -`): one byte range, 206 with
    // its `Content-Range`; one past the end is 416. Until 2026-12-25 each request got the
    // whole file again.
    let len = whole.len();
    let ranged = |range: String| {
        rig.http
            .get(rig.url(&format!("/missions/{name}/mcap")))
            .bearer_auth(rig::TOKEN)
            .header("Range", range)
            .send()
    };
    for (range, part) in [
        ("bytes=10-19".to_owned(), 10..20),
        (format!("bytes={}-", len / 2), len / 2..len),
        ("bytes=-7".to_owned(), len - 7..len),
        (format!("bytes=5-{}", len * 2), 5..len),
    ] {
        let answer = ranged(range.clone()).await.unwrap();
        assert_eq!(answer.status(), StatusCode::PARTIAL_CONTENT, "{range}");
        let content_range = answer.headers()["content-range"]
            .to_str()
            .unwrap()
            .to_owned();
        let expected = format!("bytes {}-{}/{len}", part.start, part.end - 1);
        assert_eq!(content_range, expected, "{range}");
        assert_eq!(answer.bytes().await.unwrap(), whole[part], "{range}");
    }
    let past = ranged(format!("bytes={len}-")).await.unwrap();
    assert_eq!(past.status(), StatusCode::RANGE_NOT_SATISFIABLE);
    assert_eq!(past.headers()["content-range"], format!("bytes */{len}"));
    let error: serde_json::Value = past.json().await.unwrap();
    assert_eq!(error["error"]["code"], "range_not_satisfiable", "{error}");
    // Several ranges at once are answered with the whole file, as HTTP allows.
    let several = ranged("bytes=0-1,5-6".to_owned()).await.unwrap();
    assert_eq!(several.status(), StatusCode::OK);
    assert_eq!(several.bytes().await.unwrap(), whole);
    let (status, _) = get(&rig.http, &rig.url("/missions/nope.mcap")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (status, _) = get(&rig.http, &rig.url("/missions/..%2F..%2Fetc%2Fpasswd")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (status, started) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED);
    assert_eq!(started["recording"], true);
}

fn start_demo(dir: &Path, port: u16) -> std::process::Child {
    vibrobot_tests::station::demo_command(1, port, dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

async fn drive_demo(port: u16, dir: &Path) {
    let http = reqwest::Client::new();
    let deadline = Instant::now() + WAIT;
    loop {
        if let Ok(token) = std::fs::read_to_string(dir.join(".token")) {
            let response = http
                .post(format!("http://127.0.0.1:{port}/api/v1/robots/r1/command"))
                .bearer_auth(token.trim())
                .body(r#"{"direction":"forward","speed":0.5}"#)
                .send()
                .await;
            if response.is_ok_and(|r| r.status() == StatusCode::OK) {
                return;
            }
        }
        assert!(Instant::now() < deadline, "demo never accepted a command");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn mission_file(dir: &Path) -> PathBuf {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_leaves_a_fully_indexed_file() {
    let folder = rig::scratch_dir("gs-archive-term");
    let dir = folder.path().to_path_buf();
    let port = free_port();
    let mut station = start_demo(&dir, port);
    drive_demo(port, &dir).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert!(Command::new("kill")
        .args(["-TERM", &station.id().to_string()])
        .status()
        .unwrap()
        .success());
    assert!(station.wait().unwrap().success());
    let file = mission_file(&dir);
    let buf = std::fs::read(&file).unwrap();
    assert_eq!(
        &buf[buf.len() - 8..],
        ground_station::archive::recover::MAGIC
    );
    let summary = mcap::Summary::read(&buf)
        .unwrap()
        .expect("an indexed file has a summary");
    let stats = summary.stats.unwrap();
    assert!(stats.message_count > 50);
    assert!(!summary.chunk_indexes.is_empty());
    // Foxglove's Python reader agrees: CRCs, summary and schemas.
    let python = read_mcap_in_python(&file);
    let counted: u64 = python["statistics"]
        .as_object()
        .unwrap_or_else(|| panic!("no summary statistics: {python}"))
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(counted, stats.message_count, "{python}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_loses_at_most_0_2_s_and_recover_makes_it_whole() {
    let folder = rig::scratch_dir("gs-archive-kill");
    let dir = folder.path().to_path_buf();
    let port = free_port();
    let mut station = start_demo(&dir, port);
    drive_demo(port, &dir).await;
    tokio::time::sleep(Duration::from_secs(3)).await;
    let killed_at = ground_station::archive::unix_ns();
    assert!(Command::new("kill")
        .args(["-KILL", &station.id().to_string()])
        .status()
        .unwrap()
        .success());
    let _ = station.wait();
    let file = mission_file(&dir);
    assert!(
        !ground_station::archive::recover::is_complete(&file).unwrap(),
        "a killed station cannot finish its file"
    );
    // Its report covers what the file holds, and says the file is not whole.
    let report = Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("report")
        .arg(&file)
        .arg("--json")
        .output()
        .unwrap();
    let warning = String::from_utf8_lossy(&report.stderr);
    assert!(report.status.success(), "{warning}");
    assert!(
        warning.contains("cannot be read to its end") && warning.contains("ground-station recover"),
        "{warning}"
    );
    let summary: serde_json::Value = serde_json::from_slice(&report.stdout).unwrap();
    assert_eq!(summary["complete"], false, "{summary}");
    assert!(
        summary["robots"][0]["states"].as_u64().unwrap() > 100,
        "{summary}"
    );
    // And it replays what it holds, with the same warning.
    let replay = tokio::process::Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("replay")
        .arg(&file)
        .args(["--rate", "1000", "--namespace", "t-killed"])
        .args(["--no-multicast-scouting", "--listen", "tcp/127.0.0.1:0"])
        .output();
    let replay = tokio::time::timeout(Duration::from_secs(30), replay)
        .await
        .expect("the replay of a cut file ends")
        .unwrap();
    let said = String::from_utf8_lossy(&replay.stderr);
    assert!(replay.status.success(), "{said}");
    assert!(said.contains("cannot be read to its end"), "{said}");

    let out = dir.join("repaired.mcap");
    let status = Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("recover")
        .arg(&file)
        .arg("-o")
        .arg(&out)
        .status()
        .unwrap();
    assert!(matches!(status.code(), Some(0) | Some(3)), "{status:?}");
    let topics = read_mcap(&out);
    let states = &topics["/robots/r1/state"];
    let last_log_time = states.last().unwrap().0;
    let lost_s = (killed_at.saturating_sub(last_log_time)) as f64 * 1e-9;
    eprintln!(
        "SIGKILL: {} states recovered, the last {lost_s:.2} s before the kill lost",
        states.len()
    );
    // killed_at is taken before the kill, so this can only understate the loss.
    assert!(lost_s <= 0.2, "lost {lost_s:.2} s");
    assert!(states.len() > 100);

    // Restarting the station on the same directory repairs the file in place.
    let port = free_port();
    let mut again = start_demo(&dir, port);
    drive_demo(port, &dir).await;
    assert!(ground_station::archive::recover::is_complete(&file).unwrap());
    assert!(file.with_extension("mcap.truncated").exists());
    let _ = Command::new("kill")
        .args(["-TERM", &again.id().to_string()])
        .status();
    let _ = again.wait();
}

#[test]
fn recover_reports_nothing_recoverable_with_exit_code_1() {
    let folder = rig::scratch_dir("gs-archive-garbage");
    let dir = folder.path().to_path_buf();
    std::fs::create_dir_all(&dir).unwrap();
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let out = Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("recover")
        .arg(&junk)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
}

/// A wrong command line is exit 2, as everywhere, and leaves no output: a mission that
/// is not there, a directory for one, an output in a directory that does not exist or
/// that is one. Until 2026-12-25 these were exit 1, `recover`'s "nothing recoverable",
/// which a script could not tell from a mission with nothing in it.
#[test]
fn recover_given_no_mission_or_an_output_it_cannot_write_is_exit_2() {
    let (folder, cut) = a_cut_mission_in("gs-archive-recover-usage", &["r1"]);
    let dir = folder.path().to_path_buf();
    let recover = |input: &Path, output: &Path| {
        Command::new(vibrobot_tests::bins::path("ground-station"))
            .arg("recover")
            .arg(input)
            .arg("-o")
            .arg(output)
            .output()
            .unwrap()
    };
    let out_file = dir.join("out.mcap");
    for (input, output, needle) in [
        (dir.join("nosuch.mcap"), out_file.clone(), "No such file"),
        (dir.clone(), out_file.clone(), "is not a regular file"),
        (
            cut.clone(),
            dir.join("nowhere").join("out.mcap"),
            "no directory",
        ),
        (cut.clone(), dir.clone(), "is a directory"),
    ] {
        let out = recover(&input, &output);
        let said = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{} -o {}: {said}",
            input.display(),
            output.display()
        );
        assert!(said.contains(needle), "{said}");
        assert!(!out_file.exists(), "{said}");
    }
}

/// A scratch folder named after `name` holding `cut.mcap`: a mission of 400 states of
/// each of `robots` cut short (its first half), as a crash leaves one.
fn a_cut_mission_in(name: &str, robots: &[&str]) -> (tempfile::TempDir, PathBuf) {
    let folder = rig::scratch_dir(name);
    std::fs::create_dir_all(folder.path()).unwrap();
    let path = folder.path().join("cut.mcap");
    a_cut_mission_of(&path, robots);
    (folder, path)
}

/// A mission of 400 states of each of `robots`, cut short (its first half).
fn a_cut_mission_of(path: &Path, robots: &[&str]) {
    let mut whole = Vec::new();
    {
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(4096))
            .create(std::io::Cursor::new(&mut whole))
            .unwrap();
        let schema = writer
            .add_schema("vibrobot.State", "jsonschema", b"{}")
            .unwrap();
        let channels: Vec<u16> = robots
            .iter()
            .map(|robot| {
                let topic = format!("/robots/{robot}/state");
                writer
                    .add_channel(schema, &topic, "json", &Default::default())
                    .unwrap()
            })
            .collect();
        for i in 0..400_u32 {
            let time = u64::from(i) * 20_000_000;
            for &channel_id in &channels {
                let header = mcap::records::MessageHeader {
                    channel_id,
                    sequence: i,
                    log_time: time,
                    publish_time: time,
                };
                let state = State {
                    seq: u64::from(i),
                    ..State::default()
                };
                writer
                    .write_to_known_channel(&header, &serde_json::to_vec(&state).unwrap())
                    .unwrap();
            }
        }
        writer.finish().unwrap();
    }
    std::fs::write(path, &whole[..whole.len() / 2]).unwrap();
}

/// `recover FILE -o FILE` (or a link to it) made its output over its input: a cut
/// mission of 2 MB became 180 bytes and "nothing recoverable". It is refused
/// (exit 2) and the input is left as it was; another output still works.
#[test]
fn recover_refuses_to_write_over_the_mission_it_reads() {
    let (folder, cut) = a_cut_mission_in("gs-archive-recover-onto-itself", &["r1"]);
    let dir = folder.path().to_path_buf();
    let before = std::fs::read(&cut).unwrap();
    std::os::unix::fs::symlink(&cut, dir.join("link.mcap")).unwrap();
    std::fs::hard_link(&cut, dir.join("hard.mcap")).unwrap();
    let recover = |output: &Path| {
        Command::new(vibrobot_tests::bins::path("ground-station"))
            .arg("recover")
            .arg(&cut)
            .arg("-o")
            .arg(output)
            .output()
            .unwrap()
    };
    for output in [
        cut.clone(),
        dir.join(".").join("cut.mcap"),
        dir.join("link.mcap"),
        dir.join("hard.mcap"),
    ] {
        let out = recover(&output);
        let said = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {said}", output.display());
        assert!(said.contains("is the mission it reads"), "{said}");
        assert_eq!(std::fs::read(&cut).unwrap(), before, "{}", output.display());
    }
    let whole = dir.join("whole.mcap");
    let out = recover(&whole);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let states = read_mcap(&whole)["/robots/r1/state"].len();
    assert!((100..400).contains(&states), "{states} states recovered");
}

/// `report --plot` to a name it cannot draw to is refused before the mission is read
/// (exit 2, one line): the mission itself named as the plot, a missing directory. They
/// were found after, as the drawing library's words with exit 1.
#[test]
fn report_refuses_a_plot_it_cannot_write_and_leaves_the_mission() {
    let (folder, mission) = a_cut_mission_in("gs-archive-report-plot", &["r1"]);
    let dir = folder.path().to_path_buf();
    let before = std::fs::read(&mission).unwrap();
    for (plot, needle) in [
        (mission.clone(), "a plot is a PNG image"),
        (dir.join("nowhere").join("speed.png"), "no directory"),
    ] {
        let out = Command::new(vibrobot_tests::bins::path("ground-station"))
            .arg("report")
            .arg(&mission)
            .arg("--plot")
            .arg(&plot)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {said}", plot.display());
        assert_eq!(said.trim_end().lines().count(), 1, "{said}");
        assert!(said.contains(needle), "{said}");
        assert!(out.stdout.is_empty());
    }
    assert_eq!(std::fs::read(&mission).unwrap(), before);
}

/// `report --robot ID` reports that robot alone, as `replay --robot` plays it alone;
/// a robot the mission does not hold is said so (exit 2). Without `--plot` the flag was
/// ignored: every robot reported, `--robot nosuch` as well.
#[test]
fn report_of_one_robot_reports_it_alone_and_refuses_one_not_there() {
    let (_folder, mission) = a_cut_mission_in("gs-archive-report-robot", &["r1", "r2"]);
    let robot = |id: &str| {
        Command::new(vibrobot_tests::bins::path("ground-station"))
            .arg("report")
            .arg(&mission)
            .args(["--json", "--robot", id])
            .output()
            .unwrap()
    };
    let out = robot("r1");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ids: Vec<&str> = summary["robots"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["robot_id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["r1"], "{summary}");
    let out = robot("r9");
    let said = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{said}");
    assert!(
        said.contains("holds no states or events of robot r9"),
        "{said}"
    );
    assert!(out.stdout.is_empty());
}

/// `ground-station report FILE --json` plus `more`, as one JSON object.
fn report_json(file: &Path, more: &[&std::ffi::OsStr]) -> serde_json::Value {
    let out = Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("report")
        .arg(file)
        .arg("--json")
        .args(more)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_report_matches_the_recorded_data() {
    let folder = rig::scratch_dir("gs-archive-report");
    let dir = folder.path().to_path_buf();
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-report", 1, move |o| o.archive_dir = Some(archive_dir)).await;
    // Another station commands and then dies: the recording station sees the failsafe.
    let other = rig::TestStation::start(&rig.hub_endpoint, &rig.ns, "gs-b", |_| {}).await;
    other.wait_online("r1").await;
    let (status, _) = post(
        &rig.http,
        &format!("{}/robots/r1/command", other.base),
        r#"{"direction":"forward","speed":0.8}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    tokio::time::sleep(Duration::from_secs(4)).await;
    other.kill().await;
    let deadline = Instant::now() + WAIT;
    while rig
        .station
        .handle
        .fleet
        .get("r1")
        .and_then(|r| r.state)
        .is_none_or(|s| s.mode != proto::Mode::Failsafe)
    {
        assert!(Instant::now() < deadline, "no failsafe");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, stopped) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    let file = dir.join(stopped["name"].as_str().unwrap());

    let png = dir.join("mission.png");
    let report = report_json(&file, &[std::ffi::OsStr::new("--plot"), png.as_os_str()]);
    assert_eq!(report["complete"], true, "a stopped mission is whole");
    let r = &report["robots"][0];
    assert_eq!(r["robot_id"], "r1");

    // The same figures, straight from the file.
    let topics = read_mcap(&file);
    let states: Vec<State> = topics["/robots/r1/state"]
        .iter()
        .map(|(_, _, j)| serde_json::from_value(j.clone()).unwrap())
        .collect();
    let (first, last) = (&states[0], states.last().unwrap());
    let close = |key: &str, expected: f64| {
        let got = r[key].as_f64().unwrap();
        assert!(
            (got - expected).abs() <= 1e-9 * expected.abs().max(1.0),
            "{key}: {got} vs {expected}"
        );
    };
    assert_eq!(r["states"].as_u64().unwrap(), states.len() as u64);
    close("distance_m", last.odometry_m - first.odometry_m);
    close("duration_s", (last.t_ns - first.t_ns) as f64 * 1e-9);
    close(
        "max_speed_m_s",
        states
            .iter()
            .map(|s| s.chassis_velocity_m_s.abs())
            .fold(0.0, f64::max),
    );
    close(
        "peak_transmitted_force_n",
        states
            .iter()
            .map(|s| s.transmitted_force_n)
            .fold(0.0, f64::max),
    );
    assert!(r["distance_m"].as_f64().unwrap() > 0.3);
    assert!(r["mean_drive_freq_hz"].as_f64().unwrap() > 10.0);
    assert!(
        r["mean_natural_freq_hz"].as_f64().unwrap()
            > r["mean_drive_freq_hz"].as_f64().unwrap() * 0.9
    );
    assert_eq!(r["failsafe_events"], 1, "{r}");
    assert_eq!(r["fault_events"], 0);
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
}

/// Markers and mission starts are an operator's actions: a script posting them in a
/// loop is held, for the station, to 10 markers a second (50 at once) and 1 mission
/// start a second (10 at once), 429 `rate_limited` past that, so that it can neither fill
/// the archive writer's queue, where states are dropped first, nor the archive with
/// files (200 in 4 s by curl). Until 2026-12-25 every one was taken, as fast as it came.
/// Posts each of `bodies` to `url` in turn: how many were created (201) and how many
/// refused as `rate_limited` (429); any other answer fails.
async fn created_and_rate_limited(
    rig: &Rig,
    url: &str,
    bodies: impl Iterator<Item = String>,
) -> (u32, u32) {
    let (mut taken, mut refused) = (0_u32, 0_u32);
    for body in bodies {
        let (status, answer) = post(&rig.http, url, &body).await;
        match status {
            StatusCode::CREATED => taken += 1,
            StatusCode::TOO_MANY_REQUESTS => {
                assert_eq!(answer["error"]["code"], "rate_limited", "{answer}");
                refused += 1;
            }
            other => panic!("{other}: {answer}"),
        }
    }
    (taken, refused)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn markers_and_mission_starts_in_a_loop_are_held_to_their_rates() {
    let folder = rig::scratch_dir("gs-archive-marker-flood");
    let archive_dir = folder.path().to_path_buf();
    let rig = Rig::start_with("t-marker-flood", 1, move |o| {
        o.archive_dir = Some(archive_dir);
    })
    .await;
    let url = rig.url("/missions/current/markers");
    let started = Instant::now();
    let marks = (0..300).map(|i| serde_json::json!({ "label": format!("mark {i}") }).to_string());
    let (taken, refused) = created_and_rate_limited(&rig, &url, marks).await;
    let most = 50.0 + 10.0 * started.elapsed().as_secs_f64() + 1.0;
    assert!(refused > 0, "all {taken} taken");
    assert!(f64::from(taken) <= most, "{taken} taken, at most {most:.0}");
    let started = Instant::now();
    let starts = std::iter::repeat_n(String::new(), 40);
    let (taken, refused) = created_and_rate_limited(&rig, &rig.url("/missions"), starts).await;
    let most = 10.0 + started.elapsed().as_secs_f64() + 1.0;
    assert!(refused > 0, "all {taken} missions started");
    assert!(
        f64::from(taken) <= most,
        "{taken} started, at most {most:.0}"
    );
    // A command on the same connection is not held up by the markers' limit.
    let (status, ack) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":0.3}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{ack}");
}

/// `POST /missions {"label":"gravel-3"}` names the mission, as `ros2 bag record -o` a
/// bag: its file is `mission-…-gravel-3.mcap` and listings say `"label"`. A label that
/// would not make a plain file name is refused and starts nothing. Until 2026-12-25 a
/// mission could only be named by its start time.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_mission_started_with_a_label_carries_it() {
    let folder = rig::scratch_dir("gs-archive-label");
    let dir = folder.path().to_path_buf();
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-mission-label", 1, move |o| {
        o.archive_dir = Some(archive_dir);
        o.mission_label = Some(ground_station::archive::MissionLabel::parse("from-start").unwrap());
    })
    .await;
    let files = || {
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.unwrap().file_name().into_string().ok())
            .filter(|n| n.ends_with(".mcap"))
            .collect();
        names.sort();
        names
    };
    let before = files();
    // `--mission-label`: the mission recorded from start.
    assert!(
        before.len() == 1 && before[0].ends_with("-from-start.mcap"),
        "{before:?}"
    );
    for (body, status, code, says) in [
        (
            r#"{"label":"gravel run"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "value_out_of_range",
            "got ' '",
        ),
        (
            r#"{"label":"../up"}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "value_out_of_range",
            "got '.'",
        ),
        (
            r#"{"label":""}"#,
            StatusCode::UNPROCESSABLE_ENTITY,
            "value_out_of_range",
            "1 to 64",
        ),
        (
            r#"{"name":"gravel"}"#,
            StatusCode::BAD_REQUEST,
            "malformed_body",
            "expected `label`",
        ),
        (
            r#"{"label":7}"#,
            StatusCode::BAD_REQUEST,
            "malformed_body",
            "a string",
        ),
        (
            "gravel",
            StatusCode::BAD_REQUEST,
            "malformed_body",
            "{\"label\": text}",
        ),
    ] {
        let (got, answer) = post(&rig.http, &rig.url("/missions"), body).await;
        assert_eq!(got, status, "{body}: {answer}");
        assert_eq!(answer["error"]["code"], code, "{body}: {answer}");
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.contains(says), "{body}: {message}");
    }
    assert_eq!(files(), before, "a refused start started a mission");

    let (status, started) = post(&rig.http, &rig.url("/missions"), r#"{"label":"gravel-3"}"#).await;
    assert_eq!(status, StatusCode::CREATED, "{started}");
    assert_eq!(started["label"], "gravel-3", "{started}");
    let name = started["name"].as_str().unwrap().to_owned();
    assert!(
        name.starts_with("mission-") && name.ends_with("-gravel-3.mcap"),
        "{name}"
    );
    assert!(files().contains(&name), "{name} not in {:?}", files());
    let (status, current) = get(&rig.http, &rig.url("/missions/current")).await;
    assert_eq!(status, StatusCode::OK, "{current}");
    assert_eq!(
        (current["name"].as_str(), current["label"].as_str()),
        (Some(&*name), Some("gravel-3"))
    );

    // The next mission, started without one, has none; the labelled one keeps its own.
    tokio::time::sleep(Duration::from_millis(1100)).await;
    for body in ["{}", "null", r#"{"label":null}"#, ""] {
        let (status, next) = post(&rig.http, &rig.url("/missions"), body).await;
        assert_eq!(status, StatusCode::CREATED, "{body}: {next}");
        assert!(next["label"].is_null(), "{body}: {next}");
    }
    let (status, list) = get(&rig.http, &rig.url("/missions")).await;
    assert_eq!(status, StatusCode::OK, "{list}");
    let labelled: Vec<&serde_json::Value> = list
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| !m["label"].is_null())
        .collect();
    let labels: Vec<(&str, &str)> = labelled
        .iter()
        .map(|m| (m["name"].as_str().unwrap(), m["label"].as_str().unwrap()))
        .collect();
    assert_eq!(
        labels,
        [(&*name, "gravel-3"), (&*before[0], "from-start")],
        "newest first: {list}"
    );
    let (status, summary) = get(&rig.http, &rig.url(&format!("/missions/{name}"))).await;
    assert_eq!(status, StatusCode::OK, "{summary}");
    assert_eq!(summary["label"], "gravel-3", "{summary}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn markers_go_into_the_mission_file_and_the_report_lists_them() {
    let folder = rig::scratch_dir("gs-archive-markers");
    let dir = folder.path().to_path_buf();
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-markers", 1, move |o| {
        o.archive_dir = Some(archive_dir);
        o.viewer_token = Some("viewer-token-0123456789abcdef".to_owned());
    })
    .await;
    let url = rig.url("/missions/current/markers");
    let mut written = Vec::new();
    for label in ["start of the gravel", "end of the gravel — ok"] {
        let body = serde_json::json!({ "label": label }).to_string();
        let (status, marker) = post(&rig.http, &url, &body).await;
        assert_eq!(status, StatusCode::CREATED, "{marker}");
        assert_eq!(marker["label"], label);
        written.push(marker);
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Bad input is refused and writes nothing.
    for (body, expected) in [
        ("{}", StatusCode::BAD_REQUEST),
        (r#"{"label":"x","extra":1}"#, StatusCode::BAD_REQUEST),
        (r#"{"label":"  "}"#, StatusCode::UNPROCESSABLE_ENTITY),
        (r#"{"label":"a\nb"}"#, StatusCode::UNPROCESSABLE_ENTITY),
    ] {
        let (status, error) = post(&rig.http, &url, body).await;
        assert_eq!(status, expected, "{body}: {error}");
    }
    // Over the 4 KiB every body may have, the code the API document gives, as for a
    // command (it was `payload_too_large`, in the HTTP library's words).
    let huge = serde_json::json!({ "label": "x".repeat(5000) }).to_string();
    for route in [
        "/missions/current/markers",
        "/replays",
        "/robots/r1/command",
    ] {
        let (status, error) = post(&rig.http, &rig.url(route), &huge).await;
        assert_eq!(status, StatusCode::PAYLOAD_TOO_LARGE, "{route}: {error}");
        assert_eq!(error["error"]["code"], "body_too_large", "{route}: {error}");
        assert_eq!(
            error["error"]["message"], "the request body is over 4 KiB",
            "{route}: {error}"
        );
    }
    let long = serde_json::json!({ "label": "x".repeat(257) }).to_string();
    let (status, error) = post(&rig.http, &url, &long).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{error}");
    assert!(error["error"]["message"]
        .as_str()
        .unwrap()
        .starts_with("label:"));
    let (status, _) = rig::post_as(
        &rig.http,
        &url,
        "viewer-token-0123456789abcdef",
        r#"{"label":"x"}"#,
    )
    .await;
    assert_eq!(status, StatusCode::FORBIDDEN);

    let (_, stopped) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    let name = stopped["name"].as_str().unwrap();
    assert_eq!(written[0]["mission"], name);
    assert_eq!(
        stopped["robots"],
        serde_json::json!(["r1"]),
        "a marker is no robot"
    );
    // No mission now: nowhere to mark.
    let (status, _) = post(&rig.http, &url, r#"{"label":"late"}"#).await;
    assert_eq!(status, StatusCode::NOT_FOUND);

    // In the file: a /markers channel of foxglove.Log, as standard readers see it.
    let file = dir.join(name);
    let topics = read_mcap(&file);
    let markers = &topics["/markers"];
    assert_eq!(markers.len(), 2);
    for ((log_time, _, log), marker) in markers.iter().zip(&written) {
        assert_eq!(log["message"], marker["label"]);
        assert_eq!(log["level"], 2);
        assert_eq!(*log_time, marker["time_ns"].as_u64().unwrap());
    }
    // And the report lists them with their times.
    let report = report_json(&file, &[]);
    let listed = report["markers"].as_array().unwrap();
    assert_eq!(listed.len(), 2, "{report}");
    for (listed, marker) in listed.iter().zip(&written) {
        assert_eq!(listed["label"], marker["label"]);
        assert_eq!(listed["time"], marker["time"]);
        assert_eq!(listed["time_ns"], marker["time_ns"]);
    }
    let gap = listed[1]["mission_time_s"].as_f64().unwrap()
        - listed[0]["mission_time_s"].as_f64().unwrap();
    assert!(gap >= 0.2, "{gap}");
    assert_eq!(
        report["robots"].as_array().unwrap().len(),
        1,
        "markers are no robot"
    );
    let text = Command::new(vibrobot_tests::bins::path("ground-station"))
        .arg("report")
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("markers:") && text.contains("end of the gravel — ok"),
        "{text}"
    );
    // The robot was never commanded: said so, not as frequencies of 0 Hz.
    assert!(
        text.contains("\n  not driven\n") && text.contains("\n  commands 0, failsafe events 0"),
        "{text}"
    );
}

/// `report MISSION | true`: a reader gone ends the report quietly, with the run's exit
/// code (it panicked, exit 101).
#[test]
fn a_report_whose_reader_has_gone_ends_quietly() {
    let (_folder, mission) = a_cut_mission_in("gs-archive-report-unread", &["r1", "r2"]);
    let program = vibrobot_tests::bins::path("ground-station");
    for json in [false, true] {
        let mut args = vec!["report", mission.to_str().unwrap()];
        if json {
            args.push("--json");
        }
        let (status, stderr) =
            cli_support::audit::run_with_its_reader_gone(&program, &args).unwrap();
        assert_eq!(status.code(), Some(0), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// Each mission file says which robots made it, as PX4's logs open with the vehicle's
/// parameters: what each robot online said about itself (`/robots/{id}/info`,
/// `vibrobot.RobotInfo`), when it came and again at the start of each file while it
/// stays; one gone is not in the files after. Standard readers take it, and `report`
/// shows it. Until 2026-12-25 a mission did not say what robot made it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn each_mission_file_says_which_robots_made_it() {
    let folder = rig::scratch_dir("gs-archive-info");
    let dir = folder.path().to_path_buf();
    let archive_dir = dir.clone();
    let rig = Rig::start_with("t-archive-info", 1, move |o| {
        o.archive_dir = Some(archive_dir);
    })
    .await;
    // A robot played here that answers with a heavier frame, and then goes.
    let (visitor, _states) = rig.played_robot("visitor").await;
    let (status, r1_info) = get(&rig.http, &rig.url("/robots/r1/info")).await;
    assert_eq!(status, StatusCode::OK, "{r1_info}");
    let mut heavier: proto::RobotInfo = serde_json::from_value(r1_info.clone()).unwrap();
    heavier.robot.oscillating_mass_kg = 1.6;
    let _answering = rig
        .answering_info("visitor", proto::encode(&heavier).unwrap())
        .await;
    // The station asked the visitor when it came, before it answered: it comes again.
    drop(visitor);
    let (visitor, _states) = rig.played_robot("visitor").await;
    let in_file = |name: &str, robot: &str| {
        read_mcap(&dir.join(name))
            .remove(&format!("/robots/{robot}/info"))
            .unwrap_or_default()
    };
    // The visitor publishes nothing else: once the mission counts it, its info is in.
    let deadline = Instant::now() + WAIT;
    let first = loop {
        let (status, current) = get(&rig.http, &rig.url("/missions/current")).await;
        assert_eq!(status, StatusCode::OK, "{current}");
        if current["robots"]
            .as_array()
            .unwrap()
            .contains(&"visitor".into())
        {
            break current["name"].as_str().unwrap().to_owned();
        }
        assert!(
            Instant::now() < deadline,
            "the visitor's info never came: {current}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    // A split: the new file starts with both robots' info.
    let (status, second) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED, "{second}");
    let second = second["name"].as_str().unwrap().to_owned();
    drop(visitor);
    wait_until_offline(&rig, "visitor").await;
    tokio::time::sleep(Duration::from_millis(1100)).await;
    let (status, third) = post(&rig.http, &rig.url("/missions"), "").await;
    assert_eq!(status, StatusCode::CREATED, "{third}");
    let third = third["name"].as_str().unwrap().to_owned();
    let (status, _) = post(&rig.http, &rig.url("/missions/current/stop"), "").await;
    assert_eq!(status, StatusCode::OK);
    for name in [&first, &second, &third] {
        let r1 = in_file(name, "r1");
        assert!(!r1.is_empty(), "{name} does not say r1 made it");
        assert_eq!(r1[0].2, r1_info, "{name}");
        let checked = read_mcap_in_python(&dir.join(name));
        assert_eq!(
            checked["schemas"]["/robots/r1/info"], "vibrobot.RobotInfo",
            "{checked}"
        );
    }
    for name in [&first, &second] {
        let visitor = in_file(name, "visitor");
        assert_eq!(
            visitor.last().unwrap().2["robot"]["oscillating_mass_kg"],
            1.6,
            "{name}"
        );
    }
    assert!(
        in_file(&third, "visitor").is_empty(),
        "{third} says the gone visitor made it"
    );
    let report = report_json(&dir.join(&second), &[]);
    let robots = report["robots"].as_array().unwrap();
    let reported = |id: &str| robots.iter().find(|r| r["robot_id"] == id).unwrap()["info"].clone();
    assert_eq!(reported("r1"), r1_info, "{report}");
    assert_eq!(
        reported("visitor")["robot"]["oscillating_mass_kg"],
        1.6,
        "{report}"
    );
}

async fn wait_until_offline(rig: &Rig, robot: &str) {
    let deadline = Instant::now() + WAIT;
    loop {
        let (_, view) = get(&rig.http, &rig.url(&format!("/robots/{robot}"))).await;
        if view["online"] == false {
            return;
        }
        assert!(Instant::now() < deadline, "{robot} still online: {view}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
