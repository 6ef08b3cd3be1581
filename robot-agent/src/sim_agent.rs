//! Simulated agents running in this process on loopback Zenoh: what `ground-station
//! demo` starts, and what tests and benchmarks drive.

use crate::backend::{SimBackend, SimHandle};
use crate::control::{Controller, ControllerConfig};
use crate::link::{self, AgentOptions, LinkError};
use fleet_link::loopback::{loopback_hub_config, loopback_session, LoopbackError};
use fleet_link::ZenohMode;
use sim_backend::{SimConfig, Simulator};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Param(#[from] robot_model::ParamError),
    #[error(transparent)]
    Loopback(#[from] LoopbackError),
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

/// What a simulated robot of `config` says about itself.
fn about(config: &SimConfig) -> link::RobotAbout {
    link::RobotAbout::of(&config.robot, &config.motor, Some(&config.surface))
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
        let options = AgentOptions {
            namespace: namespace.to_owned(),
            ..AgentOptions::new(id)
        };
        SimAgent::spawn_with(session, options, config)
    }

    /// Starts the agent `options` describe on `session` (closed when the agent stops).
    pub fn spawn_with(
        session: zenoh::Session,
        options: AgentOptions,
        config: SimConfig,
    ) -> Result<SimAgent, DemoError> {
        let options = AgentOptions {
            about: options.about.or_else(|| Some(about(&config))),
            ..options
        };
        let (controller, sim) = sim_controller(config)?;
        let id = options.robot_id.clone();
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
            id,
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

/// Simulated robots sharing one Zenoh session and a pool of control threads: what
/// `robot-agent --fleet N` runs, in this process (the demo's robots).
#[derive(Debug)]
pub struct SimFleet {
    pub ids: Vec<String>,
    pub sims: Vec<SimHandle>,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<link::LoopStats, LinkError>>,
}

impl SimFleet {
    /// Starts robots `ids` as one Zenoh client of the router at `endpoint` (loopback),
    /// on `threads` control threads; each simulator gets its own noise seed.
    pub async fn spawn_client(
        endpoint: &str,
        namespace: &str,
        ids: Vec<String>,
        config: SimConfig,
        threads: usize,
    ) -> Result<SimFleet, DemoError> {
        let session = zenoh::open(loopback_hub_config(ZenohMode::Client, endpoint)?)
            .await
            .map_err(|e| DemoError::Zenoh(e.to_string()))?;
        let mut robots = Vec::with_capacity(ids.len());
        let mut sims = Vec::with_capacity(ids.len());
        for (i, id) in ids.iter().enumerate() {
            let mut config = config.clone();
            config.sensors.seed = config.sensors.seed.wrapping_add(i as u64);
            let options = AgentOptions {
                namespace: namespace.to_owned(),
                about: Some(about(&config)),
                ..AgentOptions::new(id.clone())
            };
            let (controller, sim) = sim_controller(config)?;
            robots.push((controller, options));
            sims.push(sim);
        }
        let (stop, stopped) = oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let result = link::run_robots(
                session.clone(),
                robots,
                link::Pools::fleet(threads),
                async {
                    let _ = stopped.await;
                },
            )
            .await;
            let _ = session.close().await;
            result
        });
        Ok(SimFleet {
            ids,
            sims,
            stop: Some(stop),
            task,
        })
    }

    /// Stops every motor and the fleet; its loop statistics, or why it failed.
    pub async fn stop(mut self) -> Result<link::LoopStats, LinkError> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.task
            .await
            .map_err(|e| LinkError::Zenoh(format!("the fleet task was lost: {e}")))?
    }
}
