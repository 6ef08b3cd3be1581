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
    use robot_agent::sim_agent::SimAgent;
    use sim_backend::SimConfig;

    /// The demo's robots, `r1..rN`.
    #[derive(Debug)]
    pub struct DemoFleet {
        agents: Vec<SimAgent>,
    }

    impl DemoFleet {
        /// Opens the demo's router on a free loopback port and starts `robots` agents
        /// as its clients, listening nowhere (peers would mesh: N² links for N robots).
        pub async fn start(
            namespace: &str,
            robots: usize,
        ) -> anyhow::Result<(zenoh::Session, DemoFleet)> {
            let endpoint = free_loopback_endpoint()?;
            let hub = zenoh::open(loopback_hub_config(ZenohMode::Router, &endpoint)?)
                .await
                .map_err(|e| anyhow::anyhow!("cannot open the demo's Zenoh router: {e}"))?;
            let mut agents = Vec::with_capacity(robots);
            for i in 1..=robots {
                let id = format!("r{i}");
                let agent =
                    SimAgent::spawn_client(&endpoint, namespace, &id, SimConfig::default()).await?;
                agents.push(agent);
            }
            Ok((hub, DemoFleet { agents }))
        }

        pub fn len(&self) -> usize {
            self.agents.len()
        }

        /// Stops every rotor, then every agent.
        pub async fn stop(self) {
            for agent in self.agents {
                agent.stop().await;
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
    let socket = if https { "wss" } else { "ws" };
    println!(
        "Foxglove (Open connection, Foxglove WebSocket): {socket}://{bind}/api/v1/foxglove?access_token=TOKEN"
    );
    println!("  with TOKEN from {}", token_path.display());
    println!();
    println!("Ctrl-C stops the robots, then the station.");
}
