//! Proof, for a program's tests, that every flag is also a config key and a variable.
//!
//! [`every_setting`] walks a clap command definition. For each flag of each runnable
//! subcommand it finds a value the flag accepts, then sets that value once as a key in a
//! `--config` file and once in the flag's `VIBROBOT_*` variable, and checks the parsed
//! matches carry it exactly as the flag would. It sets `VIBROBOT_*` process environment
//! variables: call it where no other test of the same binary parses a command line.

use crate::layered::{self, config_key, env_name, CONFIG_FLAG};
use clap::builder::ValueHint;
use clap::{Arg, ArgAction, ArgMatches, Command};
use std::ffi::OsString;
use std::path::Path;

/// One flag and the names it has in the other layers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Setting {
    /// `ground-station serve`
    pub command: String,
    /// `--telemetry-hz`
    pub flag: String,
    /// `telemetry_hz`
    pub key: String,
    /// `VIBROBOT_TELEMETRY_HZ`
    pub env: String,
}

/// Values tried, in order, on a flag that lists no possible values.
const CANDIDATES: &[&str] = &["1", "2.5", "127.0.0.1:1", "tcp/127.0.0.1:1", "r1", "-0.5,2"];

/// Every setting of `command`, each proven to be read from a config file and from its
/// variable; the first that is not is the error.
pub fn every_setting(original: Command, scratch: &Path) -> Result<Vec<Setting>, String> {
    let original = layered::relaxed(original);
    let command = layered::with_env(original.clone());
    let mut built = command.clone();
    built.build();
    let mut found = Vec::new();
    for path in leaves(&built, Vec::new()) {
        let leaf = find(&built, &path);
        let settings: Vec<&Arg> = layered::settings(leaf).collect();
        if !settings.iter().any(|arg| arg.get_id() == CONFIG_FLAG) {
            return Err(format!("`{}` has no --config", describe(&built, &path)));
        }
        for arg in settings.into_iter().filter(|a| a.get_id() != CONFIG_FLAG) {
            found.push(check(&original, &built, &path, arg, scratch)?);
        }
    }
    Ok(found)
}

fn check(
    original: &Command,
    built: &Command,
    path: &[String],
    arg: &Arg,
    scratch: &Path,
) -> Result<Setting, String> {
    let command = &layered::with_env(original.clone());
    let long = arg.get_long().unwrap_or_default();
    let name = format!("--{long} of `{}`", describe(built, path));
    let is_flag = matches!(arg.get_action(), ArgAction::SetTrue);
    let sample = if is_flag {
        "true".to_owned()
    } else {
        sample(command, path, arg).ok_or_else(|| format!("{name}: no sample value accepted"))?
    };
    let expected_from_file = match arg.get_value_hint() {
        ValueHint::AnyPath | ValueHint::FilePath | ValueHint::DirPath => {
            scratch.join(&sample).into_os_string()
        }
        _ => OsString::from(&sample),
    };

    // As a key in a config file.
    let file = scratch.join("layered.toml");
    let literal = toml_literal(&sample, matches!(arg.get_action(), ArgAction::Append));
    std::fs::write(&file, format!("{} = {literal}\n", config_key(long)))
        .map_err(|e| format!("writing {}: {e}", file.display()))?;
    let mut argv = argv_for(path);
    argv.push(format!("--{CONFIG_FLAG}={}", file.display()).into());
    let matches = layered::matches_from(command, &argv)
        .map_err(|e| format!("{name} from a config file: {e}"))?;
    expect(&matches, path, arg, is_flag, &expected_from_file)
        .map_err(|e| format!("{name} from a config file: {e}"))?;

    // In its variable (which clap reads when the command is built).
    let variable = env_name(long);
    std::env::set_var(&variable, &sample);
    let command = layered::with_env(original.clone());
    let parsed = layered::matches_from(&command, &argv_for(path));
    std::env::remove_var(&variable);
    let matches = parsed.map_err(|e| format!("{name} from {variable}: {e}"))?;
    expect(
        &matches,
        path,
        arg,
        is_flag,
        OsString::from(&sample).as_os_str(),
    )
    .map_err(|e| format!("{name} from {variable}: {e}"))?;

    Ok(Setting {
        command: describe(built, path),
        flag: format!("--{long}"),
        key: config_key(long),
        env: variable,
    })
}

fn expect(
    matches: &ArgMatches,
    path: &[String],
    arg: &Arg,
    is_flag: bool,
    expected: &std::ffi::OsStr,
) -> Result<(), String> {
    let mut matches = matches;
    for name in path {
        matches = matches
            .subcommand_matches(name)
            .ok_or_else(|| format!("subcommand {name} not run"))?;
    }
    let id = arg.get_id().as_str();
    if is_flag {
        return match matches.get_flag(id) {
            true => Ok(()),
            false => Err("the flag stayed off".to_owned()),
        };
    }
    let got: Vec<&std::ffi::OsStr> = matches
        .get_raw(id)
        .map(|values| values.collect())
        .unwrap_or_default();
    if got == [expected] {
        Ok(())
    } else {
        Err(format!("got {got:?}, expected {expected:?}"))
    }
}

/// The first value the flag accepts on the command line.
fn sample(command: &Command, path: &[String], arg: &Arg) -> Option<String> {
    let long = arg.get_long()?;
    let possible: Vec<String> = arg
        .get_possible_values()
        .iter()
        .map(|value| value.get_name().to_owned())
        .collect();
    let candidates = possible
        .into_iter()
        .chain(CANDIDATES.iter().map(|c| (*c).to_owned()));
    candidates.into_iter().find(|candidate| {
        let mut argv = argv_for(path);
        argv.push(format!("--{long}={candidate}").into());
        command.clone().try_get_matches_from(argv).is_ok()
    })
}

fn toml_literal(sample: &str, list: bool) -> String {
    let scalar =
        if sample == "true" || sample.parse::<i64>().is_ok() || sample.parse::<f64>().is_ok() {
            sample.to_owned()
        } else {
            format!("{sample:?}")
        };
    if list {
        format!("[{scalar}]")
    } else {
        scalar
    }
}

fn argv_for(path: &[String]) -> Vec<OsString> {
    std::iter::once(OsString::from("program"))
        .chain(path.iter().map(OsString::from))
        .collect()
}

/// The paths of the subcommands that run (have no subcommands of their own).
fn leaves(command: &Command, path: Vec<String>) -> Vec<Vec<String>> {
    if !command.has_subcommands() {
        return vec![path];
    }
    command
        .get_subcommands()
        .filter(|sub| sub.get_name() != "help")
        .flat_map(|sub| {
            let mut path = path.clone();
            path.push(sub.get_name().to_owned());
            leaves(sub, path)
        })
        .collect()
}

fn find<'a>(command: &'a Command, path: &[String]) -> &'a Command {
    path.iter().fold(command, |command, name| {
        command.find_subcommand(name).unwrap_or(command)
    })
}

fn describe(command: &Command, path: &[String]) -> String {
    std::iter::once(command.get_name())
        .chain(path.iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The settings `doc` (the interfaces document) does not name by their variable.
pub fn undocumented<'a>(settings: &'a [Setting], doc: &str) -> Vec<&'a str> {
    settings
        .iter()
        .map(|setting| setting.env.as_str())
        .filter(|env| !doc.contains(&format!("`{env}`")))
        .collect()
}

/// The settings as the rows of a Markdown table: command, flag, key, variable.
pub fn markdown_rows(settings: &[Setting]) -> String {
    settings
        .iter()
        .map(|s| {
            format!(
                "| {} | `{}` | `{}` | `{}` |\n",
                s.command, s.flag, s.key, s.env
            )
        })
        .collect()
}

/// What a program's own test asks: every setting of `command` layered
/// ([`every_setting`]) and named in `doc`, the interfaces document. The error lists what
/// is wrong, with the table rows the document should hold.
pub fn check_program(command: Command, doc: &str) -> Result<Vec<Setting>, String> {
    let scratch = std::env::temp_dir().join(format!(
        "vibrobot-audit-{}-{}",
        command.get_name(),
        std::process::id()
    ));
    std::fs::create_dir_all(&scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
    let found = every_setting(command, &scratch);
    let _ = std::fs::remove_dir_all(&scratch);
    let settings = found?;
    let missing = undocumented(&settings, doc);
    if missing.is_empty() {
        Ok(settings)
    } else {
        Err(format!(
            "docs/interfaces.md does not name {missing:?}; the rows:\n{}",
            markdown_rows(&settings)
        ))
    }
}

/// How long [`run`] lets a program take: one that took its bad input and ran (a network
/// program retrying for ever) is killed, and its test fails instead of hanging.
pub const RUN_LIMIT: std::time::Duration = std::time::Duration::from_secs(20);

/// Runs `program` with `args` and the extra variables `env`: a program's own tests. A
/// program still running after [`RUN_LIMIT`] is killed (its status then has no code).
pub fn run(
    program: &Path,
    args: &[&str],
    env: &[(&str, &str)],
) -> std::io::Result<std::process::Output> {
    use std::io::Read;
    use std::process::Stdio;
    let mut command = std::process::Command::new(program);
    command.args(args).stdin(Stdio::null());
    command.stdout(Stdio::piped()).stderr(Stdio::piped());
    for (name, value) in env {
        command.env(name, value);
    }
    let mut child = command.spawn()?;
    // Drained on their own threads: a full pipe would stall the program.
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut pipe) = pipe {
                let _ = pipe.read_to_end(&mut bytes);
            }
            bytes
        })
    };
    let stdout = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let stderr = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let status = wait_at_most_the_run_limit(&mut child)?;
    Ok(std::process::Output {
        status,
        stdout: stdout.join().unwrap_or_default(),
        stderr: stderr.join().unwrap_or_default(),
    })
}

/// `child`'s exit status, killed first when it runs past [`RUN_LIMIT`].
fn wait_at_most_the_run_limit(
    child: &mut std::process::Child,
) -> std::io::Result<std::process::ExitStatus> {
    let deadline = std::time::Instant::now() + RUN_LIMIT;
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if std::time::Instant::now() > deadline {
            child.kill()?;
            return child.wait();
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Runs `program` with `args` as `program ARGS | true` does: its standard output a pipe
/// whose reader has gone before it starts, so that every write to it fails. Its exit
/// status and stderr (the program is killed after [`RUN_LIMIT`]).
pub fn run_with_its_reader_gone(
    program: &Path,
    args: &[&str],
) -> std::io::Result<(std::process::ExitStatus, String)> {
    use std::io::Read;
    // A pipe's writing end whose reader has gone: the stdin of a `true` that has ended
    // (std's own pipe() needs a newer Rust than the workspace's).
    let mut reader = std::process::Command::new("true")
        .stdin(std::process::Stdio::piped())
        .spawn()?;
    let writer = reader.stdin.take();
    reader.wait()?;
    let writer = writer.ok_or_else(|| std::io::Error::other("no pipe to `true`"))?;
    let mut child = std::process::Command::new(program)
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .spawn()?;
    let mut stderr = child.stderr.take();
    let drained = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(pipe) = stderr.as_mut() {
            let _ = pipe.read_to_string(&mut text);
        }
        text
    });
    let status = wait_at_most_the_run_limit(&mut child)?;
    Ok((status, drained.join().unwrap_or_default()))
}

/// The stderr of a run that must have failed as bad input: exit code 2, one line.
pub fn one_line_error(output: &std::process::Output) -> Result<String, String> {
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    if output.status.code() != Some(2) {
        return Err(format!("exit {:?}, not 2: {stderr}", output.status.code()));
    }
    match stderr.trim_end().lines().count() {
        1 => Ok(stderr),
        _ => Err(format!("not one line: {stderr}")),
    }
}

/// [`check_program`] as a test assertion: panics with what is wrong.
#[allow(clippy::panic)]
pub fn assert_program(command: Command, doc: &str) {
    match check_program(command, doc) {
        Ok(settings) => assert!(!settings.is_empty(), "a program without settings"),
        Err(problem) => panic!("{problem}"),
    }
}

/// A program's audit test: `every_flag_is_a_config_key_and_a_variable_and_documented`,
/// over its clap command and the interfaces document (it sets `VIBROBOT_*` variables:
/// no other test of the same binary may parse a command line).
#[macro_export]
macro_rules! audit_program_test {
    ($command:expr, $doc:expr) => {
        #[cfg(test)]
        #[test]
        fn every_flag_is_a_config_key_and_a_variable_and_documented() {
            $crate::audit::assert_program($command, $doc);
        }
    };
}
