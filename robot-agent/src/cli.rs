//! The `robot-agent` program's flags (interfaces §2): one definition, which the
//! configuration file and the `VIBROBOT_*` variables are layered through.

use crate::control::TravelLimits;
use clap::{Parser, ValueEnum};
use fleet_link::ZenohArgs;
use std::net::SocketAddr;
use std::path::PathBuf;

/// `PORT` (loopback) or `HOST:PORT`: metrics stay on the robot unless asked otherwise.
fn parse_metrics_bind(text: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = text.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    text.parse().map_err(|_| {
        format!("{text:?} is not a port or an address such as 127.0.0.1:9464 or 0.0.0.0:9464")
    })
}

/// `MIN_M,MAX_M`, e.g. `-0.5,2.0`.
fn parse_travel_limits(text: &str) -> Result<TravelLimits, String> {
    let (min, max) = text
        .split_once(',')
        .ok_or_else(|| format!("{text:?} is not MIN_M,MAX_M such as -0.5,2.0"))?;
    let number = |part: &str| {
        part.trim()
            .parse::<f64>()
            .map_err(|_| format!("{part:?} in {text:?} is not a number of metres"))
    };
    TravelLimits::new(number(min)?, number(max)?).map_err(|e| e.to_string())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The simulator, in real time, in this process
    Sim,
    /// A motor board on a serial line
    Serial,
}

#[derive(Debug, Parser, Default)]
#[command(
    name = "robot-agent",
    version,
    about = "Runs the resonance controller of a vibration-propelled robot and links it to ground stations over Zenoh",
    after_help = "Every flag is also a key of --config FILE.toml (dashes as underscores) and a\nVIBROBOT_* variable; flags win over variables, variables over the file.\n\nExample:\n  robot-agent --id r1 --backend sim --surface tarmac --listen tcp/0.0.0.0:7447"
)]
pub struct Cli {
    /// Robot id, unique in the fleet (letters, digits, '-', '_', '.')
    #[arg(long)]
    pub id: Option<String>,
    /// Where commands go and samples come from
    #[arg(long, value_enum)]
    pub backend: Option<BackendArg>,
    /// Robot, motor, surface and sensor parameters (robot.toml)
    #[arg(long, value_name = "FILE")]
    pub robot: Option<PathBuf>,
    /// Ground the simulated robot stands on: pv, tarmac or cement
    #[arg(long, value_name = "NAME")]
    pub surface: Option<String>,
    /// Serial device of the motor board (--backend serial)
    #[arg(long, value_name = "DEV")]
    pub device: Option<PathBuf>,
    /// Serial baud rate (--backend serial)
    #[arg(long, value_name = "N")]
    pub baud: Option<u32>,
    /// Stop the motor when the commanding station is silent this long, 20 to 60000 [default: 500]
    #[arg(long, value_name = "N")]
    pub failsafe_timeout_ms: Option<u64>,
    /// State messages per second, 0.1 to 100 (one each control period at most) [default: 50]
    #[arg(long, value_name = "N")]
    pub telemetry_hz: Option<f64>,
    /// Back-slip, as a share of the distance rolled, above which the controller eases the
    /// drive; more buys speed under load at the cost of odometry and energy [default: 0.02]
    #[arg(long, value_name = "RATIO")]
    pub backslip_limit: Option<f64>,
    /// Simulate N robots in this process (ids PREFIX1..PREFIXN; --backend sim), each with
    /// its own keys, presence, commands and failsafe, on one Zenoh session
    #[arg(long, value_name = "N")]
    pub fleet: Option<usize>,
    /// Simulate the fleet FLEET.toml describes: groups of robots, each with a count, a
    /// robot.toml, a surface and an id prefix (--backend sim; instead of --fleet)
    #[arg(long, value_name = "FLEET.toml")]
    pub fleet_file: Option<PathBuf>,
    /// The id prefix of --fleet's robots [default: r]
    #[arg(long, value_name = "PREFIX")]
    pub fleet_prefix: Option<String>,
    /// Serve Prometheus metrics at http://ADDR/metrics (a port alone means 127.0.0.1:PORT)
    /// [default: off]
    #[arg(long, value_name = "ADDR", value_parser = parse_metrics_bind)]
    pub metrics_bind: Option<SocketAddr>,
    /// A fence along the track, metres from the position's zero (the start, or the last
    /// POST /robots/{id}/zero): the robot stops at a limit and refuses to drive beyond
    /// it, e.g. -0.5,2.0 [default: none]
    #[arg(long, value_name = "MIN_M,MAX_M", value_parser = parse_travel_limits, allow_hyphen_values = true)]
    pub travel_limits: Option<TravelLimits>,
    /// Run the control threads under SCHED_FIFO at priority N (1–99), ahead of every
    /// ordinary thread; needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of N, else the
    /// agent warns and runs at the normal priority [default: off]
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub realtime_priority: Option<u8>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// TOML file whose keys mirror these flags
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
}

cli_support::audit_program_test!(
    <Cli as clap::CommandFactory>::command(),
    include_str!("../../docs/interfaces.md")
);
