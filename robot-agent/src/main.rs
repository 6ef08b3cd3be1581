//! `robot-agent`: the resonance controller, a backend and the Zenoh link, on the robot
//! computer. See `robot-agent --help`.

use anyhow::bail;
use clap::{Parser, ValueEnum};
use fleet_link::ZenohArgs;
use robot_agent::backend::{Backend, SerialBackend, SimBackend};
use robot_agent::control::{Controller, ControllerConfig};
use robot_agent::link::{self, AgentOptions};
use robot_model::RobotFile;
use sim_backend::{SimConfig, Simulator};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use tracing::info;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum BackendArg {
    /// The simulator, in real time, in this process
    Sim,
    /// A motor board on a serial line
    Serial,
}

#[derive(Debug, Parser, Default)]
#[command(
    name = "robot-agent",
    version,
    about = "Runs the resonance controller of a vibration-propelled robot and links it to ground stations over Zenoh",
    after_help = "Every flag is also a key of --config FILE.toml (dashes as underscores) and a\nVIBROBOT_* variable; flags win over variables, variables over the file.\n\nExample:\n  robot-agent --id r1 --backend sim --surface tarmac --listen tcp/0.0.0.0:7447"
)]
struct Cli {
    /// Robot id, unique in the fleet (letters, digits, '-', '_', '.')
    #[arg(long)]
    id: Option<String>,
    /// Where commands go and samples come from
    #[arg(long, value_enum)]
    backend: Option<BackendArg>,
    /// Robot, motor, surface and sensor parameters (robot.toml)
    #[arg(long, value_name = "FILE")]
    robot: Option<PathBuf>,
    /// Ground the simulated robot stands on: pv, tarmac or cement
    #[arg(long, value_name = "NAME")]
    surface: Option<String>,
    /// Serial device of the motor board (--backend serial)
    #[arg(long, value_name = "DEV")]
    device: Option<PathBuf>,
    /// Serial baud rate (--backend serial)
    #[arg(long, value_name = "N")]
    baud: Option<u32>,
    /// Stop the motor when the commanding station is silent this long [default: 500]
    #[arg(long, value_name = "N")]
    failsafe_timeout_ms: Option<u64>,
    /// State messages per second [default: 50]
    #[arg(long, value_name = "N")]
    telemetry_hz: Option<f64>,
    /// Back-slip, as a share of the distance rolled, above which the controller eases the
    /// drive; more buys speed under load at the cost of odometry and energy [default: 0.02]
    #[arg(long, value_name = "RATIO")]
    backslip_limit: Option<f64>,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// TOML file whose keys mirror these flags
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli: Cli = match cli_support::parse_or_exit("robot-agent") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    cli_support::init_tracing();
    let setup = match Setup::from_cli(cli) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("robot-agent: error: {e:#}");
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
}

impl Setup {
    fn from_cli(cli: Cli) -> anyhow::Result<Setup> {
        let Some(id) = cli.id.clone() else {
            bail!("--id is required (the robot's name in the fleet, e.g. --id r1)");
        };
        if !proto::keys::is_valid_id(&id) {
            bail!("--id {id:?} must be {}", proto::keys::ID_RULE);
        }
        let file = match &cli.robot {
            Some(path) => RobotFile::load(path)?,
            None => RobotFile::default(),
        };
        file.validate(cli.surface.as_deref())?;
        let mut controller_config =
            ControllerConfig::for_robot(&file.robot, &file.motor, &file.sensors);
        if let Some(limit) = cli.backslip_limit {
            if !(limit > 0.0 && limit <= 1.0) {
                bail!("--backslip-limit must be above 0 and at most 1 (a share of the distance rolled), got {limit}");
            }
            controller_config.backslip_limit = limit;
        }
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
                Box::new(SimBackend::new(Simulator::new(config)?))
            }
        };
        let backend_name = match cli.backend {
            Some(BackendArg::Serial) => "serial",
            _ => "sim",
        };
        let telemetry_hz = cli.telemetry_hz.unwrap_or(50.0);
        if !(telemetry_hz.is_finite() && telemetry_hz > 0.0 && telemetry_hz <= 1000.0) {
            bail!("--telemetry-hz must be between 0 and 1000, got {telemetry_hz}");
        }
        let failsafe_ms = cli.failsafe_timeout_ms.unwrap_or(500);
        if failsafe_ms < 20 {
            bail!("--failsafe-timeout-ms must be at least 20 (two control periods), got {failsafe_ms}");
        }
        let options = AgentOptions {
            namespace: cli.zenoh.namespace()?,
            telemetry_hz,
            failsafe_timeout: Duration::from_millis(failsafe_ms),
            ..AgentOptions::new(id)
        };
        let zenoh = cli.zenoh.to_config()?;
        Ok(Setup {
            options,
            endpoints: fleet_link::describe_endpoints(&zenoh),
            zenoh,
            backend_name,
            controller: Controller::new(backend, controller_config),
        })
    }

    async fn run(self) -> anyhow::Result<()> {
        let session = zenoh::open(self.zenoh).await.map_err(|e| {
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
        link::run(
            session.clone(),
            self.controller,
            self.options,
            cli_support::shutdown_signal(),
        )
        .await?;
        session
            .close()
            .await
            .map_err(|e| anyhow::anyhow!("closing the Zenoh session: {e}"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// The only test of this program's own binary: it sets process environment variables.
    #[test]
    fn every_flag_is_a_config_key_and_a_variable_and_documented() {
        let doc = include_str!("../../docs/interfaces.md");
        match cli_support::audit::check_program(super::Cli::command(), doc) {
            Ok(settings) => assert!(!settings.is_empty()),
            Err(problem) => panic!("{problem}"),
        }
    }
}
