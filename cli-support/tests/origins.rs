//! Where each value came from, for the programs' own checks to blame (flag, variable,
//! file line). Its own test program: it sets a `VIBROBOT_*` variable of the process.
#![allow(clippy::unwrap_used)]

use clap::{Args, Parser, Subcommand};
use cli_support::exit::parse_with_origins;
use cli_support::origins::{Origin, Origins};
use std::ffi::OsString;

#[derive(Debug, Parser)]
#[command(name = "prog")]
struct Cli {
    #[arg(long, global = true)]
    config: Option<std::path::PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    Run(RunArgs),
}

#[derive(Debug, Args)]
struct RunArgs {
    #[arg(long)]
    origin_typed: Option<f64>,
    #[arg(long)]
    origin_variable: Option<f64>,
    #[arg(long)]
    origin_file: Option<f64>,
    #[arg(long)]
    origin_table: Option<f64>,
    #[arg(long, default_value_t = 1.0)]
    origin_default: f64,
}

fn origins(argv: &[&str]) -> Origins {
    let argv: Vec<OsString> = argv.iter().map(OsString::from).collect();
    parse_with_origins::<Cli>(&argv).unwrap().1
}

#[test]
fn each_value_is_traced_to_the_flag_the_variable_or_the_file_line_it_came_from() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("prog.toml");
    std::fs::write(
        &file,
        "origin_file = 2\norigin_typed = 9\norigin_variable = 9\n\n[run]\norigin_table = 3\n",
    )
    .unwrap();
    let config = format!("--config={}", file.display());
    std::env::set_var("VIBROBOT_ORIGIN_VARIABLE", "5");
    let found = origins(&["prog", "run", &config, "--origin-typed", "4"]);
    let without_file = origins(&["prog", "run"]);
    std::env::remove_var("VIBROBOT_ORIGIN_VARIABLE");

    assert_eq!(found.of("origin-typed"), Some(&Origin::CommandLine));
    assert_eq!(
        found.of("origin-variable"),
        Some(&Origin::Variable("VIBROBOT_ORIGIN_VARIABLE".into()))
    );
    let in_file = |line: usize, key: &str| Origin::File {
        path: file.clone(),
        line,
        key: key.into(),
    };
    assert_eq!(found.of("origin-file"), Some(&in_file(1, "origin_file")));
    assert_eq!(found.of("origin-table"), Some(&in_file(6, "origin_table")));
    assert_eq!(found.of("origin-default"), None);
    assert_eq!(
        found.blame("--origin-file must be below 1, got 2"),
        format!(
            "config file {}, line 1: key `origin_file` must be below 1, got 2",
            file.display()
        )
    );
    assert_eq!(
        without_file.of("origin-variable"),
        Some(&Origin::Variable("VIBROBOT_ORIGIN_VARIABLE".into()))
    );
    assert_eq!(without_file.of("origin-file"), None);
}
