//! The audit on a small command (its own test binary: it sets environment variables).
#![allow(clippy::unwrap_used)]

use clap::{CommandFactory, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(name = "prog")]
struct Cli {
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    Run {
        #[arg(long)]
        rate_hz: Option<f64>,
        #[arg(long)]
        token_file: Option<PathBuf>,
        #[arg(long)]
        peer: Vec<String>,
        #[arg(long)]
        quiet: bool,
        #[arg(long, value_enum)]
        mode: Option<Mode>,
    },
    Other {
        #[arg(long)]
        only_here: Option<u32>,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Mode {
    Fast,
    Slow,
}

#[test]
fn the_audit_finds_every_setting_and_refuses_a_command_without_config() {
    let dir = tempfile::tempdir().unwrap();
    let found = cli_support::audit::every_setting(Cli::command(), dir.path()).unwrap();
    let names: Vec<&str> = found.iter().map(|s| s.env.as_str()).collect();
    assert!(names.contains(&"VIBROBOT_RATE_HZ"), "{names:?}");
    assert!(names.contains(&"VIBROBOT_ONLY_HERE"), "{names:?}");
    assert_eq!(found.len(), 6, "{found:?}");
    #[derive(Debug, Parser)]
    #[command(name = "bare")]
    struct Bare {
        #[arg(long)]
        x: Option<u8>,
    }
    let error = cli_support::audit::every_setting(Bare::command(), dir.path()).unwrap_err();
    assert!(error.contains("has no --config"), "{error}");
}
