//! The `ground-station` program's commands and flags (interfaces §1, §2): one
//! definition, which the configuration file and the `VIBROBOT_*` variables are layered
//! through. What each command does lives in the program (`src/bin/ground-station/`).

use clap::{Args, Parser, Subcommand};
use fleet_link::ZenohArgs;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "ground-station",
    version,
    about = "Teleoperation of vibration-propelled robots: REST/WebSocket API over the fleet's Zenoh network",
    after_help = "Every flag is also a key of --config FILE.toml (dashes as underscores; top level or\nin a table named after the command) and a VIBROBOT_* variable; flags win over\nvariables, variables over the file.\n\nStart here:\n  ground-station demo            # station + one simulated robot, all on this machine"
)]
pub struct Cli {
    /// TOML file whose keys mirror the command's flags
    #[arg(long, global = true, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    #[command(subcommand)]
    pub command: Cmd,
}

#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// Serve the REST/WebSocket API for the robots on the Zenoh network
    Serve(ServeArgs),
    /// `serve` plus N simulated robot agents in this process, all on loopback
    #[cfg(feature = "demo")]
    Demo {
        #[command(flatten)]
        serve: ServeArgs,
        /// How many simulated robots [default: 1]
        #[arg(long, value_name = "N")]
        robots: Option<usize>,
    },
    /// Republish an archived mission's states and events on Zenoh under NS/replay (never commandable)
    Replay(ReplayArgs),
    /// Summarise an archived mission: distance, speeds, frequencies, force, back-slip, failsafes
    Report {
        /// The mission file (MCAP) to summarise
        #[arg(value_name = "MISSION.mcap")]
        file: PathBuf,
        /// Also plot speed, drive frequency and stroke over time (first robot, or --robot)
        #[arg(long, value_name = "OUT.png")]
        plot: Option<PathBuf>,
        /// Report (and plot) only this robot
        #[arg(long, value_name = "ID")]
        robot: Option<String>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Run a bare Zenoh router for a site; robots and stations join it with --mode client
    Router(RouterArgs),
    /// Drive and watch a robot from the keyboard, in this terminal (keys as teleop_twist_keyboard)
    Teleop(TeleopArgs),
    /// Print the API's OpenAPI 3.1 document (as GET /api/v1/openapi.json serves it)
    Openapi,
    /// Print the Zenoh `access_control` section a fleet ACL file stands for (for zenohd)
    Acl {
        /// The fleet ACL file (TOML; docs/deployment.md)
        #[arg(value_name = "ACL.toml")]
        file: PathBuf,
    },
    /// Make a truncated mission file whole and indexed (exit 0 nothing lost, 3 some lost, 1 nothing recoverable)
    Recover {
        /// The mission file (MCAP) to repair; it is left as it is
        #[arg(value_name = "MISSION.mcap")]
        file: PathBuf,
        /// Where to write the repaired file [default: MISSION.recovered.mcap, beside it]
        #[arg(short = 'o', long = "output", value_name = "OUT.mcap")]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Default, Args)]
pub struct ServeArgs {
    /// Address of the HTTP API [default: 127.0.0.1:8080]
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<SocketAddr>,
    /// Where missions and the generated token live [default: ./missions]
    #[arg(long, value_name = "DIR")]
    pub archive_dir: Option<PathBuf>,
    /// File holding the API token (required when --bind is not loopback)
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// With --mode router: the fleet access-control file this station's router enforces
    #[arg(long, value_name = "FLEET-ACL.toml")]
    pub acl: Option<PathBuf>,
    /// File holding a second token that may only watch: GET routes and WebSocket feeds
    #[arg(long, value_name = "FILE")]
    pub viewer_token_file: Option<PathBuf>,
    /// Serve HTTPS with this PEM certificate (chain); needs --tls-key
    #[arg(long, value_name = "CERT.pem")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert
    #[arg(long, value_name = "KEY.pem")]
    pub tls_key: Option<PathBuf>,
    /// Web origin, besides the station's own, whose pages may open WebSockets (repeatable)
    #[arg(long, value_name = "ORIGIN")]
    pub allow_origin: Vec<String>,
    /// This station's id on the network [default: "gs-" and 8 random hex digits]
    #[arg(long, value_name = "ID")]
    pub station_id: Option<String>,
    /// Continue a mission in a new file after this many MB of messages
    #[arg(long, value_name = "MB")]
    pub split_size_mb: Option<f64>,
    /// Continue a mission in a new file after this many seconds
    #[arg(long, value_name = "S")]
    pub split_duration_s: Option<f64>,
    /// Keep the archive's complete missions within this many GB: when a mission file starts, the oldest are deleted until the rest fit (the file being recorded comes on top) [default: nothing is deleted]
    #[arg(long, value_name = "GB")]
    pub archive_max_gb: Option<f64>,
    /// What to call the mission recorded from start (its file names carry it; POST /missions {"label"} names the next): ASCII letters, digits, - and _
    #[arg(long, value_name = "LABEL")]
    pub mission_label: Option<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

#[derive(Debug, Clone, Default, Args)]
pub struct TeleopArgs {
    /// The station's API: http://HOST:PORT or https://HOST:PORT [default: http://127.0.0.1:8080]
    #[arg(long, value_name = "URL")]
    pub url: Option<String>,
    /// File holding the API token (a viewer token watches only) [default: missions/.token]
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// The robot to start with [default: the first the station shows]
    #[arg(long, value_name = "ID")]
    pub robot: Option<String>,
    /// Keep driving after a drive key until k or space (no deadman)
    #[arg(long)]
    pub latch: bool,
    /// Stop the robot when no drive key came for this long [default: 500]
    #[arg(long, value_name = "MS")]
    pub deadman_ms: Option<u64>,
    /// PEM of the CA that signed an https station's certificate
    #[arg(long, value_name = "CA.pem")]
    pub ca_file: Option<PathBuf>,
}

#[derive(Debug, Clone, Default, Args)]
pub struct RouterArgs {
    /// Fleet access-control file: who may command, watch, or publish as which robot
    #[arg(long, value_name = "FLEET-ACL.toml")]
    pub acl: Option<PathBuf>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The mission file (MCAP) to republish
    #[arg(value_name = "MISSION.mcap")]
    pub file: PathBuf,
    /// Playback speed: 2 is twice as fast as recorded
    #[arg(long, value_name = "R", default_value_t = 1.0)]
    pub rate: f64,
    /// Start again at the end, until Ctrl-C
    #[arg(long = "loop")]
    pub looped: bool,
    /// Skip this much of the mission
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub start_offset_s: f64,
    /// Replay only this robot
    #[arg(long, value_name = "ID")]
    pub robot: Option<String>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

cli_support::audit_program_test!(
    <Cli as clap::CommandFactory>::command(),
    include_str!("../../docs/interfaces.md")
);
