//! Soak: `cargo build --release --bins && cargo bench -p vibrobot-tests --bench soak`
//! (30 min by default).
//!
//! `ground-station demo --robots 100` as its own process, a command a second to a
//! random robot, one `/ws` viewer, a mission split every 5 min; then SIGTERM. Reports
//! the station's resident memory over time, commands that failed, frames the viewer was
//! told it lost, states missing from the archive (gaps in each robot's `seq` across all
//! mission files), and whether every file reads as a complete MCAP.
//!
//! `SOAK_MINUTES`, `SOAK_ROBOTS`, `SOAK_SPLIT_S` change the run.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use futures_util::StreamExt;
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::stats::memory_mib;

fn env_or(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Per robot: states in the archive and the gaps in their `seq`; and files unreadable.
fn audit_archive(dir: &std::path::Path) -> (BTreeMap<String, (u64, u64)>, Vec<String>, usize) {
    let mut seqs: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut unreadable = Vec::new();
    let mut files = 0;
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    paths.sort();
    for path in paths {
        files += 1;
        let buf = std::fs::read(&path).unwrap();
        let complete = matches!(mcap::Summary::read(&buf), Ok(Some(_)));
        let stream = match mcap::MessageStream::new(&buf) {
            Ok(stream) => stream,
            Err(e) => {
                unreadable.push(format!("{}: {e}", path.display()));
                continue;
            }
        };
        for message in stream {
            let message = match message {
                Ok(m) => m,
                Err(e) => {
                    unreadable.push(format!("{}: {e}", path.display()));
                    break;
                }
            };
            let Some(robot) = message
                .channel
                .topic
                .strip_prefix("/robots/")
                .and_then(|t| t.strip_suffix("/state"))
            else {
                continue;
            };
            let state: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
            seqs.entry(robot.to_owned())
                .or_default()
                .push(state["seq"].as_u64().unwrap());
        }
        if !complete {
            unreadable.push(format!(
                "{}: no summary (not closed cleanly)",
                path.display()
            ));
        }
    }
    let audit = seqs
        .into_iter()
        .map(|(robot, mut seq)| {
            seq.sort_unstable();
            seq.dedup();
            let span = seq.last().unwrap() - seq.first().unwrap() + 1;
            (robot, (seq.len() as u64, span - seq.len() as u64))
        })
        .collect();
    (audit, unreadable, files)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let minutes = env_or("SOAK_MINUTES", 30.0);
    let robots = env_or("SOAK_ROBOTS", 100.0) as usize;
    let split_s = env_or("SOAK_SPLIT_S", 300.0);
    let scratch = tempfile::tempdir().unwrap();
    let dir = scratch.path().join("missions");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut station = Command::new(vibrobot_tests::bins::path("ground-station"))
        .args(["demo", "--robots", &robots.to_string()])
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .arg("--archive-dir")
        .arg(&dir)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let pid = station.id();
    let base = format!("http://127.0.0.1:{port}/api/v1");
    let http = reqwest::Client::new();
    let token = loop {
        if let Ok(token) = std::fs::read_to_string(dir.join(".token")) {
            let online = http
                .get(format!("{base}/robots"))
                .bearer_auth(token.trim())
                .send()
                .await;
            if let Ok(answer) = online {
                let list: serde_json::Value = answer.json().await.unwrap_or_default();
                let up = list
                    .as_array()
                    .map_or(0, |l| l.iter().filter(|r| r["online"] == true).count());
                if up == robots {
                    break token.trim().to_owned();
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    eprintln!("soak: {robots} robots up; {minutes} min, a split every {split_s} s");

    let frames = Arc::new(AtomicU64::new(0));
    let dropped = Arc::new(AtomicU64::new(0));
    let mut request = format!("ws://127.0.0.1:{port}/api/v1/ws")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    let (mut viewer, _) = tokio_tungstenite::connect_async(request).await.unwrap();
    let (f, d) = (frames.clone(), dropped.clone());
    tokio::spawn(async move {
        while let Some(Ok(message)) = viewer.next().await {
            if let Message::Text(text) = message {
                f.fetch_add(1, Ordering::Relaxed);
                if text.contains("\"dropped\"") {
                    let v: serde_json::Value =
                        serde_json::from_str(text.as_str()).unwrap_or_default();
                    if v["type"] == "dropped" {
                        d.fetch_add(v["count"].as_u64().unwrap_or(0), Ordering::Relaxed);
                    }
                }
            }
        }
    });

    let start = Instant::now();
    let end = start + Duration::from_secs_f64(minutes * 60.0);
    let mut next_split = start + Duration::from_secs_f64(split_s);
    let mut next_sample = start;
    let (mut commands, mut failed) = (0u64, 0u64);
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    while Instant::now() < end {
        tick.tick().await;
        let robot = 1 + (commands as usize * 37) % robots;
        let speed = 0.3 + 0.1 * (commands % 7) as f64;
        let answer = http
            .post(format!("{base}/robots/r{robot}/command"))
            .bearer_auth(&token)
            .body(format!(r#"{{"direction":"forward","speed":{speed:.1}}}"#))
            .send()
            .await;
        commands += 1;
        if !answer.is_ok_and(|a| a.status().is_success()) {
            failed += 1;
        }
        if Instant::now() >= next_split {
            next_split += Duration::from_secs_f64(split_s);
            let answer = http
                .post(format!("{base}/missions"))
                .bearer_auth(&token)
                .send()
                .await;
            if !answer.is_ok_and(|a| a.status().is_success()) {
                eprintln!("soak: a mission split failed");
            }
        }
        if Instant::now() >= next_sample {
            next_sample += Duration::from_secs(10);
            if let Some(rss) = memory_mib(&pid.to_string(), "VmRSS:") {
                samples.push((start.elapsed().as_secs_f64(), rss));
            }
        }
    }
    let missions: serde_json::Value = http
        .get(format!("{base}/missions"))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let lost_by_writer: u64 = missions
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["lost_messages"].as_u64().unwrap_or(0))
        .sum();
    assert!(Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap()
        .success());
    let exit = station.wait().unwrap();
    let (audit, unreadable, files) = audit_archive(&dir);
    let states: u64 = audit.values().map(|(n, _)| n).sum();
    let gaps: u64 = audit.values().map(|(_, g)| g).sum();

    let after_warmup: Vec<f64> = samples
        .iter()
        .filter(|(t, _)| *t >= 60.0)
        .map(|(_, r)| *r)
        .collect();
    let first = after_warmup.first().copied().unwrap_or(0.0);
    let last = after_warmup.last().copied().unwrap_or(0.0);
    let peak = samples.iter().map(|(_, r)| *r).fold(0.0, f64::max);
    println!("soak: {minutes} min, {robots} robots, exit {exit}");
    println!("  station RSS after 1 min {first:.1} MiB, at the end {last:.1} MiB (growth {:.1} MiB), peak {peak:.1} MiB", last - first);
    println!("  commands {commands}, failed {failed}");
    println!(
        "  viewer frames {}, told dropped {}",
        frames.load(Ordering::Relaxed),
        dropped.load(Ordering::Relaxed)
    );
    println!("  archive: {files} files, {states} states, {gaps} missing (seq gaps), writer-lost {lost_by_writer}, unreadable {}", unreadable.len());
    for line in &unreadable {
        println!("    {line}");
    }
    let trace: Vec<String> = samples
        .iter()
        .step_by((samples.len() / 12).max(1))
        .map(|(t, r)| format!("{:.0}s:{r:.1}", t))
        .collect();
    println!("  RSS trace (MiB): {}", trace.join(" "));
}
