//! Serial link costs: `cargo bench -p vibrobot-tests --bench serial_link`.
//!
//! 1. Frame codec: encode + decode of board `Sample` frames, frames per second.
//! 2. Command round trip over a real pseudo-terminal to the emulated board: from writing
//!    a `Drive` to reading the first `Sample` that reports it applied (the board runs a
//!    2 ms cycle, so about 1-3 ms is expected).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use proto::frame::{encode_frame, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, HostMessage, SERIAL_PROTOCOL_VERSION};
use proto::{ActuatorCommand, ClutchMode, SensorSample};
use sim_backend::board::{self, BoardControl, Faults, Port};
use sim_backend::SimConfig;
use std::hint::black_box;
use std::io::{Read, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn codec(frames: usize) -> f64 {
    let message = BoardMessage::Sample {
        seq: 123_456,
        command_seq: 789,
        sample: SensorSample {
            t_ns: 12_345_678_901,
            rotor_angle_rad: 1.234,
            rotor_speed_hz: 17.05,
            stroke_m: 0.0042,
            chassis_accel_m_s2: -3.2,
            wheel_encoder_count: 4321,
            idler_velocity_m_s: 0.21,
            motor_current_a: 1.7,
            clutch: ClutchMode::Forward,
        },
    };
    let mut out = [0u8; MAX_FRAME];
    let mut decoder = FrameDecoder::default();
    let mut decoded = 0usize;
    let start = Instant::now();
    for _ in 0..frames {
        let bytes = encode_frame(black_box(&message), &mut out).unwrap();
        decoder.feed(bytes, |m: BoardMessage| {
            black_box(m);
            decoded += 1;
        });
    }
    assert_eq!(decoded, frames);
    frames as f64 / start.elapsed().as_secs_f64()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--test");
    let frames = if quick { 10_000 } else { 2_000_000 };
    println!("serial link");
    println!(
        "  codec, encode + decode of Sample frames: {:.2} M frames/s",
        codec(frames) / 1e6
    );

    let path = std::env::temp_dir().join(format!("vibrobot-bench-{}.pty", std::process::id()));
    let (control, events) = BoardControl::new();
    let control = Arc::new(control);
    let (c, p) = (control.clone(), path.clone());
    let board = std::thread::spawn(move || {
        board::run(&Port::Pty(p), SimConfig::default(), Faults::default(), &c)
    });
    events.recv_timeout(Duration::from_secs(5)).unwrap();
    let mut port = serialport::new(path.to_string_lossy(), 921_600)
        .timeout(Duration::from_millis(5))
        .open()
        .unwrap();
    let mut frame = [0u8; MAX_FRAME];
    let mut decoder = FrameDecoder::default();
    let mut buf = [0u8; 1024];
    port.write_all(
        encode_frame(
            &HostMessage::Hello {
                protocol_version: SERIAL_PROTOCOL_VERSION,
            },
            &mut frame,
        )
        .unwrap(),
    )
    .unwrap();
    let round_trips = if quick { 50 } else { 2000 };
    let mut times = Vec::with_capacity(round_trips);
    for seq in 1..=round_trips as u32 {
        let drive = HostMessage::Drive {
            seq,
            ttl_ms: 100,
            command: ActuatorCommand {
                rotor_speed_hz: 5.0,
                clutch: ClutchMode::Forward,
            },
        };
        let sent = Instant::now();
        port.write_all(encode_frame(&drive, &mut frame).unwrap())
            .unwrap();
        let mut seen = false;
        while !seen {
            let n = port.read(&mut buf).unwrap_or(0);
            decoder.feed(&buf[..n], |m: BoardMessage| {
                if let BoardMessage::Sample { command_seq, .. } = m {
                    seen |= command_seq == seq;
                }
            });
            assert!(
                sent.elapsed() < Duration::from_secs(1),
                "no echo of command {seq}"
            );
        }
        times.push(sent.elapsed());
    }
    times.sort_unstable();
    let at = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize].as_secs_f64() * 1e3;
    println!(
        "  command round trip over the pty ({round_trips}): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        at(0.5),
        at(0.99),
        at(1.0)
    );
    control.stop();
    let _ = board.join();
    let _ = std::fs::remove_file(&path);
}
