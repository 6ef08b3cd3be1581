//! Where each setting's value came from, so that a check made after parsing
//! (`--telemetry-hz must be above 0 …`) blames the file line or the variable the value
//! was in, not a flag nobody typed.
//!
//! Clap's own checks are blamed while parsing ([`crate::layered`]); a program's range
//! checks run later, on the parsed value, and say the flag. [`Origins::blame`] turns such
//! a message into the one the user can act on.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

/// Where one setting's value came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Origin {
    /// Typed on the command line.
    CommandLine,
    /// A `VIBROBOT_*` variable.
    Variable(String),
    /// A key of the `--config` file.
    File {
        path: PathBuf,
        line: usize,
        key: String,
    },
}

/// The origin of every setting given a value, by its long flag name (`telemetry-hz`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Origins(BTreeMap<String, Origin>);

impl Origins {
    pub(crate) fn insert(&mut self, long: &str, origin: Origin) {
        self.0.insert(long.to_owned(), origin);
    }

    /// Where the value of `--long` came from; `None` when it has its default.
    pub fn of(&self, long: &str) -> Option<&Origin> {
        self.0.get(long)
    }

    /// `message`, a complaint that begins with the flag it is about
    /// (`--telemetry-hz must be …`), said of where that flag's value came from:
    /// `config file F, line N: key `telemetry_hz` must be …` or
    /// `environment variable VIBROBOT_TELEMETRY_HZ must be …`. Any other message, or one
    /// about a flag typed on the command line, is returned as it is.
    pub fn blame(&self, message: &str) -> String {
        let Some(rest) = message.strip_prefix("--") else {
            return message.to_owned();
        };
        let name_length = rest
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
            .unwrap_or(rest.len());
        let (long, after) = rest.split_at(name_length);
        match self.of(long) {
            Some(Origin::File { path, line, key }) => {
                format!(
                    "config file {}, line {line}: key `{key}`{after}",
                    path.display()
                )
            }
            Some(Origin::Variable(variable)) => format!("environment variable {variable}{after}"),
            Some(Origin::CommandLine) | None => message.to_owned(),
        }
    }
}

/// The origins of the process's own command line, once [`crate::parse_or_exit`] has
/// parsed it (like the command line itself, there is one per process).
static PROCESS_ORIGINS: OnceLock<Origins> = OnceLock::new();

pub(crate) fn remember(origins: Origins) {
    // Parsed once per process; a second parse (none today) keeps the first's.
    let _ = PROCESS_ORIGINS.set(origins);
}

/// `message` blamed on where the value it names came from in this process's
/// configuration (see [`Origins::blame`]); as it is before [`crate::parse_or_exit`].
pub fn blamed(message: &str) -> String {
    match PROCESS_ORIGINS.get() {
        Some(origins) => origins.blame(message),
        None => message.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn origins() -> Origins {
        let mut origins = Origins::default();
        origins.insert("typed", Origin::CommandLine);
        origins.insert("rate-hz", Origin::Variable("VIBROBOT_RATE_HZ".into()));
        origins.insert(
            "id",
            Origin::File {
                path: "dir/robot.toml".into(),
                line: 3,
                key: "id".into(),
            },
        );
        origins
    }

    #[test]
    fn a_complaint_about_a_value_from_a_file_names_the_file_line_and_key() {
        assert_eq!(
            origins().blame("--id \"a b\" must be letters"),
            "config file dir/robot.toml, line 3: key `id` \"a b\" must be letters"
        );
    }

    #[test]
    fn a_complaint_about_a_value_from_a_variable_names_the_variable() {
        assert_eq!(
            origins().blame("--rate-hz must be above 0, got 0"),
            "environment variable VIBROBOT_RATE_HZ must be above 0, got 0"
        );
    }

    #[test]
    fn typed_flags_defaults_and_other_messages_are_left_as_they_are() {
        for message in [
            "--typed must be 1 to 9, got 0",
            "--unset is required",
            "cannot open --id's file",
            "--rate-hzz must be",
            "",
            "--",
        ] {
            assert_eq!(origins().blame(message), message);
        }
    }
}
