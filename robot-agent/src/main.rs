//! `robot-agent`: the resonance controller, a backend and the Zenoh link, on the robot
//! computer. See `robot-agent --help`.

use anyhow::bail;
use robot_agent::backend::{check_serial_device, Backend, SerialBackend, SimBackend};
use robot_agent::cli::{BackendArg, Cli};
use robot_agent::control::{Controller, ControllerConfig};
use robot_agent::link::{self, AgentOptions};
use robot_model::RobotFile;
use sim_backend::{SimConfig, Simulator};
use std::process::ExitCode;
use std::time::Duration;
use tracing::info;

fn main() -> ExitCode {
    let cli: Cli = match cli_support::parse_or_exit("robot-agent") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    // Held to the end: its drop writes the last queued log lines.
    let _logs = cli_support::init_tracing();
    let setup = match Setup::from_cli(cli) {
        Ok(setup) => setup,
        Err(e) => {
            let e = cli_support::blamed(&format!("{e:#}"));
            cli_support::eprint_after_logs(&format!("robot-agent: error: {e}"));
            return ExitCode::from(2);
        }
    };
    cli_support::run_async("robot-agent", setup.run())
}

/// Everything checked before anything starts.
struct Setup {
    options: AgentOptions,
    /// Where the session listens and connects, for the start-up log.
    endpoints: String,
    backend_name: &'static str,
    zenoh: zenoh::Config,
    controller: Controller,
    /// `--fleet`'s robots after the first.
    others: Vec<(Controller, AgentOptions)>,
    metrics_bind: Option<std::net::SocketAddr>,
}

/// The most robots one `--fleet` process simulates (a station holds 2048).
const MAX_FLEET: usize = 2048;

/// The id of `--fleet`'s robot `i` (from 1).
fn fleet_id(cli: &Cli, i: usize) -> String {
    format!("{}{i}", cli.fleet_prefix.as_deref().unwrap_or("r"))
}

impl Setup {
    fn from_cli(mut cli: Cli) -> anyhow::Result<Setup> {
        // A fleet file: its first robot is set up as the agent's own, the rest as others.
        let members = match &cli.fleet_file {
            None => None,
            Some(path) => {
                if cli.fleet.is_some() || cli.fleet_prefix.is_some() {
                    bail!("--fleet-file names its robots itself: drop --fleet and --fleet-prefix");
                }
                if cli.id.is_some() || cli.robot.is_some() || cli.surface.is_some() {
                    bail!("--fleet-file gives each group its robot and surface: drop --id, --robot and --surface");
                }
                if cli.backend != Some(BackendArg::Sim) {
                    bail!("--fleet-file simulates robots: it needs --backend sim");
                }
                let members = robot_agent::fleet_file::load(path, MAX_FLEET)?;
                cli.id = members.first().map(|m| m.id.clone());
                cli.surface = members.first().and_then(|m| m.surface.clone());
                Some(members)
            }
        };
        if let Some(n) = cli.fleet {
            if !(1..=MAX_FLEET).contains(&n) {
                bail!("--fleet must be 1 to {MAX_FLEET}, got {n}");
            }
            if cli.backend != Some(BackendArg::Sim) {
                bail!("--fleet simulates robots: it needs --backend sim");
            }
            if cli.id.is_some() {
                bail!("--fleet names its robots PREFIX1..PREFIXN (--fleet-prefix): drop --id");
            }
        } else if cli.fleet_prefix.is_some() {
            bail!("--fleet-prefix names the robots of --fleet N; without --fleet use --id");
        }
        let Some(id) = cli
            .id
            .clone()
            .or_else(|| cli.fleet.map(|_| fleet_id(&cli, 1)))
        else {
            bail!("--id is required (the robot's name in the fleet, e.g. --id r1)");
        };
        if let Some(n) = cli.fleet {
            let last = fleet_id(&cli, n);
            for made in [&id, &last] {
                if let Some(why) = proto::keys::robot_id_refusal(made) {
                    bail!("--fleet-prefix makes ids such as {made:?}, which {why}");
                }
            }
        }
        if let Some(why) = proto::keys::robot_id_refusal(&id) {
            bail!("--id {id:?} {why}");
        }
        let file = match (&members, &cli.robot) {
            (Some(members), _) => members[0].robot.clone(),
            (None, Some(path)) => RobotFile::load(path)?,
            (None, None) => RobotFile::default(),
        };
        file.validate(cli.surface.as_deref())?;
        if let Some(limit) = cli.backslip_limit {
            if !(limit > 0.0 && limit <= 1.0) {
                bail!("--backslip-limit must be above 0 and at most 1 (a share of the distance rolled), got {limit:?}");
            }
        }
        // The agent's settings on top of a robot's own description.
        let tuned = |file: &RobotFile| {
            let mut config = ControllerConfig::for_robot(&file.robot, &file.motor, &file.sensors);
            if let Some(limit) = cli.backslip_limit {
                config.backslip_limit = limit;
            }
            config.travel_limits = cli.travel_limits;
            config
        };
        let controller_config = tuned(&file);
        let mut sim_config: Option<SimConfig> = None;
        let backend: Box<dyn Backend> = match cli.backend {
            None => bail!("--backend is required: sim or serial"),
            Some(BackendArg::Serial) => {
                let Some(device) = &cli.device else {
                    bail!("--backend serial needs --device, e.g. --device /dev/ttyUSB0");
                };
                let baud = cli.baud.unwrap_or(921_600);
                if baud < 460_800 {
                    bail!("--baud {baud} is too slow for 500 samples/s; use 460800 or more");
                }
                // FTDI's fastest (FT232H) is 12 Mbaud; a number past it is a typo.
                if baud > 12_000_000 {
                    bail!("--baud {baud} is faster than any serial adapter runs; the board's is 921600");
                }
                check_serial_device(device)?;
                Box::new(SerialBackend::open(device, baud))
            }
            Some(BackendArg::Sim) => {
                let config = SimConfig {
                    robot: file.robot,
                    motor: file.motor,
                    surface: file.surface(cli.surface.as_deref())?,
                    sensors: file.sensors,
                    ..SimConfig::default()
                };
                sim_config = Some(config.clone());
                Box::new(SimBackend::new(Simulator::new(config)?))
            }
        };
        let backend_name = match cli.backend {
            Some(BackendArg::Serial) => "serial",
            _ => "sim",
        };
        let telemetry_hz = cli.telemetry_hz.unwrap_or(50.0);
        // A state leaves at most once a control period: a faster rate would not be kept.
        let period = robot_agent::link::CONTROL_PERIOD;
        let (min, max) = (
            robot_agent::link::MIN_TELEMETRY_HZ,
            1.0 / period.as_secs_f64(),
        );
        if !(min..=max).contains(&telemetry_hz) {
            bail!(
                "--telemetry-hz must be {min} to {max} (a state each {} ms control period at most), got {telemetry_hz:?}",
                period.as_millis()
            );
        }
        let failsafe_ms = cli.failsafe_timeout_ms.unwrap_or(500);
        // Above a minute the watchdog no longer guards a teleoperated robot: a lost link
        // would leave it driving blind for longer than anyone would wait for it.
        if !(20..=60_000).contains(&failsafe_ms) {
            bail!("--failsafe-timeout-ms must be 20 (two control periods) to 60000 (a minute), got {failsafe_ms}");
        }
        // A fleet's robots share one registry, each robot's series labelled with its id.
        let fleet_ids: Option<Vec<String>> = match (&members, cli.fleet) {
            (Some(members), _) => Some(members.iter().map(|m| m.id.clone()).collect()),
            (None, Some(n)) => Some((1..=n).map(|i| fleet_id(&cli, i)).collect()),
            (None, None) => None,
        };
        let metrics = cli.metrics_bind.map(|_| {
            std::sync::Arc::new(match &fleet_ids {
                Some(ids) => robot_agent::metrics::AgentMetrics::fleet(ids),
                None => robot_agent::metrics::AgentMetrics::new(&id),
            })
        });
        let options = AgentOptions {
            namespace: cli.zenoh.namespace()?,
            telemetry_hz,
            failsafe_timeout: Duration::from_millis(failsafe_ms),
            metrics,
            realtime_priority: cli.realtime_priority,
            about: Some(link::RobotAbout::of(
                &file.robot,
                &file.motor,
                sim_config.as_ref().map(|sim| &sim.surface),
            )),
            ..AgentOptions::new(id)
        };
        let zenoh = cli.zenoh.to_config()?;
        // The rest of the fleet: the same robot, each with its own simulator and noise.
        let mut others = Vec::new();
        for (i, member) in members.iter().flatten().enumerate().skip(1) {
            let mut config = SimConfig {
                robot: member.robot.robot,
                motor: member.robot.motor,
                surface: member.robot.surface(member.surface.as_deref())?,
                sensors: member.robot.sensors,
                ..SimConfig::default()
            };
            config.sensors.seed = config.sensors.seed.wrapping_add(i as u64);
            let about = link::RobotAbout::of(&config.robot, &config.motor, Some(&config.surface));
            let backend = Box::new(SimBackend::new(Simulator::new(config)?));
            let options = AgentOptions {
                robot_id: member.id.clone(),
                about: Some(about),
                ..options.clone()
            };
            others.push((Controller::new(backend, tuned(&member.robot)), options));
        }
        if let (Some(n), Some(sim)) = (cli.fleet, sim_config.as_ref()) {
            for i in 2..=n {
                let mut config = sim.clone();
                config.sensors.seed = config.sensors.seed.wrapping_add(i as u64);
                let backend = Box::new(SimBackend::new(Simulator::new(config)?));
                let options = AgentOptions {
                    robot_id: fleet_id(&cli, i),
                    ..options.clone()
                };
                others.push((Controller::new(backend, controller_config.clone()), options));
            }
        }
        Ok(Setup {
            others,
            options,
            endpoints: fleet_link::describe_endpoints(&zenoh),
            zenoh,
            backend_name,
            controller: Controller::new(backend, controller_config.clone()),
            metrics_bind: cli.metrics_bind,
        })
    }

    async fn run(self) -> anyhow::Result<()> {
        if let (Some(addr), Some(metrics)) = (self.metrics_bind, self.options.metrics.clone()) {
            let listener = tokio::net::TcpListener::bind(addr)
                .await
                .map_err(|e| anyhow::anyhow!("--metrics-bind {addr}: {e}"))?;
            info!("metrics on http://{}/metrics", listener.local_addr()?);
            // Ends with the process: a scrape never holds up the stop.
            tokio::spawn(robot_agent::metrics::http::run(
                listener,
                metrics,
                std::future::pending(),
            ));
        }
        // The log says when the robot's links come and go.
        let metrics = self.options.metrics.clone();
        let links = move |routers, peers| {
            if let Some(metrics) = &metrics {
                metrics.zenoh_links(routers, peers);
            }
        };
        let session = fleet_link::link_watch::open_watched(self.zenoh, links)
            .await
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot open the Zenoh session: {}",
                    fleet_link::plain_zenoh_error(e)
                )
            })?;
        info!(
            robot = %self.options.robot_id,
            backend = self.backend_name,
            namespace = %self.options.namespace,
            zid = %session.zid(),
            "robot agent up; {}",
            self.endpoints
        );
        let stats = if self.others.is_empty() {
            link::run(
                session.clone(),
                self.controller,
                self.options,
                cli_support::shutdown_signal(),
            )
            .await?
        } else {
            // One priority for the pool, whichever robots it steps.
            let realtime_priority = self.options.realtime_priority;
            let mut robots = vec![(self.controller, self.options)];
            robots.extend(self.others);
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(4));
            info!(robots = robots.len(), threads, "simulated fleet up");
            link::run_robots(
                session.clone(),
                robots,
                link::Pools {
                    realtime_priority,
                    ..link::Pools::fleet(threads)
                },
                cli_support::shutdown_signal(),
            )
            .await?
        };
        let quantile = |q| stats.lateness.quantile_us(q).unwrap_or(0);
        info!(
            ticks = stats.ticks,
            states = stats.states_published,
            lateness_p50_us = quantile(0.5),
            lateness_p99_us = quantile(0.99),
            lateness_max_us = stats.lateness.max_us(),
            sleeps = stats.sleeps,
            realtime_given_up = stats.realtime_given_up,
            "control ticks since start"
        );
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
        Ok(())
    }
}
