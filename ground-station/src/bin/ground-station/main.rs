//! `ground-station`: serve the fleet API, run the demo, a site router, or the archive
//! tools. See `ground-station --help`. Each command lives in its own module.

mod archive_tools;
mod demo;
mod router;
mod serve;

use clap::{Parser, Subcommand};
use serve::ServeArgs;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "ground-station",
    version,
    about = "Teleoperation of vibration-propelled robots: REST/WebSocket API over the fleet's Zenoh network",
    after_help = "Every flag is also a key of --config FILE.toml (dashes as underscores; top level or\nin a table named after the command) and a VIBROBOT_* variable; flags win over\nvariables, variables over the file.\n\nStart here:\n  ground-station demo            # station + one simulated robot, all on this machine"
)]
struct Cli {
    /// TOML file whose keys mirror the command's flags
    #[arg(long, global = true, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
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
    Replay(archive_tools::ReplayArgs),
    /// Summarise an archived mission: distance, speeds, frequencies, force, back-slip, failsafes
    Report {
        file: PathBuf,
        /// Also plot speed, drive frequency and stroke over time (first robot, or --robot)
        #[arg(long, value_name = "OUT.png")]
        plot: Option<PathBuf>,
        /// Which robot to plot
        #[arg(long, value_name = "ID")]
        robot: Option<String>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Run a bare Zenoh router for a site; robots and stations join it with --mode client
    Router(router::RouterArgs),
    /// Print the Zenoh `access_control` section a fleet ACL file stands for (for zenohd)
    Acl { file: PathBuf },
    /// Make a truncated mission file whole and indexed (exit 0 nothing lost, 3 some lost, 1 nothing recoverable)
    Recover {
        file: PathBuf,
        /// Where to write the repaired file [default: FILE.recovered.mcap]
        #[arg(short = 'o', long = "output", value_name = "OUT.mcap")]
        output: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli: Cli = match cli_support::parse_or_exit("ground-station") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let logging = cli_support::init_tracing;
    // The offline tools print their own results and keep stderr for one-line errors.
    match cli.command {
        Cmd::Recover { file, output } => archive_tools::recover_command(&file, output.as_deref()),
        Cmd::Report {
            file,
            plot,
            robot,
            json,
        } => archive_tools::report_command(&file, plot.as_deref(), robot.as_deref(), json),
        Cmd::Acl { file } => router::acl_command(&file),
        Cmd::Replay(args) => {
            logging();
            archive_tools::replay_command(args)
        }
        Cmd::Router(args) => {
            logging();
            router::command(args)
        }
        Cmd::Serve(args) => {
            logging();
            serve::command(args, None)
        }
        #[cfg(feature = "demo")]
        Cmd::Demo { serve, robots } => {
            logging();
            serve::command(serve, Some(robots))
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// The only test of this program's own binary: it sets process environment variables.
    #[test]
    fn every_flag_is_a_config_key_and_a_variable_and_documented() {
        let doc = include_str!("../../../../docs/interfaces.md");
        match cli_support::audit::check_program(super::Cli::command(), doc) {
            Ok(settings) => assert!(!settings.is_empty()),
            Err(problem) => panic!("{problem}"),
        }
    }
}
