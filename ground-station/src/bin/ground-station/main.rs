//! `ground-station`: serve the fleet API, run the demo, a site router, or the archive
//! tools. See `ground-station --help`. Each command lives in its own module.

mod archive_tools;
mod demo;
mod router;
mod serve;
mod teleop;

use ground_station::cli::{Cli, Cmd};
use std::process::ExitCode;

/// mimalloc rather than glibc's malloc: every state's JSON is allocated by the ingest
/// thread and freed by the archive writer or a client's task, and glibc's arenas made
/// those cross-thread frees 7 % of the station at 50,000 states a second.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli: Cli = match cli_support::parse_or_exit("ground-station") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    // Where it is started, held to the end of the command: its drop writes the last
    // queued log lines.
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
        Cmd::Teleop(args) => teleop::command(args),
        Cmd::Openapi => {
            cli_support::outln!("{}", ground_station::api::openapi::document_json());
            ExitCode::SUCCESS
        }
        Cmd::Replay(args) => {
            let _logs = logging();
            archive_tools::replay_command(args)
        }
        Cmd::Router(args) => {
            let _logs = logging();
            router::command(args)
        }
        Cmd::Serve(args) => {
            let _logs = logging();
            serve::command(args, None)
        }
        #[cfg(feature = "demo")]
        Cmd::Demo { serve, robots } => {
            let _logs = logging();
            serve::command(serve, Some(robots))
        }
    }
}
