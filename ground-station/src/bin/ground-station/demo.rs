//! `demo`'s simulated robots: real agents (controller, simulator, Zenoh link) in this
//! process, clients of the station's own loopback router. The only reason
//! `ground-station` links `robot-agent`, behind the default feature `demo`.

use std::net::SocketAddr;
use std::path::Path;

#[cfg(feature = "demo")]
pub use fleet::DemoFleet;

#[cfg(feature = "demo")]
mod fleet {
    use fleet_link::loopback::{free_loopback_endpoint, loopback_hub_config};
    use fleet_link::ZenohMode;
    use robot_agent::sim_agent::SimFleet;
    use sim_backend::SimConfig;

    /// The demo's robots, `r1..rN`: one simulated fleet, as `robot-agent --fleet N`.
    #[derive(Debug)]
    pub struct DemoFleet {
        fleet: SimFleet,
    }

    impl DemoFleet {
        /// Opens the demo's router on a free loopback port and starts `robots` simulated
        /// robots on one client session of it (listening nowhere).
        pub async fn start(
            namespace: &str,
            robots: usize,
        ) -> anyhow::Result<(zenoh::Session, DemoFleet)> {
            let endpoint = free_loopback_endpoint()?;
            let hub = zenoh::open(loopback_hub_config(ZenohMode::Router, &endpoint)?)
                .await
                .map_err(|e| anyhow::anyhow!("cannot open the demo's Zenoh router: {e}"))?;
            let ids = (1..=robots).map(|i| format!("r{i}")).collect();
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(4));
            let fleet =
                SimFleet::spawn_client(&endpoint, namespace, ids, SimConfig::default(), threads)
                    .await?;
            Ok((hub, DemoFleet { fleet }))
        }

        pub fn len(&self) -> usize {
            self.fleet.ids.len()
        }

        /// Stops every rotor, then the fleet.
        pub async fn stop(self) {
            if let Err(e) = self.fleet.stop().await {
                tracing::warn!("the demo's robots: {e}");
            }
        }
    }
}

/// A build without the `demo` feature has no `demo` command; this type stands in so that
/// `serve` reads the same either way.
#[cfg(not(feature = "demo"))]
#[derive(Debug)]
pub struct DemoFleet;

#[cfg(not(feature = "demo"))]
impl DemoFleet {
    pub async fn start(_: &str, _: usize) -> anyhow::Result<(zenoh::Session, DemoFleet)> {
        anyhow::bail!("this ground-station was built without the `demo` feature")
    }

    pub fn len(&self) -> usize {
        0
    }

    pub async fn stop(self) {}
}

pub fn print_welcome(bind: &SocketAddr, https: bool, token_path: &Path, robots: usize) {
    let scheme = if https { "https" } else { "http" };
    let base = format!("{scheme}://{bind}/api/v1");
    let auth = format!(
        "-H \"Authorization: Bearer $(cat {})\"",
        token_path.display()
    );
    cli_support::outln!(
        "vibrobot demo: ground station with {robots} simulated robot(s) r1..r{robots}"
    );
    cli_support::outln!("API token: {}", token_path.display());
    if https {
        cli_support::outln!("HTTPS: give curl the certificate's authority with --cacert CA.pem (a self-signed certificate is its own)");
    }
    cli_support::outln!();
    cli_support::outln!("  curl {base}/health");
    cli_support::outln!("  curl {auth} {base}/robots");
    cli_support::outln!("  curl {auth} -X POST {base}/robots/r1/command -H 'Content-Type: application/json' -d '{{\"direction\":\"forward\",\"speed\":0.8}}'");
    cli_support::outln!("  curl {auth} {base}/robots/r1");
    cli_support::outln!("  curl {auth} {base}/robots/r1/info          # asked of the robot: its agent, settings, robot.toml");
    cli_support::outln!("  curl {auth} -X POST {base}/robots/r1/command -H 'Content-Type: application/json' -d '{{\"direction\":\"reverse\",\"speed\":0.5}}'");
    cli_support::outln!("  curl {auth} -X POST {base}/robots/r1/stop");
    cli_support::outln!("  curl {auth} -X POST {base}/fleet/stop          # every robot at once");
    cli_support::outln!("  curl {auth} -X POST {base}/missions -d '{{\"label\":\"gravel-3\"}}'   # a new mission file, named");
    cli_support::outln!();
    let socket = if https { "wss" } else { "ws" };
    cli_support::outln!(
        "Foxglove (Open connection, Foxglove WebSocket): {socket}://{bind}/api/v1/foxglove?access_token=TOKEN"
    );
    cli_support::outln!("  with TOKEN from {}", token_path.display());
    cli_support::outln!();
    cli_support::outln!("Ctrl-C stops the robots, then the station.");
}
