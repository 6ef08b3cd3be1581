//! The four layers, in order, on a small command of the programs' shape.
#![allow(clippy::unwrap_used)]

use clap::{Args, Parser, Subcommand};
use cli_support::exit::parse_from;
use cli_support::layered::LayerError;
use std::ffi::OsString;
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
    Run(RunArgs),
    Other {
        #[arg(long)]
        only_here: Option<u32>,
    },
}

#[derive(Debug, Args)]
struct RunArgs {
    #[arg(long)]
    rate_hz: Option<f64>,
    #[arg(long)]
    name: Option<String>,
    #[arg(long)]
    token_file: Option<PathBuf>,
    #[arg(long)]
    peer: Vec<String>,
    #[arg(long)]
    quiet: bool,
    #[arg(long)]
    layer_order: Option<String>,
    #[arg(long)]
    env_list: Vec<String>,
}

fn run(argv: &[&str]) -> Result<RunArgs, LayerError> {
    let argv: Vec<OsString> = argv.iter().map(OsString::from).collect();
    match parse_from::<Cli>(&argv)?.command {
        Cmd::Run(args) => Ok(args),
        Cmd::Other { .. } => panic!("ran the other command"),
    }
}

fn config(text: &str) -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("prog.toml");
    std::fs::write(&path, text).unwrap();
    (dir, format!("--config={}", path.display()))
}

#[test]
fn file_values_fill_what_flags_leave() {
    let (dir, flag) = config(
        "rate_hz = 20\nname = \"from-file\"\ntoken_file = \"secrets/token\"\npeer = [\"a\", \"b\"]\nquiet = true\n",
    );
    let args = run(&["prog", "run", &flag, "--name", "from-flag"]).unwrap();
    assert_eq!(args.rate_hz, Some(20.0));
    assert_eq!(args.name.as_deref(), Some("from-flag"));
    assert_eq!(args.token_file, Some(dir.path().join("secrets/token")));
    assert_eq!(args.peer, ["a", "b"]);
    assert!(args.quiet);
}

#[test]
fn the_subcommand_table_applies_and_other_tables_are_left_alone() {
    let (_dir, flag) = config("rate_hz = 1\n[run]\nrate_hz = 2\n[other]\nonly_here = 3\n");
    assert_eq!(run(&["prog", "run", &flag]).unwrap().rate_hz, Some(2.0));
}

#[test]
fn environment_beats_the_file_and_flags_beat_both() {
    let (_dir, flag) = config("layer_order = \"file\"\n");
    std::env::set_var("VIBROBOT_LAYER_ORDER", "env");
    let from_env = run(&["prog", "run", &flag]).map(|a| a.layer_order);
    let from_flag = run(&["prog", "run", &flag, "--layer-order", "flag"]).map(|a| a.layer_order);
    std::env::remove_var("VIBROBOT_LAYER_ORDER");
    let from_file = run(&["prog", "run", &flag]).map(|a| a.layer_order);
    assert_eq!(from_env.unwrap().as_deref(), Some("env"));
    assert_eq!(from_flag.unwrap().as_deref(), Some("flag"));
    assert_eq!(from_file.unwrap().as_deref(), Some("file"));
}

#[test]
fn a_list_variable_is_comma_separated() {
    std::env::set_var("VIBROBOT_ENV_LIST", "tcp/a:1,tcp/b:2");
    let args = run(&["prog", "run"]);
    std::env::remove_var("VIBROBOT_ENV_LIST");
    assert_eq!(args.unwrap().env_list, ["tcp/a:1", "tcp/b:2"]);
}

#[test]
fn an_unknown_key_names_the_key_its_line_and_the_file() {
    let (dir, flag) = config("rate_hz = 1\n\n# a comment\nrate_hs = 2\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    let file = dir.path().join("prog.toml");
    assert!(error.contains(&file.display().to_string()), "{error}");
    assert!(error.contains("line 4"), "{error}");
    assert!(error.contains("`rate_hs`"), "{error}");
    assert!(error.contains("rate_hz"), "lists the known keys: {error}");
    // A key of another subcommand, at the top level, is not one of this one's.
    let (_dir, flag) = config("only_here = 3\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    assert!(error.contains("`only_here`"), "{error}");
}

#[test]
fn a_bad_value_in_the_file_is_checked_as_the_flag_and_blamed_on_the_key() {
    let (_dir, flag) = config("name = \"ok\"\nrate_hz = \"fast\"\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    assert!(error.contains("line 2"), "{error}");
    assert!(error.contains("`rate_hz`"), "{error}");
    assert!(error.contains("fast"), "{error}");
    let (_dir, flag) = config("quiet = \"yes\"\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    assert!(error.contains("`quiet` must be true or false"), "{error}");
    let (_dir, flag) = config("name = [\"a\", \"b\"]\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    assert!(error.contains("not a list"), "{error}");
}

#[test]
fn a_broken_or_missing_file_is_one_error_naming_it() {
    let (_dir, flag) = config("rate_hz = = 1\n");
    let error = run(&["prog", "run", &flag]).unwrap_err().to_string();
    assert!(
        error.contains("prog.toml") && error.contains("line 1"),
        "{error}"
    );
    assert!(!error.contains('\n'), "{error}");
    let error = run(&["prog", "run", "--config", "/nonexistent/prog.toml"])
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("cannot read config file /nonexistent/prog.toml"),
        "{error}"
    );
}

#[test]
fn help_is_the_real_commands_not_the_relaxed_first_reading() {
    #[derive(Debug, Parser)]
    #[command(name = "tool")]
    struct Tool {
        file: PathBuf,
        #[arg(long)]
        config: Option<PathBuf>,
    }
    let argv: Vec<OsString> = ["tool", "--help"].iter().map(OsString::from).collect();
    let LayerError::Flags(help) = parse_from::<Tool>(&argv).unwrap_err() else {
        panic!("not clap's help")
    };
    assert_eq!(help.kind(), clap::error::ErrorKind::DisplayHelp);
    // The usage says what is required, as the real command does.
    let usage = help.to_string();
    assert!(usage.contains("<FILE>"), "{usage}");
    let argv: Vec<OsString> = ["tool"].iter().map(OsString::from).collect();
    let LayerError::Flags(missing) = parse_from::<Tool>(&argv).unwrap_err() else {
        panic!("not clap's error")
    };
    assert_eq!(
        missing.kind(),
        clap::error::ErrorKind::MissingRequiredArgument
    );
}
