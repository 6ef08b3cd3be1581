//! Simulator throughput: `cargo bench -p sim-backend --bench sim_speed`.
//!
//! Reports simulated seconds per wall-clock second on one thread at the default step
//! (1 ms), and the wall time of a 60-frequency sweep of 20 simulated seconds each.
//! Targets: ≥ 10,000× real time; the sweep in under one second.
#![allow(clippy::expect_used)] // a failing setup is a bug in the bench itself

use proto::{ActuatorCommand, ClutchMode};
use sim_backend::analysis::{sweep, MeasureOptions, Quantity};
use sim_backend::{MotorKind, SimConfig, Simulator};
use std::hint::black_box;
use std::time::Instant;

fn real_time_factor(config: SimConfig, simulated_s: f64, chunk_s: f64) -> f64 {
    let mut sim = Simulator::new(config).expect("valid config");
    sim.set_rotor_speed_hz(15.0);
    sim.advance(1.0);
    let start = Instant::now();
    let chunks = (simulated_s / chunk_s) as usize;
    for _ in 0..chunks {
        sim.advance(chunk_s);
    }
    black_box(sim.state());
    simulated_s / start.elapsed().as_secs_f64()
}

fn step_api_factor(simulated_s: f64) -> f64 {
    let mut sim = Simulator::new(SimConfig::default()).expect("valid config");
    let command = ActuatorCommand {
        rotor_speed_hz: 15.0,
        clutch: ClutchMode::Forward,
    };
    let period = 0.002;
    let start = Instant::now();
    for _ in 0..(simulated_s / period) as usize {
        black_box(sim.step(&command, period));
    }
    simulated_s / start.elapsed().as_secs_f64()
}

fn best_of<F: FnMut() -> f64>(runs: usize, mut f: F) -> f64 {
    (0..runs).map(|_| f()).fold(0.0, f64::max)
}

fn main() {
    // `cargo test --benches` runs this too; keep that quick.
    let quick = std::env::args().any(|a| a == "--test");
    let simulated = if quick { 5.0 } else { 200.0 };
    let runs = if quick { 1 } else { 5 };

    println!("vibrosim throughput (one thread, release, best of {runs})");
    let ideal = SimConfig {
        motor_kind: MotorKind::Ideal,
        ..SimConfig::default()
    };
    let dc = SimConfig::default();
    let rows = [
        (
            "free running, ideal drive, 1 ms step",
            best_of(runs, || real_time_factor(ideal.clone(), simulated, 1.0)),
        ),
        (
            "free running, DC motor, 1 ms step",
            best_of(runs, || real_time_factor(dc.clone(), simulated, 1.0)),
        ),
        (
            "step API at 500 Hz with sensors, DC motor",
            best_of(runs, || step_api_factor(simulated)),
        ),
    ];
    for (what, factor) in rows {
        println!("  {what:<45} {factor:>12.0}x real time");
    }

    let freqs: Vec<f64> = (0..60).map(|i| 5.0 + 0.25 * i as f64).collect();
    let options = MeasureOptions {
        settle_s: Some(18.0),
        measure_s: 2.0,
        ..MeasureOptions::default()
    };
    let sweep_runs = if quick { 1 } else { 3 };
    let mut best = f64::INFINITY;
    for _ in 0..sweep_runs {
        let start = Instant::now();
        let points = sweep(
            &ideal,
            &freqs,
            Quantity::Speed,
            false,
            &options,
            &mut |_, _| {},
        )
        .expect("valid sweep");
        black_box(points);
        best = best.min(start.elapsed().as_secs_f64());
    }
    println!(
        "  60-frequency speed sweep, 20 simulated s each {:>10.3} s wall",
        best
    );
}
