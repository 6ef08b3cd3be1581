//! A bad value in a `VIBROBOT_*` variable is said as the variable's. Its own test
//! program: the variable is the process's, and a bad one would fail every other parse
//! running beside it.
#![allow(clippy::unwrap_used)]

use clap::Parser;
use cli_support::exit::parse_from;
use cli_support::layered::LayerError;
use std::ffi::OsString;

#[derive(Debug, Parser)]
#[command(name = "prog")]
struct Cli {
    #[arg(long, short = 'r')]
    env_rate: Option<f64>,
}

fn run(argv: &[&str]) -> Result<Option<f64>, LayerError> {
    let argv: Vec<OsString> = argv.iter().map(OsString::from).collect();
    Ok(parse_from::<Cli>(&argv)?.env_rate)
}

#[test]
fn a_bad_value_from_a_variable_is_blamed_on_the_variable_and_from_a_flag_on_the_flag() {
    std::env::set_var("VIBROBOT_ENV_RATE", "fast");
    let from_variable = run(&["prog"]);
    let from_flags = [
        run(&["prog", "--env-rate", "slow"]),
        run(&["prog", "--env-rate=slow"]),
        run(&["prog", "-r", "slow"]),
    ];
    std::env::remove_var("VIBROBOT_ENV_RATE");
    let error = from_variable.unwrap_err();
    assert!(
        matches!(&error, LayerError::BadVariable { variable, .. } if variable == "VIBROBOT_ENV_RATE"),
        "{error:?}"
    );
    let said = error.to_string();
    assert!(
        said.starts_with("environment variable VIBROBOT_ENV_RATE: "),
        "{said}"
    );
    assert!(said.contains("'fast'"), "{said}");
    for from_flag in from_flags {
        let error = from_flag.unwrap_err();
        assert!(matches!(&error, LayerError::Flags(_)), "{error:?}");
        assert!(error.to_string().contains("'slow'"), "{error}");
    }
}
