//! Command line and `--config` file. Every long flag has a key of the same name (dashes
//! as underscores) in the config file; subcommand flags live in a table named after the
//! subcommand. Flags on the command line win over the file.

use clap::{Args, Parser, Subcommand, ValueEnum};
use serde::Deserialize;
use sim_backend::analysis::Quantity;
use sim_backend::MotorKind;
use std::path::{Path, PathBuf};

#[derive(Debug, Parser)]
#[command(
    name = "vibrosim",
    version,
    about = "Offline simulator of the vibration-propelled robot: response curves, towing force, sweeps and the paper's Table 1",
    after_help = "Examples:\n  vibrosim response --freq-hz 12 --hold-chassis --json\n  vibrosim sweep --from-hz 5 --to-hz 20 --step-hz 0.25 --quantity speed --plot speed.png\n  vibrosim table1"
)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Args, Default)]
pub struct CommonArgs {
    /// Robot, motor, surface and sensor parameters (robot.toml); defaults are the paper's prototype
    #[arg(long, global = true, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Ground preset: pv, tarmac or cement (the surface table of the --robot file overrides it key by key)
    #[arg(long, global = true, value_name = "NAME")]
    pub surface: Option<String>,
    /// Rotor drive: ideal (exactly the given frequency) or dc (the DC-motor model with its limits)
    #[arg(long, global = true, value_enum)]
    pub motor: Option<MotorArg>,
    /// Print one JSON object instead of text
    #[arg(long, global = true)]
    pub json: bool,
    /// Longest integration step in seconds (default 0.001)
    #[arg(long, global = true, value_name = "S")]
    pub max_step_s: Option<f64>,
    /// TOML file whose keys mirror these flags
    #[arg(long, global = true, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorArg {
    Ideal,
    Dc,
}

impl From<MotorArg> for MotorKind {
    fn from(m: MotorArg) -> Self {
        match m {
            MotorArg::Ideal => MotorKind::Ideal,
            MotorArg::Dc => MotorKind::Dc,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuantityArg {
    Tow,
    Speed,
    Amplitude,
}

impl From<QuantityArg> for Quantity {
    fn from(q: QuantityArg) -> Self {
        match q {
            QuantityArg::Tow => Quantity::Tow,
            QuantityArg::Speed => Quantity::Speed,
            QuantityArg::Amplitude => Quantity::Amplitude,
        }
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Periodic steady state at one drive frequency: stroke amplitude, phase, transmitted force, mean speed
    #[command(allow_negative_numbers = true)]
    Response(ResponseArgs),
    /// Mean towing force in the paper's soft spring-damper dynamometer
    #[command(allow_negative_numbers = true)]
    Tow(TowArgs),
    /// One steady-state quantity over a range of drive frequencies, as text, CSV or a PNG plot
    #[command(allow_negative_numbers = true)]
    Sweep(SweepArgs),
    /// The paper's Table 1, measured vs simulated, with errors
    Table1,
    /// A serial motor board emulated on the simulator, in real time (DC motor unless --motor)
    Board(BoardArgs),
}

#[derive(Debug, Args, Default)]
#[command(group(clap::ArgGroup::new("port").required(true).args(["pty", "device"])))]
pub struct BoardArgs {
    /// Create a pseudo-terminal and link it at PATH (the host opens PATH)
    #[arg(long, value_name = "PATH")]
    pub pty: Option<PathBuf>,
    /// Talk on an existing serial device instead
    #[arg(long, value_name = "DEV")]
    pub device: Option<PathBuf>,
    /// Probability of dropping each outgoing frame
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Probability of flipping one bit in each outgoing frame
    #[arg(long, value_name = "P", default_value_t = 0.0)]
    pub corrupt_rate: f64,
    /// Stalls (300 ms of silence) per second
    #[arg(long, value_name = "R", default_value_t = 0.0)]
    pub stall_rate: f64,
    /// Disconnects (1 s unplugged) per second
    #[arg(long, value_name = "R", default_value_t = 0.0)]
    pub disconnect_rate: f64,
    /// Seed of the fault injection
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResponseArgs {
    /// Drive (rotor) frequency in Hz
    #[arg(long, value_name = "F")]
    pub freq_hz: Option<f64>,
    /// Clamp the chassis to the ground (the paper's eqs. 1-8)
    #[arg(long)]
    pub hold_chassis: bool,
}

#[derive(Debug, Args, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TowArgs {
    /// Drive (rotor) frequency in Hz
    #[arg(long, value_name = "F")]
    pub freq_hz: Option<f64>,
}

#[derive(Debug, Args, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepArgs {
    /// First frequency, Hz
    #[arg(long, value_name = "A")]
    pub from_hz: Option<f64>,
    /// Last frequency, Hz (inclusive)
    #[arg(long, value_name = "B")]
    pub to_hz: Option<f64>,
    /// Frequency step, Hz
    #[arg(long, value_name = "S")]
    pub step_hz: Option<f64>,
    /// What to measure at each frequency
    #[arg(long, value_enum)]
    pub quantity: Option<QuantityArg>,
    /// Also write the points as CSV
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Also draw the curve as a PNG
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Clamp the chassis (speed is then 0; amplitude is the eq. 3 case)
    #[arg(long)]
    pub hold_chassis: bool,
}

/// The `--config` file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfigFile {
    pub robot: Option<PathBuf>,
    pub surface: Option<String>,
    pub motor: Option<MotorArg>,
    pub json: Option<bool>,
    pub max_step_s: Option<f64>,
    pub response: ResponseArgs,
    pub tow: TowArgs,
    pub sweep: SweepArgs,
}

impl ConfigFile {
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| {
            format!(
                "{}: {}",
                path.display(),
                sim_backend::config::describe_toml_error(&text, &e)
            )
        })
    }
}

impl Cli {
    /// Fills every flag not given on the command line from the `--config` file.
    pub fn merge_config(&mut self) -> Result<(), String> {
        let Some(path) = self.common.config.clone() else {
            return Ok(());
        };
        let file = ConfigFile::load(&path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let c = &mut self.common;
        if c.robot.is_none() {
            // A relative robot.toml in a config file is relative to that file.
            c.robot = file
                .robot
                .map(|p| if p.is_relative() { base.join(p) } else { p });
        }
        c.surface = c.surface.take().or(file.surface);
        c.motor = c.motor.or(file.motor);
        c.json = c.json || file.json.unwrap_or(false);
        c.max_step_s = c.max_step_s.or(file.max_step_s);
        match &mut self.command {
            Command::Response(a) => {
                a.freq_hz = a.freq_hz.or(file.response.freq_hz);
                a.hold_chassis |= file.response.hold_chassis;
            }
            Command::Tow(a) => a.freq_hz = a.freq_hz.or(file.tow.freq_hz),
            Command::Sweep(a) => {
                let f = file.sweep;
                a.from_hz = a.from_hz.or(f.from_hz);
                a.to_hz = a.to_hz.or(f.to_hz);
                a.step_hz = a.step_hz.or(f.step_hz);
                a.quantity = a.quantity.or(f.quantity);
                a.csv = a.csv.take().or(f.csv);
                a.plot = a.plot.take().or(f.plot);
                a.hold_chassis |= f.hold_chassis;
            }
            Command::Table1 | Command::Board(_) => {}
        }
        Ok(())
    }
}
