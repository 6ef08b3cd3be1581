//! `ground-station`: serve the fleet API, or run the demo. See `ground-station --help`.

use anyhow::{bail, Context};
use clap::{Args, Parser, Subcommand};
use ground_station::api::{read_token, station_token};
use ground_station::server::{self, StationOptions};
use robot_agent::link::ZenohArgs;
use robot_agent::sim_agent::{free_loopback_endpoint, loopback_session, SimAgent};
use serde::Deserialize;
use sim_backend::SimConfig;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tracing::info;

#[derive(Debug, Parser)]
#[command(
    name = "ground-station",
    version,
    about = "Teleoperation of vibration-propelled robots: REST/WebSocket API over the fleet's Zenoh network",
    after_help = "Start here:\n  ground-station demo            # station + one simulated robot, all on this machine"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Serve the REST/WebSocket API for the robots on the Zenoh network
    Serve(ServeArgs),
    /// `serve` plus N simulated robot agents in this process, all on loopback
    Demo {
        #[command(flatten)]
        serve: ServeArgs,
        /// How many simulated robots [default: 1]
        #[arg(long, value_name = "N")]
        robots: Option<usize>,
    },
    /// Republish an archived mission's states and events on Zenoh under NS/replay (never commandable)
    Replay(ReplayArgs),
    /// Summarise an archived mission: distance, speeds, frequencies, force, back-slip, failsafes
    Report {
        file: PathBuf,
        /// Also plot speed, drive frequency and stroke over time (first robot, or --robot)
        #[arg(long, value_name = "OUT.png")]
        plot: Option<PathBuf>,
        /// Which robot to plot
        #[arg(long, value_name = "ID")]
        robot: Option<String>,
        /// Print one JSON object
        #[arg(long)]
        json: bool,
    },
    /// Run a bare Zenoh router for a site; robots and stations join it with --mode client
    Router(RouterArgs),
    /// Print the Zenoh `access_control` section a fleet ACL file stands for (for zenohd)
    Acl { file: PathBuf },
    /// Make a truncated mission file whole and indexed (exit 0 nothing lost, 3 some lost, 1 nothing recoverable)
    Recover {
        file: PathBuf,
        /// Where to write the repaired file [default: FILE.recovered.mcap]
        #[arg(short = 'o', long = "output", value_name = "OUT.mcap")]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Default, Args, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RouterArgs {
    /// Fleet access-control file: who may command, watch, or publish as which robot
    #[arg(long, value_name = "FLEET-ACL.toml")]
    acl: Option<PathBuf>,
    #[command(flatten)]
    #[serde(flatten)]
    zenoh: ZenohArgs,
    /// TOML file whose keys mirror these flags
    #[arg(long, value_name = "FILE.toml")]
    #[serde(skip)]
    config: Option<PathBuf>,
}

impl RouterArgs {
    fn merged(self) -> anyhow::Result<RouterArgs> {
        let Some(path) = self.config.clone() else {
            return Ok(self);
        };
        let file: RouterArgs =
            robot_agent::process::read_config(&path).map_err(anyhow::Error::msg)?;
        Ok(RouterArgs {
            acl: self.acl.or(file
                .acl
                .map(|p| robot_agent::process::relative_to(&path, p))),
            zenoh: self.zenoh.or(file.zenoh.paths_relative_to(&path)),
            config: self.config,
        })
    }
}

#[derive(Debug, Clone, Args)]
struct ReplayArgs {
    file: PathBuf,
    /// Playback speed: 2 is twice as fast as recorded
    #[arg(long, value_name = "R", default_value_t = 1.0)]
    rate: f64,
    /// Start again at the end, until Ctrl-C
    #[arg(long = "loop")]
    looped: bool,
    /// Skip this much of the mission
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    start_offset_s: f64,
    /// Replay only this robot
    #[arg(long, value_name = "ID")]
    robot: Option<String>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Debug, Clone, Default, Args, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ServeArgs {
    /// Address of the HTTP API [default: 127.0.0.1:8080]
    #[arg(long, value_name = "ADDR")]
    bind: Option<SocketAddr>,
    /// Where missions and the generated token live [default: ./missions]
    #[arg(long, value_name = "DIR")]
    archive_dir: Option<PathBuf>,
    /// File holding the API token (required when --bind is not loopback)
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
    /// With --mode router: the fleet access-control file this station's router enforces
    #[arg(long, value_name = "FLEET-ACL.toml")]
    acl: Option<PathBuf>,
    /// File holding a second token that may only watch: GET routes and WebSocket feeds
    #[arg(long, value_name = "FILE")]
    viewer_token_file: Option<PathBuf>,
    /// Serve HTTPS with this PEM certificate (chain); needs --tls-key
    #[arg(long, value_name = "CERT.pem")]
    tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert
    #[arg(long, value_name = "KEY.pem")]
    tls_key: Option<PathBuf>,
    /// Web origin, besides the station's own, whose pages may open WebSockets (repeatable)
    #[arg(long, value_name = "ORIGIN")]
    allow_origin: Vec<String>,
    /// This station's id on the network [default: gs-<random>]
    #[arg(long, value_name = "ID")]
    station_id: Option<String>,
    /// Continue a mission in a new file after this many MB of messages
    #[arg(long, value_name = "MB")]
    split_size_mb: Option<f64>,
    /// Continue a mission in a new file after this many seconds
    #[arg(long, value_name = "S")]
    split_duration_s: Option<f64>,
    #[command(flatten)]
    #[serde(flatten)]
    zenoh: ZenohArgs,
    /// TOML file whose keys mirror these flags
    #[arg(long, value_name = "FILE.toml")]
    #[serde(skip)]
    config: Option<PathBuf>,
    /// (config file only) robots for `demo`
    #[arg(skip)]
    robots: Option<usize>,
}

impl ServeArgs {
    fn merged(self) -> anyhow::Result<ServeArgs> {
        let Some(path) = self.config.clone() else {
            return Ok(self);
        };
        let file: ServeArgs =
            robot_agent::process::read_config(&path).map_err(anyhow::Error::msg)?;
        let relative = |p: PathBuf| robot_agent::process::relative_to(&path, p);
        Ok(ServeArgs {
            bind: self.bind.or(file.bind),
            archive_dir: self.archive_dir.or(file.archive_dir.map(relative)),
            token_file: self.token_file.or(file.token_file.map(relative)),
            viewer_token_file: self
                .viewer_token_file
                .or(file.viewer_token_file.map(relative)),
            acl: self.acl.or(file.acl.map(relative)),
            tls_cert: self.tls_cert.or(file.tls_cert.map(relative)),
            tls_key: self.tls_key.or(file.tls_key.map(relative)),
            allow_origin: if self.allow_origin.is_empty() {
                file.allow_origin
            } else {
                self.allow_origin
            },
            station_id: self.station_id.or(file.station_id),
            split_size_mb: self.split_size_mb.or(file.split_size_mb),
            split_duration_s: self.split_duration_s.or(file.split_duration_s),
            zenoh: self.zenoh.or(file.zenoh.paths_relative_to(&path)),
            config: self.config,
            robots: self.robots.or(file.robots),
        })
    }
}

fn main() -> ExitCode {
    let cli: Cli = match robot_agent::process::parse_or_exit("ground-station") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    match &cli.command {
        Cmd::Recover { file, output } => return recover_command(file, output.as_deref()),
        Cmd::Report {
            file,
            plot,
            robot,
            json,
        } => return report_command(file, plot.as_deref(), robot.as_deref(), *json),
        Cmd::Acl { file } => return acl_command(file),
        _ => {}
    }
    let replay = if let Cmd::Replay(args) = &cli.command {
        Some(args.clone())
    } else {
        None
    };
    robot_agent::process::init_tracing();
    if let Some(args) = replay {
        return replay_command(args);
    }
    if let Cmd::Router(args) = cli.command {
        let plan = args
            .merged()
            .and_then(|args| router_plan(&args.zenoh, args.acl.as_deref()));
        return match plan {
            Ok((config, acl)) => {
                robot_agent::process::run_async("ground-station", run_router(config, acl))
            }
            Err(e) => {
                eprintln!("ground-station: error: {e:#}");
                ExitCode::from(2)
            }
        };
    }
    let plan = match Plan::from_cli(cli) {
        Ok(plan) => plan,
        Err(e) => {
            eprintln!("ground-station: error: {e:#}");
            return ExitCode::from(2);
        }
    };
    robot_agent::process::run_async("ground-station", plan.run())
}

/// `recover` runs before logging starts and exits with `mcap recover`'s codes.
fn recover_command(file: &Path, output: Option<&Path>) -> ExitCode {
    let output = output
        .map(Path::to_owned)
        .unwrap_or_else(|| file.with_extension("recovered.mcap"));
    match ground_station::archive::recover::recover(file, &output) {
        Ok(r) if r.messages == 0 && r.truncated => {
            eprintln!(
                "ground-station: error: nothing recoverable in {}",
                file.display()
            );
            ExitCode::from(1)
        }
        Ok(r) => {
            println!(
                "{} messages written to {}{}",
                r.messages,
                output.display(),
                if r.truncated {
                    " (the end of the input was lost)"
                } else {
                    ""
                }
            );
            ExitCode::from(if r.truncated { 3 } else { 0 })
        }
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            ExitCode::from(1)
        }
    }
}

fn acl_command(file: &Path) -> ExitCode {
    match robot_agent::link::FleetAcl::load(file) {
        Ok(acl) => {
            let section = serde_json::json!({ "access_control": acl.to_zenoh() });
            match serde_json::to_string_pretty(&section) {
                Ok(text) => {
                    println!("{text}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("ground-station: error: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            ExitCode::from(2)
        }
    }
}

/// The router's configuration, and whether it enforces an ACL.
fn router_plan(zenoh: &ZenohArgs, acl: Option<&Path>) -> anyhow::Result<(zenoh::Config, bool)> {
    let mut acl = acl
        .map(robot_agent::link::FleetAcl::load)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    if let Some(acl) = acl.as_mut() {
        // The fleet file's own namespace wins; else the router's --namespace.
        if acl.namespace.is_none() {
            acl.namespace = Some(zenoh.namespace()?);
        }
    }
    let config = robot_agent::link::router_config(zenoh, acl.as_ref())?;
    Ok((config, acl.is_some()))
}

async fn run_router(config: zenoh::Config, acl: bool) -> anyhow::Result<()> {
    let described = robot_agent::link::describe_endpoints(&config);
    let session = zenoh::open(config).await.map_err(|e| {
        anyhow::anyhow!(
            "cannot start the Zenoh router: {}",
            robot_agent::link::plain_zenoh_error(e)
        )
    })?;
    info!(
        zid = %session.zid(),
        access_control = acl,
        "Zenoh router up: {described}"
    );
    robot_agent::process::shutdown_signal().await;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
    Ok(())
}

fn unreachable_offline() -> ! {
    // `main` handles `recover` and `report` before planning a station.
    std::process::exit(1)
}

fn replay_command(args: ReplayArgs) -> ExitCode {
    use ground_station::archive::replay::{self, Payload, ReplayControl, ReplayOptions};
    let fail = |e: String, code: u8| {
        eprintln!("ground-station: error: {e}");
        ExitCode::from(code)
    };
    if !(args.rate.is_finite() && args.rate > 0.0) {
        return fail(
            format!("--rate must be a positive number, got {}", args.rate),
            2,
        );
    }
    if !(args.start_offset_s.is_finite() && args.start_offset_s >= 0.0) {
        return fail(
            format!(
                "--start-offset-s must be zero or positive, got {}",
                args.start_offset_s
            ),
            2,
        );
    }
    let messages = match replay::load(&args.file, args.robot.as_deref()) {
        Ok(m) => m,
        Err(e) => return fail(e, 2),
    };
    let (ns, config) = match (args.zenoh.namespace(), args.zenoh.to_config()) {
        (Ok(ns), Ok(config)) => (format!("{ns}/replay"), config),
        (Err(e), _) => return fail(e.to_string(), 2),
        (_, Err(e)) => return fail(e.to_string(), 2),
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => return fail(format!("cannot start the async runtime: {e}"), 1),
    };
    let result = runtime.block_on(async move {
        let session = zenoh::open(config).await.map_err(|e| format!("cannot open the Zenoh session: {}", robot_agent::link::plain_zenoh_error(e)))?;
        let span_s = messages.last().map_or(0.0, |m| m.offset_ns as f64 * 1e-9);
        let bar = indicatif::ProgressBar::new((span_s * 10.0).ceil() as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {msg}") {
            bar.set_style(style);
        }
        let control = std::sync::Arc::new(ReplayControl::default());
        let stopper = control.clone();
        tokio::spawn(async move {
            robot_agent::process::shutdown_signal().await;
            stopper.stop();
        });
        info!(namespace = %ns, rate = args.rate, "replaying {} ({} messages, {:.1} s)", args.file.display(), messages.len(), span_s);
        let options = ReplayOptions {
            rate: args.rate,
            looped: args.looped,
            start_offset: std::time::Duration::from_secs_f64(args.start_offset_s),
        };
        let sent = replay::play(&messages, options, &control, |m| {
            use zenoh::Wait;
            let (key, bytes) = match &m.payload {
                Payload::State(state) => (proto::keys::robot_state(&ns, &m.robot_id), proto::encode(state)),
                Payload::Event(event) => (proto::keys::robot_events(&ns, &m.robot_id), proto::encode(event)),
            };
            if let Ok(bytes) = bytes {
                if let Err(e) = session.put(key, bytes).wait() {
                    tracing::warn!("replay publish failed: {e}");
                }
            }
            let at = m.offset_ns as f64 * 1e-9;
            bar.set_position((at * 10.0) as u64);
            bar.set_message(format!("{at:.1} / {span_s:.1} s"));
        })
        .await;
        bar.finish_and_clear();
        info!("replayed {sent} messages");
        let _ = session.close().await;
        Ok::<(), String>(())
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => fail(e, 1),
    }
}

fn report_command(file: &Path, plot: Option<&Path>, robot: Option<&str>, json: bool) -> ExitCode {
    use ground_station::archive::report;
    let (summary, series) = match report::report(file) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(out) = plot {
        let chosen = robot
            .map(str::to_owned)
            .or_else(|| series.keys().next().cloned());
        let Some((id, s)) = chosen.and_then(|id| series.get(&id).map(|s| (id, s))) else {
            eprintln!("ground-station: error: no such robot in {}", file.display());
            return ExitCode::from(2);
        };
        if let Err(e) = report::plot(&id, s, out) {
            eprintln!("ground-station: error: {e}");
            return ExitCode::from(1);
        }
    }
    if json {
        match serde_json::to_string(&summary) {
            Ok(text) => println!("{text}"),
            Err(e) => {
                eprintln!("ground-station: error: {e}");
                return ExitCode::from(1);
            }
        }
    } else {
        println!("{}", summary.file);
        for r in &summary.robots {
            println!(
                "robot {}: {} states over {:.1} s",
                r.robot_id, r.states, r.duration_s
            );
            println!(
                "  distance {:.3} m (path {:.3} m), mean speed {:.4} m/s, max {:.4} m/s",
                r.distance_m, r.path_length_m, r.mean_speed_m_s, r.max_speed_m_s
            );
            println!(
                "  drive {:.2} Hz vs natural {:.2} Hz (means while driving)",
                r.mean_drive_freq_hz, r.mean_natural_freq_hz
            );
            println!(
                "  peak transmitted force {:.2} N, back-slip mean {:.2} % max {:.2} %",
                r.peak_transmitted_force_n,
                100.0 * r.mean_backslip_ratio,
                100.0 * r.max_backslip_ratio
            );
            println!(
                "  {} commands, {} failsafe and {} fault events",
                r.commands, r.failsafe_events, r.fault_events
            );
        }
    }
    ExitCode::SUCCESS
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
    fn from_cli(cli: Cli) -> anyhow::Result<Plan> {
        let (args, demo_robots) = match cli.command {
            Cmd::Serve(args) => (args.merged()?, None),
            Cmd::Demo { serve, robots } => {
                let serve = serve.merged()?;
                let robots = robots.or(serve.robots).unwrap_or(1);
                if !(1..=1000).contains(&robots) {
                    bail!("--robots must be between 1 and 1000, got {robots}");
                }
                (serve, Some(robots))
            }
            Cmd::Recover { .. }
            | Cmd::Report { .. }
            | Cmd::Replay(_)
            | Cmd::Router(_)
            | Cmd::Acl { .. } => unreachable_offline(),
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
            bail!("--station-id {station_id:?} may only contain letters, digits, '-', '_' and '.'");
        }
        let positive = |name: &str, v: Option<f64>| match v {
            Some(v) if !(v.is_finite() && v > 0.0) => {
                bail!("--{name} must be a positive number, got {v}")
            }
            _ => Ok(v),
        };
        let split = ground_station::archive::Split {
            max_bytes: positive("split-size-mb", args.split_size_mb)?.map(|mb| (mb * 1e6) as u64),
            max_duration: positive("split-duration-s", args.split_duration_s)?
                .map(std::time::Duration::from_secs_f64),
        };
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
            (None, Some(_)) if args.zenoh.mode != Some(robot_agent::link::ZenohMode::Router) => {
                bail!("--acl needs --mode router: the station enforces it as the site's router")
            }
            (None, Some(acl)) => Some(router_plan(&args.zenoh, Some(acl))?.0),
        };
        let viewer_token = args
            .viewer_token_file
            .as_deref()
            .map(read_token)
            .transpose()?;
        // Last, as it may create the token file: bad input must leave nothing behind.
        let (token, token_path) = match &args.token_file {
            Some(path) => (read_token(path)?, path.clone()),
            None if !bind.ip().is_loopback() => bail!(
                "--bind {bind} is reachable from other machines: give the API token explicitly with --token-file"
            ),
            None => station_token(&archive_dir)?,
        };
        if viewer_token.as_deref() == Some(token.as_str()) {
            bail!(
                "--viewer-token-file holds the station's own token; give viewers a different one"
            );
        }
        let options = StationOptions {
            namespace,
            viewer_token,
            archive_dir: Some(archive_dir),
            split,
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

    async fn run(self) -> anyhow::Result<()> {
        let listener = tokio::net::TcpListener::bind(self.bind)
            .await
            .with_context(|| format!("cannot listen on {}", self.bind))?;
        info!("API token in {}", self.token_path.display());
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let mut agents = Vec::new();
        let session = match (self.zenoh, self.demo_robots) {
            (Some(config), _) => zenoh::open(config).await.map_err(|e| {
                anyhow::anyhow!(
                    "cannot open the Zenoh session: {}",
                    robot_agent::link::plain_zenoh_error(e)
                )
            })?,
            (None, robots) => {
                let endpoint = free_loopback_endpoint()?;
                let hub = loopback_session(Some(&endpoint), None).await?;
                for i in 1..=robots.unwrap_or(1) {
                    let id = format!("r{i}");
                    agents.push(
                        SimAgent::spawn(
                            &endpoint,
                            &self.options.namespace,
                            &id,
                            SimConfig::default(),
                        )
                        .await?,
                    );
                }
                print_welcome(
                    &self.bind,
                    self.options.tls.is_some(),
                    &self.token_path,
                    agents.len(),
                );
                hub
            }
        };
        let station = tokio::spawn(server::run(
            listener,
            session.clone(),
            self.options,
            async {
                let _ = stop_rx.await;
            },
            None,
        ));
        robot_agent::process::shutdown_signal().await;
        // Motors first: the agents stop their rotors before the station goes.
        for agent in agents {
            agent.stop().await;
        }
        let _ = stop_tx.send(());
        station.await.context("station task")??;
        let _ = session.close().await;
        Ok(())
    }
}

fn print_welcome(bind: &SocketAddr, https: bool, token_path: &Path, robots: usize) {
    let scheme = if https { "https" } else { "http" };
    let base = format!("{scheme}://{bind}/api/v1");
    let auth = format!(
        "-H \"Authorization: Bearer $(cat {})\"",
        token_path.display()
    );
    println!("vibrobot demo: ground station with {robots} simulated robot(s) r1..r{robots}");
    println!("API token: {}", token_path.display());
    if https {
        println!("HTTPS: give curl the certificate's authority with --cacert CA.pem (a self-signed certificate is its own)");
    }
    println!();
    println!("  curl {base}/health");
    println!("  curl {auth} {base}/robots");
    println!("  curl {auth} -X POST {base}/robots/r1/command -H 'Content-Type: application/json' -d '{{\"direction\":\"forward\",\"speed\":0.8}}'");
    println!("  curl {auth} {base}/robots/r1");
    println!("  curl {auth} -X POST {base}/robots/r1/command -H 'Content-Type: application/json' -d '{{\"direction\":\"reverse\",\"speed\":0.5}}'");
    println!("  curl {auth} -X POST {base}/robots/r1/stop");
    println!();
    println!("Ctrl-C stops the robots, then the station.");
}
