//! The Zenoh flags both binaries share (interfaces §2), and the session config they
//! make.

use clap::{Args, ValueEnum};
use std::path::{Path, PathBuf};

/// Zenoh session role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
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
/// `--namespace` and the Zenoh security flags (keys and variables of the same names
/// come through the programs' layered configuration).
#[derive(Debug, Clone, Default, Args)]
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
    /// PEM certificate of the authority that signs trusted tls/ peers
    #[arg(long, value_name = "CA.pem", help_heading = "Zenoh security")]
    pub zenoh_tls_ca: Option<PathBuf>,
    /// PEM certificate (chain) this process shows on tls/ links
    #[arg(long, value_name = "CERT.pem", help_heading = "Zenoh security")]
    pub zenoh_tls_cert: Option<PathBuf>,
    /// PEM private key of --zenoh-tls-cert
    #[arg(long, value_name = "KEY.pem", help_heading = "Zenoh security")]
    pub zenoh_tls_key: Option<PathBuf>,
    /// Mutual TLS: both ends of a tls/ link show a certificate signed by --zenoh-tls-ca
    #[arg(long, help_heading = "Zenoh security")]
    pub zenoh_mtls: bool,
    /// User name this process logs in to the Zenoh network with
    #[arg(long, value_name = "NAME", help_heading = "Zenoh security")]
    pub zenoh_user: Option<String>,
    /// File holding the password of --zenoh-user (kept off the command line)
    #[arg(long, value_name = "FILE", help_heading = "Zenoh security")]
    pub zenoh_password_file: Option<PathBuf>,
    /// File of `user:password` lines; processes connecting here must log in as one of them
    #[arg(long, value_name = "FILE", help_heading = "Zenoh security")]
    pub zenoh_users_file: Option<PathBuf>,
}

/// A Zenoh setting that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    #[error("cannot read Zenoh config {}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("invalid Zenoh setting {key}: {message}")]
    Setting { key: &'static str, message: String },
    #[error("{0}")]
    Security(String),
    #[error(
        "namespace {0:?} must be one or more /-separated words of letters, digits, '-', '_' or '.'"
    )]
    Namespace(String),
    #[error("--{flag} {endpoint:?}: {reason}; an endpoint is tcp/HOST:PORT or tls/HOST:PORT, e.g. tcp/192.168.1.10:7447")]
    Endpoint {
        flag: &'static str,
        endpoint: String,
        reason: String,
    },
    /// An endpoint of a `--zenoh-config` file, which Zenoh only fails on when it opens the
    /// session, in words about its transport rather than the file.
    #[error("Zenoh config {}: {key} {endpoint:?}: {reason}; an endpoint is tcp/HOST:PORT or tls/HOST:PORT", path.display())]
    FileEndpoint {
        path: PathBuf,
        key: &'static str,
        endpoint: String,
        reason: String,
    },
}

/// The transports this build of Zenoh has (the workspace enables only these).
const TRANSPORTS: [&str; 2] = ["tcp", "tls"];

/// Checks a `--connect` or `--listen` endpoint before Zenoh sees it: Zenoh takes any
/// address after the protocol and only fails (or retries for ever) when it dials it.
/// A listener may ask for port 0 (any free one); a connection may not: `lowest_port`.
fn check_endpoint(
    flag: &'static str,
    endpoint: &str,
    lowest_port: u32,
) -> Result<(), ZenohConfigError> {
    endpoint_fault(endpoint, lowest_port).map_or(Ok(()), |reason| {
        Err(ZenohConfigError::Endpoint {
            flag,
            endpoint: endpoint.to_owned(),
            reason,
        })
    })
}

/// What is wrong with `endpoint`, if anything.
fn endpoint_fault(endpoint: &str, lowest_port: u32) -> Option<String> {
    // Zenoh's own suffixes: `?metadata` and `#config`.
    let locator = endpoint.split(['?', '#']).next().unwrap_or_default();
    let Some((protocol, address)) = locator.split_once('/') else {
        return Some("no protocol".into());
    };
    if !TRANSPORTS.contains(&protocol) {
        return Some(format!("this build speaks no {protocol:?}"));
    }
    let Some((host, port)) = address.rsplit_once(':') else {
        return Some("no port".into());
    };
    if host.is_empty() || host.contains('/') {
        return Some("no host".into());
    }
    match port.parse::<u32>() {
        Ok(p) if (lowest_port..=65535).contains(&p) => None,
        _ => Some(format!(
            "the port must be {lowest_port} to 65535, got {port:?}"
        )),
    }
}

/// Checks the endpoints a `--zenoh-config` file lists (a list, or one per mode) as the
/// flags' are checked.
fn check_file_endpoints(path: &Path, config: &zenoh::Config) -> Result<(), ZenohConfigError> {
    for (key, lowest_port) in [("connect/endpoints", 1), ("listen/endpoints", 0)] {
        let json = config.get_json(key).unwrap_or_default();
        let listed: serde_json::Value = serde_json::from_str(&json).unwrap_or_default();
        let lists = match &listed {
            serde_json::Value::Object(by_mode) => by_mode.values().collect(),
            list => vec![list],
        };
        let endpoints = lists
            .into_iter()
            .filter_map(serde_json::Value::as_array)
            .flatten()
            .filter_map(serde_json::Value::as_str);
        for endpoint in endpoints {
            if let Some(reason) = endpoint_fault(endpoint, lowest_port) {
                return Err(ZenohConfigError::FileEndpoint {
                    path: path.to_owned(),
                    key,
                    endpoint: endpoint.to_owned(),
                    reason,
                });
            }
        }
    }
    Ok(())
}

impl ZenohArgs {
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
            Some(path) => {
                let config =
                    zenoh::Config::from_file(path).map_err(|e| ZenohConfigError::File {
                        path: path.clone(),
                        message: plain_zenoh_error(e),
                    })?;
                check_file_endpoints(path, &config)?;
                config
            }
            None => zenoh::Config::default(),
        };
        let mut set = |key: &'static str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| ZenohConfigError::Setting {
                    key,
                    message: plain_zenoh_error(e),
                })
        };
        if let Some(mode) = self.mode {
            set("mode", format!("{:?}", mode.as_str()))?;
        }
        let list = |endpoints: &[String]| {
            serde_json::to_string(endpoints).unwrap_or_else(|_| "[]".to_owned())
        };
        for endpoint in &self.connect {
            check_endpoint("connect", endpoint, 1)?;
        }
        for endpoint in &self.listen {
            check_endpoint("listen", endpoint, 0)?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set("listen/endpoints", list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            set("scouting/multicast/enabled", "false".to_owned())?;
        }
        if self.zenoh_config.is_none() {
            // A robot must be back on the network within seconds of its router returning,
            // not after Zenoh's default back-off of up to 4 s per attempt.
            set(
                "connect/retry",
                format!(
                    "{{period_init_ms: 250, period_max_ms: {RECONNECT_PERIOD_MAX_MS}, period_increase_factor: 2}}"
                ),
            )?;
        }
        self.check_tls_listeners()?;
        for (key, value) in self.security_settings()? {
            set(key, value)?;
        }
        Ok(config)
    }

    /// A `tls/` listener needs a certificate to show; say so before Zenoh fails on it.
    fn check_tls_listeners(&self) -> Result<(), ZenohConfigError> {
        let tls_listener = self.listen.iter().find(|e| e.starts_with("tls/"));
        match tls_listener {
            Some(endpoint) if self.zenoh_tls_cert.is_none() && self.zenoh_config.is_none() => {
                Err(ZenohConfigError::Security(format!(
                    "--listen {endpoint} needs --zenoh-tls-cert and --zenoh-tls-key"
                )))
            }
            _ => Ok(()),
        }
    }

    /// The TLS and login settings these flags ask for, each checked so that a mistake is
    /// reported here in a sentence rather than as a failed handshake later.
    fn security_settings(&self) -> Result<Vec<(&'static str, String)>, ZenohConfigError> {
        let fail = |message: String| Err(ZenohConfigError::Security(message));
        let mut settings = Vec::new();
        let readable = |flag: &str, path: &PathBuf| -> Result<String, ZenohConfigError> {
            std::fs::metadata(path)
                .map_err(|e| {
                    ZenohConfigError::Security(format!("--{flag} {}: {e}", path.display()))
                })
                .map(|_| json_string(&path.to_string_lossy()))
        };
        if let Some(ca) = &self.zenoh_tls_ca {
            settings.push((
                "transport/link/tls/root_ca_certificate",
                readable("zenoh-tls-ca", ca)?,
            ));
        }
        match (&self.zenoh_tls_cert, &self.zenoh_tls_key) {
            (Some(cert), Some(key)) => {
                cli_support::secret_file::warn_if_readable_by_others(key, "the Zenoh TLS key");
                let cert = readable("zenoh-tls-cert", cert)?;
                let key = readable("zenoh-tls-key", key)?;
                settings.push(("transport/link/tls/listen_certificate", cert.clone()));
                settings.push(("transport/link/tls/listen_private_key", key.clone()));
                settings.push(("transport/link/tls/connect_certificate", cert));
                settings.push(("transport/link/tls/connect_private_key", key));
            }
            (None, None) => {}
            _ => return fail("--zenoh-tls-cert and --zenoh-tls-key go together".into()),
        }
        if self.zenoh_mtls {
            if self.zenoh_tls_ca.is_none() || self.zenoh_tls_cert.is_none() {
                return fail(
                    "--zenoh-mtls needs --zenoh-tls-ca, --zenoh-tls-cert and --zenoh-tls-key"
                        .into(),
                );
            }
            settings.push(("transport/link/tls/enable_mtls", "true".into()));
        }
        match (&self.zenoh_user, &self.zenoh_password_file) {
            (Some(user), Some(file)) => {
                let password = std::fs::read_to_string(file).map_err(|e| {
                    ZenohConfigError::Security(format!(
                        "--zenoh-password-file {}: {e}",
                        file.display()
                    ))
                })?;
                cli_support::secret_file::warn_if_readable_by_others(
                    file,
                    "the Zenoh password file",
                );
                let password = password.trim();
                if user.is_empty() || user.contains(':') {
                    return fail(format!(
                        "--zenoh-user {user:?} must be non-empty, without ':'"
                    ));
                }
                if password.is_empty() {
                    return fail(format!("--zenoh-password-file {} is empty", file.display()));
                }
                settings.push(("transport/auth/usrpwd/user", json_string(user)));
                settings.push(("transport/auth/usrpwd/password", json_string(password)));
            }
            (None, None) => {}
            _ => return fail("--zenoh-user and --zenoh-password-file go together".into()),
        }
        if let Some(users) = &self.zenoh_users_file {
            cli_support::secret_file::warn_if_readable_by_others(users, "the Zenoh users file");
            settings.push((
                "transport/auth/usrpwd/dictionary_file",
                readable("zenoh-users-file", users)?,
            ));
        }
        Ok(settings)
    }
}

/// A Zenoh error as a sentence for users: without the ` at /path/to/file.rs:123.` source
/// locations Zenoh appends to its messages.
pub fn plain_zenoh_error(error: impl std::fmt::Display) -> String {
    let text = error.to_string();
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(at) = rest.find(" at ") {
        out.push_str(&rest[..at]);
        let after = &rest[at + 4..];
        let token_end = after
            .find(|c: char| c.is_whitespace() || c == ']')
            .unwrap_or(after.len());
        let token = after[..token_end].trim_end_matches('.');
        let is_location = token
            .rsplit_once(".rs:")
            .is_some_and(|(_, line)| !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit()));
        if is_location {
            rest = &after[token_end..];
        } else {
            out.push_str(" at ");
            rest = after;
        }
    }
    out.push_str(rest);
    out.trim_end().to_owned()
}

/// Longest wait between two attempts to reach a `--connect` endpoint again.
pub const RECONNECT_PERIOD_MAX_MS: u64 = 1000;

fn json_string(text: &str) -> String {
    serde_json::Value::String(text.to_owned()).to_string()
}

/// "mode peer, listening on [...], connecting to [...]" for start-up logs.
pub fn describe_endpoints(config: &zenoh::Config) -> String {
    let get = |key: &str| config.get_json(key).unwrap_or_else(|_| "?".to_owned());
    let mode = match get("mode").trim_matches('"') {
        "null" => "peer".to_owned(),
        mode => mode.to_owned(),
    };
    // Zenoh's defaults are per mode ({"router": [...], "peer": [...]}): show this mode's.
    let for_mode = |key: &str| {
        let json = get(key);
        match serde_json::from_str::<serde_json::Value>(&json) {
            Ok(serde_json::Value::Object(by_mode)) => by_mode
                .get(&mode)
                .map_or_else(|| "[]".to_owned(), ToString::to_string),
            _ => json,
        }
    };
    format!(
        "mode {mode}, listening on {}, connecting to {}, multicast scouting {}",
        for_mode("listen/endpoints"),
        for_mode("connect/endpoints"),
        // Unset means Zenoh's default: on.
        get("scouting/multicast/enabled").replace("null", "true"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_described_for_the_session_mode() {
        let peer = ZenohArgs {
            no_multicast_scouting: true,
            ..ZenohArgs::default()
        };
        let described = describe_endpoints(&peer.to_config().unwrap());
        assert!(
            described.starts_with("mode peer, listening on [\""),
            "{described}"
        );
        assert!(!described.contains("router"), "{described}");
        let router = ZenohArgs {
            mode: Some(ZenohMode::Router),
            listen: vec!["tcp/127.0.0.1:7450".into()],
            connect: vec!["tcp/10.0.0.1:7447".into()],
            ..ZenohArgs::default()
        };
        assert_eq!(
            describe_endpoints(&router.to_config().unwrap()),
            "mode router, listening on [\"tcp/127.0.0.1:7450\"], connecting to [\"tcp/10.0.0.1:7447\"], multicast scouting true"
        );
    }

    #[test]
    fn source_locations_leave_zenoh_messages() {
        let raw = "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: [127.0.0.1:7447: \
                   Address already in use (os error 98) at /root/.cargo/registry/src/x/zenoh-link-commons-1.10.2/src/tcp.rs:61.] \
                   at /root/.cargo/registry/src/x/zenoh-link-tcp-1.10.2/src/unicast.rs:338.";
        assert_eq!(
            plain_zenoh_error(raw),
            "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: [127.0.0.1:7447: \
             Address already in use (os error 98)]"
        );
        // " at " that is not a location stays.
        assert_eq!(plain_zenoh_error("look at this"), "look at this");
        // Nor does a file name followed by anything but a line number.
        assert_eq!(plain_zenoh_error("stuck at lib.rs:x"), "stuck at lib.rs:x");
    }

    #[test]
    fn an_endpoint_zenoh_could_never_reach_is_refused_in_a_sentence() {
        let refused = |connect: &str, listen: &str| {
            let args = ZenohArgs {
                connect: (!connect.is_empty())
                    .then(|| connect.to_owned())
                    .into_iter()
                    .collect(),
                listen: (!listen.is_empty())
                    .then(|| listen.to_owned())
                    .into_iter()
                    .collect(),
                ..ZenohArgs::default()
            };
            args.to_config().err().map(|e| e.to_string())
        };
        for (connect, listen, says) in [
            ("bogus", "", "--connect \"bogus\": no protocol"),
            ("udp/10.0.0.1:7447", "", "this build speaks no \"udp\""),
            ("tcp/10.0.0.1", "", "no port"),
            ("tcp/:7447", "", "no host"),
            (
                "tcp/1.2.3.4:99999",
                "",
                "the port must be 1 to 65535, got \"99999\"",
            ),
            ("tcp/1.2.3.4:0", "", "the port must be 1 to 65535"),
            (
                "",
                "tcp/0.0.0.0:x",
                "--listen \"tcp/0.0.0.0:x\": the port must be 0 to 65535",
            ),
        ] {
            let message =
                refused(connect, listen).unwrap_or_else(|| panic!("{connect} {listen} taken"));
            assert!(message.contains(says), "{message}");
            assert!(message.ends_with("e.g. tcp/192.168.1.10:7447"), "{message}");
            assert!(!message.contains(".rs:"), "{message}");
        }
        for (connect, listen) in [
            ("tcp/10.0.0.1:7447", "tcp/[::]:0"),
            ("tcp/robot-7.local:7447", "tcp/0.0.0.0:7447"),
            (
                "tcp/[fe80::1]:7447?prio=1",
                "tcp/127.0.0.1:7450#so_sndbuf=65000",
            ),
        ] {
            assert_eq!(refused(connect, listen), None, "{connect} {listen}");
        }
    }

    #[test]
    fn a_config_files_endpoints_are_checked_as_the_flags_are() {
        let dir = std::env::temp_dir().join(format!("zenoh-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("zenoh.json5");
        let opened = |text: &str| {
            std::fs::write(&file, text).unwrap();
            let args = ZenohArgs {
                zenoh_config: Some(file.clone()),
                ..ZenohArgs::default()
            };
            args.to_config().err().map(|e| e.to_string())
        };
        for (text, says) in [
            (
                r#"{connect: {endpoints: ["carrier-pigeon/1.2.3.4:7447"]}}"#,
                "connect/endpoints \"carrier-pigeon/1.2.3.4:7447\": this build speaks no \"carrier-pigeon\"",
            ),
            (
                r#"{listen: {endpoints: {router: ["tcp/[::]:7447"], peer: ["udp/0.0.0.0:0"]}}}"#,
                "listen/endpoints \"udp/0.0.0.0:0\"",
            ),
            (
                r#"{connect: {endpoints: ["tcp/10.0.0.1:0"]}}"#,
                "the port must be 1 to 65535",
            ),
        ] {
            let message = opened(text).unwrap_or_else(|| panic!("{text} taken"));
            assert!(message.contains(says), "{message}");
            assert!(message.contains("zenoh.json5"), "{message}");
        }
        for text in [
            r#"{connect: {endpoints: ["tcp/10.0.0.1:7447"]}, listen: {endpoints: ["tcp/[::]:0"]}}"#,
            r#"{listen: {endpoints: {router: ["tcp/[::]:7447"], peer: ["tcp/[::]:0"]}}}"#,
            "{}",
        ] {
            assert_eq!(opened(text), None, "{text}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_tls_listener_without_a_certificate_is_refused_in_a_sentence() {
        let args = ZenohArgs {
            listen: vec!["tls/0.0.0.0:7447".into()],
            ..ZenohArgs::default()
        };
        let err = args.to_config().unwrap_err().to_string();
        assert!(err.contains("--zenoh-tls-cert"), "{err}");
        let args = ZenohArgs {
            zenoh_tls_cert: Some("/nonexistent/cert.pem".into()),
            ..ZenohArgs::default()
        };
        let err = args.to_config().unwrap_err().to_string();
        assert!(err.contains("go together"), "{err}");
    }

    #[test]
    fn a_tls_listener_with_a_certificate_or_a_config_file_is_left_to_them() {
        let tls = |cert: Option<&str>, file: Option<&str>| ZenohArgs {
            listen: vec!["tcp/0.0.0.0:0".into(), "tls/0.0.0.0:7447".into()],
            zenoh_tls_cert: cert.map(PathBuf::from),
            zenoh_config: file.map(PathBuf::from),
            ..ZenohArgs::default()
        };
        assert!(tls(None, None).check_tls_listeners().is_err());
        // The certificate's files are checked where they are read (security_settings).
        assert!(tls(Some("cert.pem"), None).check_tls_listeners().is_ok());
        // A config file may carry the certificate itself.
        assert!(tls(None, Some("zenoh.json5")).check_tls_listeners().is_ok());
        let plain = ZenohArgs {
            listen: vec!["tcp/0.0.0.0:7447".into()],
            ..ZenohArgs::default()
        };
        assert!(plain.check_tls_listeners().is_ok());
    }

    #[test]
    fn security_flags_become_settings_and_half_of_a_pair_is_refused() {
        let dir = std::env::temp_dir().join(format!("zenoh-security-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |name: &str, text: &str| {
            let path = dir.join(name);
            std::fs::write(&path, text).unwrap();
            path
        };
        let (ca, cert, key) = (
            file("ca.pem", "ca"),
            file("cert.pem", "c"),
            file("key.pem", "k"),
        );
        let password = file("password", "  s3cret\n");
        let empty = file("empty", "\n");
        let keys = |args: &ZenohArgs| -> Result<Vec<&'static str>, String> {
            args.security_settings()
                .map(|settings| settings.into_iter().map(|(key, _)| key).collect())
                .map_err(|e| e.to_string())
        };
        let tls = ZenohArgs {
            zenoh_tls_ca: Some(ca.clone()),
            zenoh_tls_cert: Some(cert.clone()),
            zenoh_tls_key: Some(key.clone()),
            zenoh_mtls: true,
            ..ZenohArgs::default()
        };
        assert_eq!(
            keys(&tls).unwrap(),
            [
                "transport/link/tls/root_ca_certificate",
                "transport/link/tls/listen_certificate",
                "transport/link/tls/listen_private_key",
                "transport/link/tls/connect_certificate",
                "transport/link/tls/connect_private_key",
                "transport/link/tls/enable_mtls",
            ]
        );
        // Mutual TLS needs both the authority and a certificate of its own.
        for args in [
            ZenohArgs {
                zenoh_tls_ca: None,
                ..tls.clone()
            },
            ZenohArgs {
                zenoh_tls_cert: None,
                zenoh_tls_key: None,
                ..tls.clone()
            },
        ] {
            let err = keys(&args).unwrap_err();
            assert!(err.contains("--zenoh-mtls needs"), "{err}");
        }

        let login = |user: &str, file: &PathBuf| ZenohArgs {
            zenoh_user: Some(user.to_owned()),
            zenoh_password_file: Some(file.clone()),
            ..ZenohArgs::default()
        };
        let settings = login("robot-r1", &password).security_settings().unwrap();
        assert_eq!(
            settings,
            [
                ("transport/auth/usrpwd/user", "\"robot-r1\"".to_owned()),
                ("transport/auth/usrpwd/password", "\"s3cret\"".to_owned()),
            ]
        );
        for (user, file, says) in [
            ("", &password, "must be non-empty, without ':'"),
            ("robot:r1", &password, "must be non-empty, without ':'"),
            ("robot-r1", &empty, "is empty"),
        ] {
            let err = keys(&login(user, file)).unwrap_err();
            assert!(err.contains(says), "{user:?}: {err}");
        }
        let half = ZenohArgs {
            zenoh_user: Some("robot-r1".into()),
            ..ZenohArgs::default()
        };
        assert!(keys(&half).unwrap_err().contains("go together"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_namespace_is_words_between_slashes() {
        let namespace = |ns: Option<&str>| {
            ZenohArgs {
                namespace: ns.map(str::to_owned),
                ..ZenohArgs::default()
            }
            .namespace()
        };
        assert_eq!(namespace(None).unwrap(), proto::keys::DEFAULT_NAMESPACE);
        assert_eq!(namespace(Some("site-3/yard.b")).unwrap(), "site-3/yard.b");
        for bad in ["", "a//b", "/a", "a/", "**", "a/*", "a b", "a/$x"] {
            let err = namespace(Some(bad)).unwrap_err().to_string();
            assert!(err.contains(&format!("{bad:?}")), "{bad}: {err}");
        }
    }
}
