//! The command line. Every long flag is also a key of the `--config` file (dashes as
//! underscores; a subcommand's at the top level or in a table named after it) and a
//! `VIBROBOT_*` variable, layered by `cli-support`: flags win over variables, variables
//! over the file.

use clap::{Args, Parser, Subcommand, ValueEnum};
use sim_backend::analysis::Quantity;
use sim_backend::MotorKind;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "vibrosim",
    version,
    about = "Offline simulator of the vibration-propelled robot: response curves, towing force, sweeps and the paper's Table 1",
    after_help = "Every flag is also a key of --config FILE.toml and a VIBROBOT_* variable.\n\nExamples:\n  vibrosim response --freq-hz 12 --hold-chassis --json\n  vibrosim sweep --from-hz 5 --to-hz 20 --step-hz 0.25 --quantity speed --plot speed.png\n  vibrosim table1"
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
    /// A drag the robot tows, N (a constant force backwards) [default: 0]
    #[arg(long, global = true, value_name = "F")]
    pub load_n: Option<f64>,
    /// Ground inclination in degrees, positive uphill in the forward direction [default: 0]
    #[arg(long, global = true, value_name = "DEG")]
    pub slope_deg: Option<f64>,
    /// Longest integration step in seconds (default 0.001)
    #[arg(long, global = true, value_name = "S")]
    pub max_step_s: Option<f64>,
    /// TOML file whose keys mirror these flags
    #[arg(long, global = true, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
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
    Response(ResponseArgs),
    /// Mean towing force in the paper's soft spring-damper dynamometer
    Tow(TowArgs),
    /// One steady-state quantity over a range of drive frequencies, as text, CSV or a PNG plot
    Sweep(SweepArgs),
    /// The best constant drive frequency under the load: fastest steady speed within the
    /// back-slip limit (the least power among speeds within 1 %), its speed, back-slip and power
    Optimum(OptimumArgs),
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
    /// Motor-driver trips (motor stopped, Fault MotorDriver) per second while it runs
    #[arg(long, value_name = "R", default_value_t = 0.0)]
    pub driver_fault_rate: f64,
    /// Seed of the fault injection
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, Args, Default)]
pub struct OptimumArgs {
    /// Back-slip allowed, as a share of the distance rolled [default: 0.02]
    #[arg(long, value_name = "RATIO")]
    pub backslip_limit: Option<f64>,
    /// First frequency searched, Hz [default: 5]
    #[arg(long, value_name = "A")]
    pub from_hz: Option<f64>,
    /// Last frequency searched, Hz [default: the motor's speed limit]
    #[arg(long, value_name = "B")]
    pub to_hz: Option<f64>,
    /// Coarse step, Hz (then refined five times finer around the best) [default: 0.25]
    #[arg(long, value_name = "S")]
    pub step_hz: Option<f64>,
}

#[derive(Debug, Args, Default)]
pub struct ResponseArgs {
    /// Drive (rotor) frequency in Hz
    #[arg(long, value_name = "F")]
    pub freq_hz: Option<f64>,
    /// Clamp the chassis to the ground (the paper's eqs. 1-8)
    #[arg(long)]
    pub hold_chassis: bool,
}

#[derive(Debug, Args, Default)]
pub struct TowArgs {
    /// Drive (rotor) frequency in Hz
    #[arg(long, value_name = "F")]
    pub freq_hz: Option<f64>,
}

#[derive(Debug, Args, Default)]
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
