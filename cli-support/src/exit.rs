//! How a program meets its command line: `--help` and `--version` print and exit 0, a
//! mistake (in a flag, a variable or the config file) prints one line and exits 2.

use crate::layered::{self, LayerError};
use crate::origins::{self, Origins};
use std::ffi::OsString;
use std::process::ExitCode;

/// Parses the command line of the process, layered over its `VIBROBOT_*` environment
/// and `--config` file (see [`layered`]).
/// Where each value came from is kept for [`crate::blamed`], which the program's own
/// checks use to say the file line or the variable at fault.
pub fn parse_or_exit<T: clap::Parser>(program: &str) -> Result<T, ExitCode> {
    let argv: Vec<OsString> = std::env::args_os().collect();
    let (parsed, origins) = parse_with_origins(&argv).map_err(|error| report(program, &error))?;
    origins::remember(origins);
    Ok(parsed)
}

/// Parses `argv` with the process's environment: what [`parse_or_exit`] does, for tests.
pub fn parse_from<T: clap::Parser>(argv: &[OsString]) -> Result<T, LayerError> {
    Ok(parse_with_origins(argv)?.0)
}

/// [`parse_from`], and where each setting's value came from.
pub fn parse_with_origins<T: clap::Parser>(argv: &[OsString]) -> Result<(T, Origins), LayerError> {
    let command = layered::with_env(layered::negative_numbers_allowed(T::command()));
    let (matches, origins) = layered::matches_and_origins(&command, argv)?;
    Ok((T::from_arg_matches(&matches)?, origins))
}

/// Prints `error` as the program's one line (or the help it is) and gives the exit code.
fn report(program: &str, error: &LayerError) -> ExitCode {
    match error {
        LayerError::Flags(e) if !e.use_stderr() => {
            let _ = e.print();
            ExitCode::SUCCESS
        }
        LayerError::Flags(e) => {
            eprintln!(
                "{program}: error: {} (see {program} --help)",
                layered::first_line(e)
            );
            ExitCode::from(2)
        }
        other => {
            eprintln!("{program}: error: {other}");
            ExitCode::from(2)
        }
    }
}
