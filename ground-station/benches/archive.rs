//! Archive throughput: `cargo bench -p ground-station --bench archive`.
//!
//! 1. The station's recorder (writer thread behind a queue, 256 KiB zstd chunks, a chunk
//!    closed every second) against the bare mcap writer with the same options, on the
//!    same messages. Target: at least 0.8 of the bare writer's rate.
//! 2. A mission of 1 GB of messages (JSON states of 10 robots): time to open and summarise
//!    it as `GET /missions/{name}` does. `--quick` (or `cargo test`) uses 50 MB.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use ground_station::archive::{Archive, Recorder, Topic, CHUNK_BYTES};
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::Instant;

fn messages(count: usize) -> Vec<(String, u64, Vec<u8>)> {
    (0..count)
        .map(|i| {
            let robot = format!("r{}", i % 10);
            let state = proto::State {
                t_ns: i as u64 * 2_000_000,
                seq: i as u64 / 10,
                mode: proto::Mode::Tracking,
                direction: proto::Direction::Forward,
                speed_setpoint: 0.8,
                drive_freq_hz: 16.0 + (i % 100) as f64 * 0.01,
                natural_freq_hz: 17.04,
                damping_ratio: 0.09,
                phase_lag_rad: 1.4 + (i % 7) as f64 * 1e-3,
                stroke_amplitude_m: 0.0048,
                transmitted_force_n: 35.2,
                chassis_velocity_m_s: 0.21 + (i % 13) as f64 * 1e-3,
                odometry_m: i as f64 * 1e-3,
                backslip_ratio: 0.001,
                ..proto::State::default()
            };
            (
                robot,
                1_765_000_000_000_000_000 + i as u64 * 2_000_000,
                serde_json::to_vec(&state).unwrap(),
            )
        })
        .collect()
}

fn bare(path: &std::path::Path, data: &[(String, u64, Vec<u8>)]) -> f64 {
    let start = Instant::now();
    let file = std::fs::File::create(path).unwrap();
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(CHUNK_BYTES))
        .create(BufWriter::new(file))
        .unwrap();
    let schema = writer
        .add_schema("vibrobot.State", "jsonschema", b"{}")
        .unwrap();
    let mut channels = BTreeMap::new();
    for (i, (robot, log_time, json)) in data.iter().enumerate() {
        let channel = *channels.entry(robot.clone()).or_insert_with(|| {
            writer
                .add_channel(
                    schema,
                    &format!("/robots/{robot}/state"),
                    "json",
                    &BTreeMap::new(),
                )
                .unwrap()
        });
        let header = MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: *log_time,
            publish_time: *log_time,
        };
        writer.write_to_known_channel(&header, json).unwrap();
    }
    writer.finish().unwrap();
    start.elapsed().as_secs_f64()
}

fn recorder(path: &std::path::Path, data: Vec<(String, u64, Vec<u8>)>) -> f64 {
    let start = Instant::now();
    let recorder = Recorder::create(path, 0, Default::default()).unwrap();
    for (robot, log_time, json) in data {
        assert!(recorder.record_waiting(robot.as_str(), Topic::State, log_time, log_time, json));
    }
    recorder.finish().unwrap();
    start.elapsed().as_secs_f64()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--test" || a == "--quick");
    let dir = std::env::temp_dir().join(format!("gs-archive-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let count = if quick { 20_000 } else { 500_000 };
    let data = messages(count);
    let bytes: usize = data.iter().map(|(_, _, j)| j.len()).sum();
    let mb = bytes as f64 / 1e6;
    let best = |f: &mut dyn FnMut() -> f64| (0..3).map(|_| f()).fold(f64::INFINITY, f64::min);
    let bare_s = best(&mut || bare(&dir.join("bare.mcap"), &data));
    let rec_s = best(&mut || recorder(&dir.join("recorder.mcap"), data.clone()));
    println!("mission archive, {count} state messages ({mb:.0} MB of JSON), zstd, 256 KiB chunks, best of 3");
    println!(
        "  bare mcap writer   {:>9.0} msg/s {:>7.1} MB/s",
        count as f64 / bare_s,
        mb / bare_s
    );
    println!(
        "  station recorder   {:>9.0} msg/s {:>7.1} MB/s  ({:.2} of bare)",
        count as f64 / rec_s,
        mb / rec_s,
        bare_s / rec_s
    );

    // A big mission, then what GET /missions/{name} does with it.
    let target_bytes = if quick { 50e6 } else { 1e9 };
    let per_message = bytes as f64 / count as f64;
    let big_count = (target_bytes / per_message) as usize;
    let archive_dir = dir.join("archive");
    let _ = std::fs::remove_dir_all(&archive_dir);
    let archive = Archive::open(&archive_dir).unwrap();
    let name = archive.start_mission(None).unwrap();
    let started = Instant::now();
    let recorder_path = archive_dir.join(&name);
    let _ = &recorder_path;
    let template = &data;
    for i in 0..big_count {
        let (robot, log_time, json) = &template[i % template.len()];
        archive.record_json_waiting(
            robot,
            Topic::State,
            log_time + (i / template.len()) as u64 * 1_000_000_000,
            *log_time,
            json.clone(),
        );
    }
    archive.stop_mission().unwrap();
    let write_s = started.elapsed().as_secs_f64();
    let size = std::fs::metadata(archive_dir.join(&name)).unwrap().len();
    let open_start = Instant::now();
    let summary = archive.summary(&name).unwrap();
    let open_s = open_start.elapsed().as_secs_f64();
    assert_eq!(summary.messages, big_count as u64);
    println!(
        "  {:.2} GB of messages ({big_count} messages, {:.0} MB file) written in {write_s:.1} s; opened and summarised in {open_s:.2} s",
        per_message * big_count as f64 / 1e9,
        size as f64 / 1e6
    );
    let _ = std::fs::remove_dir_all(&dir);
}
