//! `serve` and `demo`: flags, their validation into a `Plan`, and running it.

use crate::demo::DemoFleet;
use anyhow::{bail, Context};
use ground_station::api::{read_token, station_token};
use ground_station::cli::ServeArgs;
use ground_station::server::{self, StationOptions};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tracing::info;

/// A mission file of a terabyte, or a year long, is past any use; one under a megabyte,
/// or a second, is a file of a few states (a millisecond gave 200 files in 4 s).
const MIN_SPLIT_MB: f64 = 1.0;
const MAX_SPLIT_MB: f64 = 1e6;
const MIN_SPLIT_S: f64 = 1.0;
const MAX_SPLIT_S: f64 = 366.0 * 86_400.0;
/// The largest archive limit taken: a petabyte (and `u64` bytes hold it).
const MAX_ARCHIVE_GB: f64 = 1e6;

/// The archive directory must be a directory this process can write in; said before
/// anything starts (Zenoh included), in one line, exit code 2.
fn check_archive_dir(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        bail!("--archive-dir {} is not a directory", dir.display());
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("--archive-dir {}: cannot create it", dir.display()))?;
    tempfile::tempfile_in(dir)
        .with_context(|| format!("--archive-dir {}: cannot write in it", dir.display()))?;
    Ok(())
}

/// `serve` or `demo`: validate every flag (exit 2 on a mistake), then run until SIGINT
/// or SIGTERM.
pub fn command(args: ServeArgs, demo: Option<Option<usize>>) -> ExitCode {
    match Plan::new(args, demo) {
        Ok(plan) => cli_support::run_async("ground-station", plan.run()),
        Err(e) => {
            let e = cli_support::blamed(&format!("{e:#}"));
            cli_support::eprint_after_logs(&format!("ground-station: error: {e}"));
            ExitCode::from(2)
        }
    }
}

/// Everything validated before anything starts.
struct Plan {
    bind: SocketAddr,
    options: StationOptions,
    token_path: PathBuf,
    zenoh: Option<zenoh::Config>,
    demo_robots: Option<usize>,
}

impl Plan {
    /// `serve` (no `demo_robots`) or `demo` with that many robots (`None` for the
    /// default or the config file's).
    fn new(args: ServeArgs, demo: Option<Option<usize>>) -> anyhow::Result<Plan> {
        let demo_robots = match demo {
            None => None,
            Some(robots) => {
                let robots = robots.unwrap_or(1);
                if !(1..=1000).contains(&robots) {
                    bail!("--robots must be between 1 and 1000, got {robots}");
                }
                Some(robots)
            }
        };
        let bind = args
            .bind
            .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 8080)));
        let archive_dir = args
            .archive_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("missions"));
        let station_id = args
            .station_id
            .clone()
            .unwrap_or_else(|| format!("gs-{:08x}", rand::random::<u32>()));
        if !proto::keys::is_valid_id(&station_id) {
            bail!(
                "--station-id {station_id:?} must be {}",
                proto::keys::ID_RULE
            );
        }
        // `Duration` and `u64` cannot hold every f64: bound before converting.
        // `least`: the smallest value taken; `None`, anything above 0.
        let within = |name: &str, v: Option<f64>, least: Option<f64>, max: f64| match v {
            Some(v)
                if !(v.is_finite() && v <= max && least.map_or(v > 0.0, |least| v >= least)) =>
            {
                let from = least.map_or("above 0".to_owned(), |least| format!("at least {least}"));
                bail!("--{name} must be {from} and at most {max}, got {v:?}")
            }
            _ => Ok(v),
        };
        let split = ground_station::archive::Split {
            max_bytes: within(
                "split-size-mb",
                args.split_size_mb,
                Some(MIN_SPLIT_MB),
                MAX_SPLIT_MB,
            )?
            .map(|mb| (mb * 1e6) as u64),
            max_duration: within(
                "split-duration-s",
                args.split_duration_s,
                Some(MIN_SPLIT_S),
                MAX_SPLIT_S,
            )?
            .map(std::time::Duration::from_secs_f64),
        };
        let archive_max_bytes =
            within("archive-max-gb", args.archive_max_gb, None, MAX_ARCHIVE_GB)?
                .map(|gb| (gb * 1e9) as u64);
        let mission_label = args
            .mission_label
            .as_deref()
            .map(|label| {
                ground_station::archive::MissionLabel::parse(label)
                    .map_err(|e| anyhow::anyhow!("--mission-label {label:?} {e}"))
            })
            .transpose()?;
        let tls = match (&args.tls_cert, &args.tls_key) {
            (Some(cert), Some(key)) => Some(ground_station::tls::server_config(cert, key)?),
            (None, None) => None,
            _ => bail!("--tls-cert and --tls-key go together"),
        };
        for origin in &args.allow_origin {
            if !(origin.starts_with("https://") || origin.starts_with("http://")) {
                bail!("--allow-origin {origin:?} must look like https://host[:port]");
            }
        }
        let namespace = args.zenoh.namespace()?;
        // The demo makes its own loopback network.
        let zenoh = match (demo_robots, &args.acl) {
            (Some(_), None) => None,
            (Some(_), Some(_)) => {
                bail!("--acl is for a station that is the site's router, not the demo")
            }
            (None, None) => Some(args.zenoh.to_config()?),
            (None, Some(_)) if args.zenoh.mode != Some(fleet_link::ZenohMode::Router) => {
                bail!("--acl needs --mode router: the station enforces it as the site's router")
            }
            (None, Some(acl)) => Some(crate::router::plan(&args.zenoh, Some(acl))?.0),
        };
        // Said as the flag: a path alone does not say whose token it was to hold.
        let token_of = |flag: &str, path: &std::path::Path| {
            read_token(path).map_err(|e| anyhow::anyhow!("{flag} {e}"))
        };
        let viewer_token = args
            .viewer_token_file
            .as_deref()
            .map(|path| token_of("--viewer-token-file", path))
            .transpose()?;
        let given_token = match &args.token_file {
            Some(path) => Some((token_of("--token-file", path)?, path.clone())),
            None if !bind.ip().is_loopback() => bail!(
                "--bind {bind} is reachable from other machines: give the API token explicitly with --token-file"
            ),
            None => None,
        };
        let same_as_viewers = |token: &str| viewer_token.as_deref() == Some(token);
        if given_token
            .as_ref()
            .is_some_and(|(t, _)| same_as_viewers(t))
        {
            bail!(
                "--viewer-token-file holds the station's own token; give viewers a different one"
            );
        }
        // Last, as they may create the archive folder and the token file: bad input
        // must leave nothing behind.
        check_archive_dir(&archive_dir)?;
        let (token, token_path) = match given_token {
            Some(given) => given,
            None => station_token(&archive_dir)?,
        };
        if same_as_viewers(&token) {
            bail!("--viewer-token-file holds the token the station made; give viewers another");
        }
        // Only a station that connects somewhere waits for its link before the duplicate
        // probe; one that only listens (and the demo, on its own network) would wait for
        // nothing.
        let connects = args.zenoh.mode == Some(fleet_link::ZenohMode::Client)
            || !args.zenoh.connect.is_empty()
            || args.zenoh.zenoh_config.is_some();
        let options = StationOptions {
            link_wait: if connects && demo_robots.is_none() {
                ground_station::link::LINK_WAIT
            } else {
                std::time::Duration::ZERO
            },
            namespace,
            viewer_token,
            archive_dir: Some(archive_dir),
            split,
            archive_max_bytes,
            mission_label,
            tls,
            allowed_origins: args.allow_origin.clone(),
            ..StationOptions::new(station_id, token)
        };
        Ok(Plan {
            bind,
            options,
            token_path,
            zenoh,
            demo_robots,
        })
    }

    async fn run(mut self) -> anyhow::Result<()> {
        // As many descriptors as allowed, and a connection cap well below them, so that
        // Zenoh, the archive and a new client always find one.
        if let Some(limit) = ground_station::http_server::raise_fd_limit() {
            self.options.http.max_connections =
                ground_station::http_server::HttpLimits::max_connections_for_fd_limit(limit);
            info!(
                "open-file limit {limit}: at most {} API connections",
                self.options.http.max_connections
            );
        }
        let listener = match tokio::net::TcpListener::bind(self.bind).await {
            Ok(listener) => listener,
            // The first thing a newcomer's `demo` may meet: 8080 is a popular port.
            Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
                let host = match self.bind.ip() {
                    std::net::IpAddr::V4(ip) => ip.to_string(),
                    std::net::IpAddr::V6(ip) => format!("[{ip}]"),
                };
                anyhow::bail!(
                    "cannot listen on {}: another program has this port ({e}); choose another with --bind {host}:PORT",
                    self.bind
                )
            }
            Err(e) => return Err(e).with_context(|| format!("cannot listen on {}", self.bind)),
        };
        info!("API token in {}", self.token_path.display());
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut demo = None;
        let session = match (self.zenoh, self.demo_robots) {
            // The log says when the station's links come and go.
            (Some(config), _) => fleet_link::link_watch::open_watched(config, |_, _| {})
                .await
                .map_err(|e| {
                    anyhow::anyhow!(
                        "cannot open the Zenoh session: {}",
                        fleet_link::plain_zenoh_error(e)
                    )
                })?,
            (None, robots) => {
                let (hub, fleet) =
                    DemoFleet::start(&self.options.namespace, robots.unwrap_or(1)).await?;
                crate::demo::print_welcome(
                    &self.bind,
                    self.options.tls.is_some(),
                    &self.token_path,
                    fleet.len(),
                );
                demo = Some(fleet);
                hub
            }
        };
        let mut station = tokio::spawn(server::run(
            listener,
            session.clone(),
            self.options,
            async {
                let _ = stop_rx.await;
            },
            None,
        ));
        // A station that cannot run (say, another one beats under its id) ends the
        // program; it does not wait for a Ctrl-C.
        let ended_early = tokio::select! {
            () = cli_support::shutdown_signal() => None,
            ended = &mut station => Some(ended),
        };
        // Motors first: the agents stop their rotors before the station goes.
        if let Some(fleet) = demo {
            fleet.stop().await;
        }
        let ended = match ended_early {
            Some(ended) => ended,
            None => {
                let _ = stop_tx.send(());
                station.await
            }
        };
        let _ = session.close().await;
        ended.context("station task")??;
        Ok(())
    }
}
