//! The controller against the best the ground allows, on the simulator and a virtual
//! clock (deterministic): surfaces {pv, tarmac, cement} × towing loads {0, 40 %, 80 % of
//! the stall force at the best free frequency} × configurations {A, B}. Per cell the
//! offline optimum (`vibrosim optimum`: the fastest constant drive frequency within the
//! back-slip limit) against the controller at speed 1.0 (mean speed over seconds 3–8
//! and its back-slip), then after a step (onto the next surface, or +0.6 kg on the
//! inner frame for the last) the speed over the third second against the new optimum.
//! The same robot again, its load stepped instead ([`LoadStep`]: 0 → 40 % → 80 % → 0),
//! gives each cell a second step.
//! The `quality` bench prints the table; `tests/agent/quality.rs` holds it to account.
//!
//! The sensors' noise is seeded, so a matrix is one draw of it: [`matrix`] is the
//! default seed's (the one the controller was tuned on), [`matrix_for_seed`] another's.
//! The cells move by a few points from seed to seed (docs/controller.md).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing setup is a bug in the test

use proto::{CommandKind, Direction};
use robot_agent::backend::{SimBackend, SimHandle};
use robot_agent::control::{Controller, ControllerConfig};
use robot_model::surface;
use sim_backend::analysis::{optimum, tow, MeasureOptions, Optimum};
use sim_backend::table1::Configuration;
use sim_backend::{Load, SimConfig, Simulator};
use std::time::Duration;

const TICK: Duration = Duration::from_millis(10);
/// The controller's default back-slip limit, which the optimum is searched within.
pub const BACKSLIP_LIMIT: f64 = 0.02;
/// The target three seconds after a step: this share of the new optimum.
pub const AFTER_STEP_TARGET: f64 = 0.9;
const SURFACES: [&str; 3] = ["pv", "tarmac", "cement"];
/// The towing loads, in shares of the stall force at the best free frequency; each
/// cell's load steps to the next (the last to the first: dropped).
const LOADS: [f64; 3] = [0.0, 0.4, 0.8];

/// One cell of the matrix.
#[derive(Debug, Clone)]
pub struct Cell {
    pub configuration: Configuration,
    pub surface: &'static str,
    pub load_share: f64,
    pub load_n: f64,
    pub optimum: Option<Optimum>,
    /// The controller's mean speed over seconds 3–8, and its back-slip.
    pub speed: f64,
    pub backslip: f64,
    /// What changed: "→ tarmac", "+0.6 kg".
    pub step: String,
    pub after_optimum: Option<Optimum>,
    /// The controller's mean speed over the third second after the step.
    pub after_speed: f64,
    /// The same robot on the same ground, its load stepped at 8 s instead.
    pub load_step: LoadStep,
}

/// A step of the towing load at 8 s: picked up (0 → 40 %), heavier (40 → 80 %) or
/// dropped (80 % → 0), in shares of the same stall force as the cell's load.
#[derive(Debug, Clone)]
pub struct LoadStep {
    pub to_share: f64,
    pub to_n: f64,
    pub optimum: Option<Optimum>,
    /// The controller's mean speed over the third second after the step, and its
    /// back-slip.
    pub speed: f64,
    pub backslip: f64,
}

impl LoadStep {
    pub fn share(&self) -> Option<f64> {
        self.optimum.map(|o| self.speed / o.mean_speed_m_s)
    }

    /// Under the 90 % of the new optimum three seconds after the step.
    pub fn short(&self) -> bool {
        self.share().is_some_and(|s| s < AFTER_STEP_TARGET)
    }
}

impl Cell {
    /// The controller's speed as a share of the optimum (None: no optimum).
    pub fn share(&self) -> Option<f64> {
        self.optimum.map(|o| self.speed / o.mean_speed_m_s)
    }

    pub fn after_share(&self) -> Option<f64> {
        self.after_optimum
            .map(|o| self.after_speed / o.mean_speed_m_s)
    }

    /// Under the 90 % of the new optimum three seconds after the step.
    pub fn short_after_the_step(&self) -> bool {
        self.after_share().is_some_and(|s| s < AFTER_STEP_TARGET)
    }
}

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

/// Every cell with the sensors' default noise seed.
pub fn matrix() -> Vec<Cell> {
    matrix_for_seed(robot_model::SensorConfig::default().seed)
}

/// Every cell with the sensors' noise drawn from `seed`, computed on as many threads
/// as there are cores.
pub fn matrix_for_seed(seed: u64) -> Vec<Cell> {
    let jobs: Vec<(Configuration, usize, usize)> = [Configuration::A, Configuration::B]
        .into_iter()
        .flat_map(|c| {
            (0..SURFACES.len()).flat_map(move |k| (0..LOADS.len()).map(move |l| (c, k, l)))
        })
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut cells: Vec<(usize, Cell)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(&(configuration, k, load)) = jobs.get(i) else {
                            return done;
                        };
                        done.push((i, cell(configuration, k, load, seed)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap())
            .collect()
    });
    cells.sort_by_key(|(i, _)| *i);
    let mut cells: Vec<Cell> = cells.into_iter().map(|(_, c)| c).collect();
    // A load step's new optimum is that of the cell with the same robot and ground
    // towing the next load.
    let optima: Vec<Option<Optimum>> = cells.iter().map(|c| c.optimum).collect();
    for (i, cell) in cells.iter_mut().enumerate() {
        cell.load_step.optimum = optima[i - i % LOADS.len() + (i + 1) % LOADS.len()];
    }
    cells
}

fn cell(configuration: Configuration, k: usize, load: usize, seed: u64) -> Cell {
    let load_share = LOADS[load];
    let name = SURFACES[k];
    let mut base = SimConfig {
        robot: configuration.robot(),
        surface: surface::preset(name).unwrap(),
        ..SimConfig::default()
    };
    base.sensors.seed = seed;
    let free_best = best(&base).unwrap();
    let stall_n = stall_force(&base, free_best.freq_hz);
    let load_n = load_share * stall_n;
    let config = with_load(&base, load_n);
    let optimum = best(&config);
    let load_step = load_step(&config, LOADS[(load + 1) % LOADS.len()], stall_n);
    let mut rig = Rig::new(config.clone());
    rig.run(3.0);
    let (speed, backslip) = rig.measure(5.0);
    let mut stepped = config;
    let step = if k + 1 < SURFACES.len() {
        stepped.surface = surface::preset(SURFACES[k + 1]).unwrap();
        rig.sim.lock().set_surface(stepped.surface).unwrap();
        format!("→ {}", SURFACES[k + 1])
    } else {
        stepped.robot.oscillating_mass_kg += 0.6;
        rig.sim.lock().set_robot(stepped.robot).unwrap();
        "+0.6 kg".to_owned()
    };
    rig.run(2.0);
    let (after_speed, _) = rig.measure(1.0);
    Cell {
        configuration,
        surface: name,
        load_share,
        load_n,
        optimum,
        speed,
        backslip,
        step,
        after_optimum: best(&stepped),
        after_speed,
        load_step,
    }
}

/// The robot of `config` driving from standstill, its load set to `to_share` of the
/// stall force at 8 s. The new optimum is the cell's of that load: `matrix_for_seed`
/// fills it in.
fn load_step(config: &SimConfig, to_share: f64, stall_n: f64) -> LoadStep {
    let to_n = to_share * stall_n;
    let mut rig = Rig::new(config.clone());
    rig.run(8.0);
    rig.sim
        .lock()
        .set_load(Load::Constant { force_n: -to_n })
        .unwrap();
    rig.run(2.0);
    let (speed, backslip) = rig.measure(1.0);
    LoadStep {
        to_share,
        to_n,
        optimum: None,
        speed,
        backslip,
    }
}

/// The matrix as a Markdown table.
pub fn table(cells: &[Cell]) -> String {
    let mut text = String::from(
        "| config | surface | load | optimum (Hz, m/s) | controller 3–8 s (m/s, back-slip) | share | after the step: new optimum, controller in its 3rd second (m/s), share |\n|---|---|---|---|---|---|---|\n",
    );
    let percent =
        |share: Option<f64>| share.map_or("—".to_owned(), |s| format!("{:.0} %", 100.0 * s));
    for c in cells {
        let optimum = c.optimum.map_or("none within the limit".to_owned(), |o| {
            format!("{:.2}, {:.4}", o.freq_hz, o.mean_speed_m_s)
        });
        let after = c
            .after_optimum
            .map_or("none".to_owned(), |o| format!("{:.4}", o.mean_speed_m_s));
        text.push_str(&format!(
            "| {:?} | {} | {:.0} % ({:.2} N) | {optimum} | {:.4}, {:.1} % | {} | {}: {after}, {:.4}, {} |\n",
            c.configuration,
            c.surface,
            100.0 * c.load_share,
            c.load_n,
            c.speed,
            100.0 * c.backslip,
            percent(c.share()),
            c.step,
            c.after_speed,
            percent(c.after_share()),
        ));
    }
    text
}

/// The load steps as a Markdown table.
pub fn load_table(cells: &[Cell]) -> String {
    let mut text = String::from(
        "| config | surface | load step | new optimum (Hz, m/s) | controller in its 3rd second (m/s, back-slip) | share |\n|---|---|---|---|---|---|\n",
    );
    for c in cells {
        let step = &c.load_step;
        let optimum = step
            .optimum
            .map_or("none within the limit".to_owned(), |o| {
                format!("{:.2}, {:.4}", o.freq_hz, o.mean_speed_m_s)
            });
        text.push_str(&format!(
            "| {:?} | {} | {:.0} → {:.0} % ({:.2} → {:.2} N) | {optimum} | {:.4}, {:.1} % | {} |\n",
            c.configuration,
            c.surface,
            100.0 * c.load_share,
            100.0 * step.to_share,
            c.load_n,
            step.to_n,
            step.speed,
            100.0 * step.backslip,
            step.share()
                .map_or("—".to_owned(), |s| format!("{:.0} %", 100.0 * s)),
        ));
    }
    text
}
