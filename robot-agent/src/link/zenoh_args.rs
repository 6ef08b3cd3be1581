//! The Zenoh flags both binaries share (contract section 1), and the session config they
//! make.

use clap::{Args, ValueEnum};
use serde::Deserialize;
use std::path::PathBuf;

/// Zenoh session role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ZenohMode {
    #[default]
    Peer,
    Client,
    Router,
}

impl ZenohMode {
    fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

/// `--mode`, `--connect`, `--listen`, `--no-multicast-scouting`, `--zenoh-config`,
/// `--namespace`. Also the keys of the same names in a `--config` file.
#[derive(Debug, Clone, Default, Args, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ZenohArgs {
    /// Zenoh role of this process
    #[arg(long, value_enum)]
    pub mode: Option<ZenohMode>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Do not discover peers by UDP multicast (only --connect)
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// A Zenoh JSON5 configuration file; the flags above override it
    #[arg(long, value_name = "FILE.json5")]
    pub zenoh_config: Option<PathBuf>,
    /// Key-expression namespace shared by a fleet [default: vibrobot]
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
}

/// A Zenoh setting that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    #[error("cannot read Zenoh config {}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("invalid Zenoh setting {key}: {message}")]
    Setting { key: &'static str, message: String },
    #[error(
        "namespace {0:?} must be one or more /-separated words of letters, digits, '-', '_' or '.'"
    )]
    Namespace(String),
}

impl ZenohArgs {
    /// Fills what the command line left unset from a `--config` file's values.
    pub fn or(mut self, file: ZenohArgs) -> ZenohArgs {
        self.mode = self.mode.or(file.mode);
        if self.connect.is_empty() {
            self.connect = file.connect;
        }
        if self.listen.is_empty() {
            self.listen = file.listen;
        }
        self.no_multicast_scouting |= file.no_multicast_scouting;
        self.zenoh_config = self.zenoh_config.or(file.zenoh_config);
        self.namespace = self.namespace.or(file.namespace);
        self
    }

    pub fn namespace(&self) -> Result<String, ZenohConfigError> {
        let ns = self
            .namespace
            .clone()
            .unwrap_or_else(|| proto::keys::DEFAULT_NAMESPACE.to_owned());
        if ns.split('/').all(proto::keys::is_valid_id) {
            Ok(ns)
        } else {
            Err(ZenohConfigError::Namespace(ns))
        }
    }

    /// The session configuration these flags describe.
    pub fn to_config(&self) -> Result<zenoh::Config, ZenohConfigError> {
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ZenohConfigError::File {
                path: path.clone(),
                message: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &'static str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| ZenohConfigError::Setting {
                    key,
                    message: e.to_string(),
                })
        };
        if let Some(mode) = self.mode {
            set("mode", format!("{:?}", mode.as_str()))?;
        }
        let list = |endpoints: &[String]| {
            serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".to_owned())
        };
        if !self.connect.is_empty() {
            set("connect/endpoints", list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set("listen/endpoints", list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            set("scouting/multicast/enabled", "false".to_owned())?;
        }
        Ok(config)
    }
}

/// "mode peer, listening on [...], connecting to [...]" for start-up logs.
pub fn describe_endpoints(config: &zenoh::Config) -> String {
    let get = |key: &str| config.get_json(key).unwrap_or_else(|_| "?".to_owned());
    let mode = match get("mode").trim_matches('"') {
        "null" => "peer".to_owned(),
        mode => mode.to_owned(),
    };
    format!(
        "mode {mode}, listening on {}, connecting to {}, multicast scouting {}",
        get("listen/endpoints"),
        get("connect/endpoints"),
        get("scouting/multicast/enabled"),
    )
}
