//! One configuration in four layers: defaults < `--config FILE.toml` < `VIBROBOT_*`
//! environment < flags.
//!
//! There is one definition of every setting, the program's clap command, and one parser,
//! clap's. The environment layer is clap's own (`VIBROBOT_` + the flag's long name in
//! capitals, dashes as underscores). The file layer turns each key of the file that no
//! flag and no variable has set into the flag it mirrors, and parses the command line
//! again: a value in a file passes exactly the checks a flag does, and no setting can be
//! forgotten by a merge. Paths in a file are relative to the file's folder.
//!
//! A file's keys are the long flags with dashes as underscores. Top-level keys and those
//! of a table named after the subcommand apply to the subcommand being run; tables named
//! after other subcommands are left to them. Any other key is an error naming the key,
//! its line and the file.

use crate::origins::{Origin, Origins};
use clap::builder::ValueHint;
use clap::error::{ContextKind, ContextValue};
use clap::parser::ValueSource;
use clap::{Arg, ArgAction, ArgMatches, Command};
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The prefix of every environment variable a vibrobot program reads.
pub const ENV_PREFIX: &str = "VIBROBOT_";

/// The id of the flag that names the config file.
pub const CONFIG_FLAG: &str = "config";

/// A configuration that cannot be used. Clap's own errors (including `--help` and
/// `--version`, which are not mistakes) come through as [`LayerError::Flags`].
#[derive(Debug, thiserror::Error)]
pub enum LayerError {
    #[error(transparent)]
    Flags(#[from] clap::Error),
    #[error("cannot read config file {}: {reason}", path.display())]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("config file {}: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("config file {}, line {line}: unknown key `{key}`; the keys of `{command}` are {known}", path.display())]
    UnknownKey {
        path: PathBuf,
        line: usize,
        key: String,
        command: String,
        known: String,
    },
    #[error("config file {}, line {line}: key `{key}` {problem}", path.display())]
    BadValue {
        path: PathBuf,
        line: usize,
        key: String,
        problem: String,
    },
    #[error("environment variable {variable}: {problem}")]
    BadVariable { variable: String, problem: String },
}

/// The config-file key of a long flag: `--telemetry-hz` is `telemetry_hz`.
pub fn config_key(long: &str) -> String {
    long.replace('-', "_")
}

/// The environment variable of a long flag: `--telemetry-hz` is `VIBROBOT_TELEMETRY_HZ`.
pub fn env_name(long: &str) -> String {
    format!("{ENV_PREFIX}{}", config_key(long).to_ascii_uppercase())
}

/// The flags that take part in layering: named, long ones (positionals and `--help`
/// are not settings).
pub fn settings(command: &Command) -> impl Iterator<Item = &Arg> {
    command.get_arguments().filter(|arg| is_setting(arg))
}

fn is_setting(arg: &Arg) -> bool {
    let informational = matches!(
        arg.get_action(),
        ArgAction::Help | ArgAction::HelpShort | ArgAction::HelpLong | ArgAction::Version
    );
    arg.get_long().is_some() && !arg.is_positional() && !informational
}

/// `command` with a `VIBROBOT_*` variable on every setting of it and of its subcommands
/// (shown in `--help`, values hidden: some are secrets' paths).
pub fn with_env(command: Command) -> Command {
    everywhere(command, |command| {
        command.mut_args(|arg| match arg.get_long().map(env_name) {
            Some(name) if is_setting(&arg) => {
                let repeatable = matches!(arg.get_action(), ArgAction::Append);
                let arg = arg.env(name).hide_env_values(true);
                // A list in one variable: VIBROBOT_CONNECT=tcp/a:7447,tcp/b:7447.
                if repeatable {
                    arg.value_delimiter(',')
                } else {
                    arg
                }
            }
            _ => arg,
        })
    })
}

/// `command` and its subcommands taking `--flag -1` as the flag's value, for the flag's
/// own range check to refuse with what it takes, instead of "unexpected argument '-1'".
pub fn negative_numbers_allowed(command: Command) -> Command {
    everywhere(command, |command| command.allow_negative_numbers(true))
}

/// `change` made to `command` and, in turn, to each of its subcommands.
fn everywhere(command: Command, change: fn(Command) -> Command) -> Command {
    let mut command = change(command);
    let names: Vec<String> = command
        .get_subcommands()
        .map(|sub| sub.get_name().to_owned())
        .collect();
    for name in names {
        command = command.mut_subcommand(name, |sub| everywhere(sub, change));
    }
    command
}

/// Parses `argv` against `command` (already given its variables by [`with_env`]) with
/// the `--config` file, if any, layered under the environment and the flags. A value
/// that fails is blamed on where it came from: the file's line, or the variable.
pub fn matches_from(command: &Command, argv: &[OsString]) -> Result<ArgMatches, LayerError> {
    Ok(matches_and_origins(command, argv)?.0)
}

/// [`matches_from`], and where each setting's value came from.
pub fn matches_and_origins(
    command: &Command,
    argv: &[OsString],
) -> Result<(ArgMatches, Origins), LayerError> {
    let (matches, file) = layered_matches(command, argv).map_err(|error| match error {
        LayerError::Flags(error) => blame_variable(error, command, argv),
        other => other,
    })?;
    let mut origins = Origins::default();
    record_origins(command, &matches, file.as_ref(), &mut origins);
    Ok((matches, origins))
}

/// The config file and, by long flag name, the line of each of its keys that was used.
type FileLines = (PathBuf, BTreeMap<String, usize>);

fn layered_matches(
    command: &Command,
    argv: &[OsString],
) -> Result<(ArgMatches, Option<FileLines>), LayerError> {
    let mut built = relaxed(command.clone());
    let first = match built.try_get_matches_from_mut(argv) {
        Ok(first) => first,
        // `--help`, `--version` or a mistake: said by the real command (its usage shows
        // what is required).
        Err(_) => return Ok((command.clone().try_get_matches_from(argv)?, None)),
    };
    built.build();
    let (path, leaf, leaf_matches) = leaf_of(&built, &first);
    let Some(config) = config_path(leaf_matches) else {
        return Ok((command.clone().try_get_matches_from(argv)?, None));
    };
    let text = std::fs::read_to_string(&config).map_err(|reason| LayerError::Read {
        path: config.clone(),
        reason,
    })?;
    let file = FileLayer::parse(&config, &text, &built, &path, leaf)?;
    let mut inserted = Vec::new();
    let mut origins = BTreeMap::new();
    for arg in settings(leaf) {
        let id = arg.get_id().as_str();
        let given = matches!(
            leaf_matches.value_source(id),
            Some(ValueSource::CommandLine | ValueSource::EnvVariable)
        );
        let Some(long) = arg.get_long() else { continue };
        if given || id == CONFIG_FLAG {
            continue;
        }
        if let Some(entry) = file.entries.get(&config_key(long)) {
            inserted.extend(file.tokens(arg, long, entry)?);
            origins.insert(long.to_owned(), entry.line);
        }
    }
    if inserted.is_empty() {
        return Ok((command.clone().try_get_matches_from(argv)?, None));
    }
    let at = leaf_position(argv, &path);
    let layered: Vec<OsString> = argv[..=at]
        .iter()
        .cloned()
        .chain(inserted)
        .chain(argv[at + 1..].iter().cloned())
        .collect();
    let matches = command
        .clone()
        .try_get_matches_from(layered)
        .map_err(|e| blame_file(e, &config, &origins))?;
    Ok((matches, Some((config, origins))))
}

/// Records where each setting of `command` (and of the subcommand run) that has a value
/// got it: the file's keys went in as flags, so a flag's value is the file's when the
/// file gave it.
fn record_origins(
    command: &Command,
    matches: &ArgMatches,
    file: Option<&FileLines>,
    origins: &mut Origins,
) {
    for arg in settings(command) {
        let Some(long) = arg.get_long() else { continue };
        let origin = match matches.value_source(arg.get_id().as_str()) {
            Some(ValueSource::EnvVariable) => Origin::Variable(env_name(long)),
            Some(ValueSource::CommandLine) => {
                match file.and_then(|(path, lines)| lines.get(long).map(|line| (path, *line))) {
                    Some((path, line)) => Origin::File {
                        path: path.clone(),
                        line,
                        key: config_key(long),
                    },
                    None => Origin::CommandLine,
                }
            }
            _ => continue,
        };
        origins.insert(long, origin);
    }
    if let Some((name, sub_matches)) = matches.subcommand() {
        if let Some(sub) = command.find_subcommand(name) {
            record_origins(sub, sub_matches, file, origins);
        }
    }
}

/// The subcommand path being run, its command and its matches.
fn leaf_of<'a>(
    built: &'a Command,
    matches: &'a ArgMatches,
) -> (Vec<String>, &'a Command, &'a ArgMatches) {
    let mut path = Vec::new();
    let (mut command, mut matches) = (built, matches);
    while let Some((name, sub_matches)) = matches.subcommand() {
        let Some(sub) = command.find_subcommand(name) else {
            break;
        };
        path.push(name.to_owned());
        command = sub;
        matches = sub_matches;
    }
    (path, command, matches)
}

fn config_path(matches: &ArgMatches) -> Option<PathBuf> {
    matches
        .try_get_one::<PathBuf>(CONFIG_FLAG)
        .ok()
        .flatten()
        .cloned()
}

/// Where in `argv` the last subcommand of `path` is (0, the program, when none).
fn leaf_position(argv: &[OsString], path: &[String]) -> usize {
    let mut at = 0;
    for name in path {
        if let Some(offset) = argv[at + 1..].iter().position(|a| a == name.as_str()) {
            at += 1 + offset;
        }
    }
    at
}

/// A clap error caused by a value from the file, said as the file's.
fn blame_file(error: clap::Error, config: &Path, origins: &BTreeMap<String, usize>) -> LayerError {
    match invalid_long(&error).and_then(|long| origins.get(&long).map(|line| (long, *line))) {
        Some((long, line)) => LayerError::BadValue {
            path: config.to_owned(),
            line,
            key: config_key(&long),
            problem: first_line(&error),
        },
        None => LayerError::Flags(error),
    }
}

/// A clap error caused by a value from a `VIBROBOT_*` variable (its flag is not on the
/// command line, and the variable is set), said as the variable's: clap names the flag.
fn blame_variable(error: clap::Error, command: &Command, argv: &[OsString]) -> LayerError {
    let Some(long) = invalid_long(&error) else {
        return LayerError::Flags(error);
    };
    let variable = env_name(&long);
    let short = short_of(command, &long);
    let on_command_line = argv
        .iter()
        .skip(1)
        .any(|token| is_flag_token(token, &long, short));
    if on_command_line || std::env::var_os(&variable).is_none() {
        return LayerError::Flags(error);
    }
    LayerError::BadVariable {
        variable,
        problem: first_line(&error),
    }
}

/// The long name of the flag a clap error is about: `telemetry-hz` of `--telemetry-hz <N>`.
fn invalid_long(error: &clap::Error) -> Option<String> {
    let Some(ContextValue::String(flag)) = error.get(ContextKind::InvalidArg) else {
        return None;
    };
    let long = flag.strip_prefix("--")?;
    Some(long.split([' ', '=']).next().unwrap_or(long).to_owned())
}

/// The short name of the flag `long`, in `command` or any of its subcommands.
fn short_of(command: &Command, long: &str) -> Option<char> {
    command
        .get_arguments()
        .find(|arg| arg.get_long() == Some(long))
        .and_then(Arg::get_short)
        .or_else(|| {
            command
                .get_subcommands()
                .find_map(|sub| short_of(sub, long))
        })
}

/// Whether `token` of a command line gives the flag `long` (or its `short`).
fn is_flag_token(token: &OsString, long: &str, short: Option<char>) -> bool {
    let Some(token) = token.to_str() else {
        return false;
    };
    if let Some(rest) = token.strip_prefix("--") {
        return rest == long || rest.strip_prefix(long).is_some_and(|r| r.starts_with('='));
    }
    match (short, token.strip_prefix('-')) {
        (Some(short), Some(rest)) => rest.starts_with(short),
        _ => false,
    }
}

/// Clap's message without its `error: ` prefix and usage lines.
pub fn first_line(error: &clap::Error) -> String {
    let rendered = error.render().to_string();
    let first = rendered.lines().next().unwrap_or("invalid arguments");
    first.strip_prefix("error: ").unwrap_or(first).to_owned()
}

/// One key of the file and the line it is on.
struct Entry {
    value: toml::Value,
    line: usize,
}

/// The keys of a config file that apply to the command being run.
struct FileLayer<'a> {
    path: &'a Path,
    entries: BTreeMap<String, Entry>,
}

impl<'a> FileLayer<'a> {
    fn parse(
        path: &'a Path,
        text: &str,
        root: &Command,
        leaf_path: &[String],
        leaf: &Command,
    ) -> Result<FileLayer<'a>, LayerError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let message = e.message().replace('\n', " ");
            let message = match e.span() {
                Some(span) => format!("line {}: {message}", line_of(text, span.start)),
                None => message,
            };
            LayerError::Syntax {
                path: path.to_owned(),
                message,
            }
        })?;
        let known: BTreeMap<String, &Arg> = settings(leaf)
            .filter(|arg| arg.get_id() != CONFIG_FLAG)
            .filter_map(|arg| Some((config_key(arg.get_long()?), arg)))
            .collect();
        let mut entries = BTreeMap::new();
        let mut add = |key: String, value: toml::Value, table: Option<&str>| {
            let line = line_defining(text, &key, table);
            if !known.contains_key(&key) {
                return Err(LayerError::UnknownKey {
                    path: path.to_owned(),
                    line,
                    key,
                    command: command_name(root, leaf_path),
                    known: known.keys().cloned().collect::<Vec<_>>().join(", "),
                });
            }
            entries.insert(key, Entry { value, line });
            Ok(())
        };
        let leaf_name = leaf_path.last().map(String::as_str);
        let mut own_table = None;
        for (key, value) in table {
            match value {
                toml::Value::Table(sub) if Some(key.as_str()) == leaf_name => own_table = Some(sub),
                toml::Value::Table(_) if is_subcommand(root, &key) => {}
                value => add(key, value, None)?,
            }
        }
        // The subcommand's own table wins over the top level.
        for (key, value) in own_table.into_iter().flatten() {
            add(key, value, leaf_name)?;
        }
        Ok(FileLayer { path, entries })
    }

    /// The command-line words that say what `entry` says.
    fn tokens(&self, arg: &Arg, long: &str, entry: &Entry) -> Result<Vec<OsString>, LayerError> {
        let bad = |problem: String| LayerError::BadValue {
            path: self.path.to_owned(),
            line: entry.line,
            key: config_key(long),
            problem,
        };
        let is_flag = matches!(arg.get_action(), ArgAction::SetTrue | ArgAction::SetFalse);
        if is_flag {
            return match entry.value {
                toml::Value::Boolean(true) => Ok(vec![format!("--{long}").into()]),
                toml::Value::Boolean(false) => Ok(Vec::new()),
                _ => Err(bad("must be true or false".to_owned())),
            };
        }
        let values = match &entry.value {
            toml::Value::Array(items) if matches!(arg.get_action(), ArgAction::Append) => {
                items.iter().collect()
            }
            toml::Value::Array(_) => return Err(bad("takes one value, not a list".to_owned())),
            value => vec![value],
        };
        let path_valued = matches!(
            arg.get_value_hint(),
            ValueHint::AnyPath | ValueHint::FilePath | ValueHint::DirPath
        );
        values
            .into_iter()
            .map(|value| {
                let text =
                    scalar_text(value).ok_or_else(|| bad("must be a single value".to_owned()))?;
                let text = if path_valued {
                    relative_to(self.path, PathBuf::from(text)).into_os_string()
                } else {
                    OsString::from(text)
                };
                let mut token = OsString::from(format!("--{long}="));
                token.push(text);
                Ok(token)
            })
            .collect()
    }
}

/// A TOML scalar as the text a flag would carry.
fn scalar_text(value: &toml::Value) -> Option<String> {
    match value {
        toml::Value::String(s) => Some(s.clone()),
        toml::Value::Integer(i) => Some(i.to_string()),
        toml::Value::Float(f) => Some(f.to_string()),
        toml::Value::Boolean(b) => Some(b.to_string()),
        toml::Value::Datetime(d) => Some(d.to_string()),
        toml::Value::Array(_) | toml::Value::Table(_) => None,
    }
}

fn is_subcommand(command: &Command, name: &str) -> bool {
    command
        .get_subcommands()
        .any(|sub| sub.get_name() == name || is_subcommand(sub, name))
}

fn command_name(root: &Command, path: &[String]) -> String {
    std::iter::once(root.get_name())
        .chain(path.iter().map(String::as_str))
        .collect::<Vec<_>>()
        .join(" ")
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The 1-based line on which `key = ...` is written, in `[table]` when given (0 when
/// it cannot be found, which a valid file never gives).
fn line_defining(text: &str, key: &str, table: Option<&str>) -> usize {
    let mut current: Option<String> = None;
    for (index, line) in text.lines().enumerate() {
        let line = line.trim_start();
        if let Some(header) = line.strip_prefix('[') {
            current = header
                .split(']')
                .next()
                .map(|name| name.trim().trim_matches('"').to_owned());
            continue;
        }
        let rest = line
            .strip_prefix(key)
            .or_else(|| line.strip_prefix(&format!("\"{key}\"")));
        let defines = rest.is_some_and(|r| r.trim_start().starts_with('='));
        if defines && current.as_deref() == table {
            return index + 1;
        }
    }
    0
}

/// `path` from a config file, relative to the file's folder.
pub fn relative_to(config: &Path, path: PathBuf) -> PathBuf {
    if path.is_relative() {
        config.parent().unwrap_or(Path::new(".")).join(path)
    } else {
        path
    }
}

/// `command` with nothing required: the first reading, which only has to find the
/// subcommand and the config file, must not fail on what the file will provide.
pub(crate) fn relaxed(command: Command) -> Command {
    let groups: Vec<String> = command
        .get_groups()
        .map(|group| group.get_id().as_str().to_owned())
        .collect();
    let mut command = command
        .mut_args(|arg| arg.required(false))
        .subcommand_required(false)
        .arg_required_else_help(false);
    for group in groups {
        command = command.mut_group(group, |group| group.required(false));
    }
    let names: Vec<String> = command
        .get_subcommands()
        .map(|sub| sub.get_name().to_owned())
        .collect();
    for name in names {
        command = command.mut_subcommand(name, relaxed);
    }
    command
}
