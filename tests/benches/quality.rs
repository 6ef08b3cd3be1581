//! How close the controller drives to the best the ground allows:
//! `cargo bench -p vibrobot-tests --bench quality`.
//!
//! On the simulator and a virtual clock (deterministic: the same numbers every run),
//! for surfaces {pv, tarmac, cement} × towing loads {0, 40 %, 80 % of the stall force at
//! the best frequency} × configurations {A, B}: the offline optimum (`vibrosim
//! optimum`: the fastest constant drive frequency within the back-slip limit) against
//! the controller at speed 1.0, mean speed over seconds 3–8 and its back-slip; then,
//! after a step change (onto the next surface, or +0.6 kg on the inner frame), the
//! speed over the 3rd second after the step against the new optimum.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the bench

use proto::{CommandKind, Direction};
use robot_agent::backend::{SimBackend, SimHandle};
use robot_agent::control::{Controller, ControllerConfig};
use robot_model::surface;
use sim_backend::analysis::{optimum, tow, MeasureOptions, Optimum};
use sim_backend::table1::Configuration;
use sim_backend::{Load, SimConfig, Simulator};
use std::time::Duration;

const TICK: Duration = Duration::from_millis(10);
const BACKSLIP_LIMIT: f64 = 0.02;

struct Rig {
    controller: Controller,
    sim: SimHandle,
    now: Duration,
}

impl Rig {
    fn new(config: SimConfig) -> Rig {
        let tuning = ControllerConfig::for_robot(&config.robot, &config.motor, &config.sensors);
        let backend = SimBackend::new(Simulator::new(config).unwrap());
        let sim = backend.handle();
        let mut controller = Controller::new(Box::new(backend), tuning);
        controller
            .command(&CommandKind::Drive {
                direction: Direction::Forward,
                speed: 1.0,
            })
            .unwrap();
        Rig {
            controller,
            sim,
            now: Duration::ZERO,
        }
    }

    fn run(&mut self, seconds: f64) {
        for _ in 0..(seconds / TICK.as_secs_f64()).round() as usize {
            self.now += TICK;
            self.controller.tick(self.now);
        }
    }

    /// Mean speed and back-slip over the next `seconds`.
    fn measure(&mut self, seconds: f64) -> (f64, f64) {
        let before = *self.sim.lock().state();
        self.run(seconds);
        let after = *self.sim.lock().state();
        let rolled = after.wheel_travel - before.wheel_travel;
        let skid = after.skid_travel - before.skid_travel;
        (
            (after.x - before.x) / seconds,
            if rolled.abs() > 1e-9 {
                skid / rolled.abs()
            } else {
                0.0
            },
        )
    }
}

fn best(config: &SimConfig) -> Option<Optimum> {
    let freqs: Vec<f64> = (0..=60).map(|i| 5.0 + 0.25 * f64::from(i)).collect();
    optimum(
        config,
        &freqs,
        BACKSLIP_LIMIT,
        &MeasureOptions::default(),
        &mut |_, _| {},
    )
    .unwrap()
}

fn stall_force(config: &SimConfig, at_hz: f64) -> f64 {
    tow(config, at_hz, &MeasureOptions::default())
        .unwrap()
        .towing_force_n
}

fn with_load(config: &SimConfig, drag_n: f64) -> SimConfig {
    SimConfig {
        load: Load::Constant { force_n: -drag_n },
        ..config.clone()
    }
}

fn main() {
    println!("| config | surface | load | optimum (Hz, m/s) | controller 3–8 s (m/s, back-slip) | share | after a step: new optimum, controller in 2–3 s, share |");
    println!("|---|---|---|---|---|---|---|");
    let surfaces = ["pv", "tarmac", "cement"];
    let mut shares = Vec::new();
    for configuration in [Configuration::A, Configuration::B] {
        for (k, name) in surfaces.iter().enumerate() {
            let base = SimConfig {
                robot: configuration.robot(),
                surface: surface::preset(name).unwrap(),
                ..SimConfig::default()
            };
            let free_best = best(&base).unwrap();
            let stall = stall_force(&base, free_best.freq_hz);
            for share_of_stall in [0.0, 0.4, 0.8] {
                let config = with_load(&base, share_of_stall * stall);
                let Some(target) = best(&config) else {
                    println!("| {configuration:?} | {name} | {:.0} % ({:.2} N) | none within the limit | | | |", 100.0 * share_of_stall, share_of_stall * stall);
                    continue;
                };
                let mut rig = Rig::new(config.clone());
                rig.run(3.0);
                let (speed, backslip) = rig.measure(5.0);
                let share = speed / target.mean_speed_m_s;
                shares.push(share);
                // The step: onto the next surface (the last one: +0.6 kg instead).
                let mut stepped = config.clone();
                let step = if k + 1 < surfaces.len() {
                    stepped.surface = surface::preset(surfaces[k + 1]).unwrap();
                    let s = stepped.surface;
                    rig.sim.lock().set_surface(s).unwrap();
                    format!("→ {}", surfaces[k + 1])
                } else {
                    stepped.robot.oscillating_mass_kg += 0.6;
                    let r = stepped.robot;
                    rig.sim.lock().set_robot(r).unwrap();
                    "+0.6 kg".to_owned()
                };
                rig.run(2.0);
                let (after, _) = rig.measure(1.0);
                let after_best = best(&stepped);
                let after_text = match after_best {
                    Some(b) => format!(
                        "{step}: {:.4}, {after:.4}, {:.0} %",
                        b.mean_speed_m_s,
                        100.0 * after / b.mean_speed_m_s
                    ),
                    None => format!("{step}: none"),
                };
                println!(
                    "| {configuration:?} | {name} | {:.0} % ({:.2} N) | {:.2}, {:.4} | {speed:.4}, {:.1} % | {:.0} % | {after_text} |",
                    100.0 * share_of_stall,
                    share_of_stall * stall,
                    target.freq_hz,
                    target.mean_speed_m_s,
                    100.0 * backslip,
                    100.0 * share,
                );
            }
        }
    }
    let worst = shares.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "\nworst share of the optimum: {:.0} % (target ≥ 95 %)",
        100.0 * worst
    );
}
