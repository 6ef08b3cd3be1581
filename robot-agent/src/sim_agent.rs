//! Simulated agents running in this process on loopback Zenoh: what `ground-station
//! demo` starts, and what tests and benchmarks drive.

use crate::backend::{SimBackend, SimHandle};
use crate::control::{Controller, ControllerConfig};
use crate::link::{self, AgentOptions, LinkError, ZenohArgs, ZenohMode};
use sim_backend::{SimConfig, Simulator};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Param(#[from] sim_backend::ParamError),
    #[error("no free loopback port: {0}")]
    Port(std::io::Error),
}

/// Where a loopback session listens when it is given nowhere: a peer left to Zenoh's
/// default would listen on every interface, and the demo's robots would be drivable
/// from the network.
const LOOPBACK_ANY_PORT: &str = "tcp/127.0.0.1:0";

/// The configuration of a loopback-only, scouting-free peer session.
pub fn loopback_config(
    listen: Option<&str>,
    connect: Option<&str>,
) -> Result<zenoh::Config, DemoError> {
    let args = ZenohArgs {
        mode: Some(ZenohMode::Peer),
        listen: vec![listen.unwrap_or(LOOPBACK_ANY_PORT).to_owned()],
        connect: connect.into_iter().map(str::to_owned).collect(),
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    args.to_config()
        .map_err(|e| DemoError::Zenoh(e.to_string()))
}

/// A loopback-only, scouting-free session in `mode` (`Router` listens on `endpoint`,
/// `Client` connects to it and listens nowhere): what the demo runs its fleet on, since
/// a hundred peers would mesh into ten thousand links where clients of one router need
/// one each.
pub fn loopback_hub_config(mode: ZenohMode, endpoint: &str) -> Result<zenoh::Config, DemoError> {
    let (listen, connect) = match mode {
        ZenohMode::Router => (vec![endpoint.to_owned()], Vec::new()),
        _ => (Vec::new(), vec![endpoint.to_owned()]),
    };
    let args = ZenohArgs {
        mode: Some(mode),
        listen,
        connect,
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    let mut config = args
        .to_config()
        .map_err(|e| DemoError::Zenoh(e.to_string()))?;
    if mode == ZenohMode::Client {
        config
            .insert_json5("listen/endpoints", "[]")
            .map_err(|e| DemoError::Zenoh(e.to_string()))?;
    }
    Ok(config)
}

/// A loopback-only, scouting-free peer session.
pub async fn loopback_session(
    listen: Option<&str>,
    connect: Option<&str>,
) -> Result<zenoh::Session, DemoError> {
    zenoh::open(loopback_config(listen, connect)?)
        .await
        .map_err(|e| DemoError::Zenoh(e.to_string()))
}

/// A free TCP endpoint on loopback.
pub fn free_loopback_endpoint() -> Result<String, DemoError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(DemoError::Port)?;
    let port = listener.local_addr().map_err(DemoError::Port)?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// One simulated agent running in this process.
#[derive(Debug)]
pub struct SimAgent {
    pub id: String,
    pub sim: SimHandle,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<link::LoopStats, LinkError>>,
}

/// The resonance controller, tuned for `config`'s robot, on a simulator of it; the handle
/// lets a caller watch or disturb the simulated robot while the controller runs.
pub fn sim_controller(config: SimConfig) -> Result<(Controller, SimHandle), DemoError> {
    let tuning = ControllerConfig::for_robot(&config.robot, &config.motor, &config.sensors);
    let backend = SimBackend::new(Simulator::new(config)?);
    let sim = backend.handle();
    Ok((Controller::new(Box::new(backend), tuning), sim))
}

impl SimAgent {
    /// Starts agent `id` as a Zenoh client of the router at `endpoint` (loopback).
    pub async fn spawn_client(
        endpoint: &str,
        namespace: &str,
        id: &str,
        config: SimConfig,
    ) -> Result<SimAgent, DemoError> {
        let session = zenoh::open(loopback_hub_config(ZenohMode::Client, endpoint)?)
            .await
            .map_err(|e| DemoError::Zenoh(e.to_string()))?;
        SimAgent::spawn_on(session, namespace, id, config)
    }

    /// Starts agent `id` on a session connected to `endpoint`.
    pub async fn spawn(
        endpoint: &str,
        namespace: &str,
        id: &str,
        config: SimConfig,
    ) -> Result<SimAgent, DemoError> {
        let session = loopback_session(None, Some(endpoint)).await?;
        SimAgent::spawn_on(session, namespace, id, config)
    }

    /// Starts agent `id` on `session` (closed when the agent stops).
    pub fn spawn_on(
        session: zenoh::Session,
        namespace: &str,
        id: &str,
        config: SimConfig,
    ) -> Result<SimAgent, DemoError> {
        let (controller, sim) = sim_controller(config)?;
        let options = AgentOptions {
            namespace: namespace.to_owned(),
            ..AgentOptions::new(id)
        };
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let result = link::run(session.clone(), controller, options, async {
                let _ = stopped.await;
            })
            .await;
            let _ = session.close().await;
            result
        });
        Ok(SimAgent {
            id: id.to_owned(),
            sim,
            stop: Some(stop),
            task,
        })
    }

    /// Stops the motor and the agent; returns its loop statistics.
    pub async fn stop(mut self) -> Option<link::LoopStats> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.task.await.ok().and_then(Result::ok)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demos_clients_listen_nowhere_and_its_router_on_loopback() {
        let client = loopback_hub_config(ZenohMode::Client, "tcp/127.0.0.1:7447").unwrap();
        assert_eq!(client.get_json("listen/endpoints").unwrap(), "[]");
        let router = loopback_hub_config(ZenohMode::Router, "tcp/127.0.0.1:7447").unwrap();
        let endpoints = router.get_json("listen/endpoints").unwrap();
        assert!(
            endpoints.contains("127.0.0.1") && !endpoints.contains("0.0.0.0"),
            "{endpoints}"
        );
    }

    #[test]
    fn loopback_sessions_listen_on_loopback_only() {
        for listen in [None, Some("tcp/127.0.0.1:7999")] {
            let config = loopback_config(listen, Some("tcp/127.0.0.1:7447")).unwrap();
            let endpoints = config.get_json("listen/endpoints").unwrap();
            assert!(endpoints.contains("127.0.0.1"), "{endpoints}");
            assert!(
                !endpoints.contains("0.0.0.0") && !endpoints.contains("[::]"),
                "{endpoints}"
            );
        }
    }
}
