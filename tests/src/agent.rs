//! Helpers shared by the agent's Zenoh tests: loopback sessions, an agent in process,
//! and a minimal ground station.
#![allow(
    dead_code,
    missing_debug_implementations,
    clippy::unwrap_used,
    clippy::expect_used
)]

use crate::free_port;
use fleet_link::{ZenohArgs, ZenohMode};
use proto::{keys, Ack, Command, CommandKind, Heartbeat};
use robot_agent::backend::SimHandle;
use robot_agent::link::{AgentOptions, LoopStats};
use robot_agent::metrics::AgentMetrics;
use robot_agent::sim_agent::SimAgent;
use sim_backend::SimConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::time::timeout;

pub use crate::WAIT;

pub async fn session(listen: Option<&str>, connect: Option<&str>) -> zenoh::Session {
    let args = ZenohArgs {
        mode: Some(ZenohMode::Peer),
        listen: listen.into_iter().map(str::to_owned).collect(),
        connect: connect.into_iter().map(str::to_owned).collect(),
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    timeout(WAIT, zenoh::open(args.to_config().unwrap()))
        .await
        .unwrap()
        .unwrap()
}

pub struct Agent {
    pub endpoint: String,
    pub sim: SimHandle,
    agent: SimAgent,
}

impl Agent {
    /// A simulated agent whose session listens on a free loopback port.
    pub async fn start(ns: &str, id: &str) -> Agent {
        Agent::start_with(ns, id, None).await
    }

    /// As [`Agent::start`], keeping the agent's metrics (as `--metrics-bind` would).
    pub async fn start_metered(ns: &str, id: &str) -> (Agent, Arc<AgentMetrics>) {
        let metrics = Arc::new(AgentMetrics::new(id));
        (
            Agent::start_with(ns, id, Some(metrics.clone())).await,
            metrics,
        )
    }

    async fn start_with(ns: &str, id: &str, metrics: Option<Arc<AgentMetrics>>) -> Agent {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let session = session(Some(&endpoint), None).await;
        let options = AgentOptions {
            namespace: ns.to_owned(),
            metrics,
            ..AgentOptions::new(id)
        };
        let agent = SimAgent::spawn_with(session, options, SimConfig::default()).unwrap();
        Agent {
            endpoint,
            sim: agent.sim.clone(),
            agent,
        }
    }

    pub async fn shut_down(self) -> LoopStats {
        timeout(WAIT, self.agent.stop()).await.unwrap().unwrap()
    }
}

/// A minimal ground station: sends commands and heartbeats.
pub struct Station {
    pub session: zenoh::Session,
    pub ns: String,
    pub id: String,
    pub beating: Arc<AtomicBool>,
    pub next_command_id: u64,
}

impl Station {
    pub async fn connect(agent: &Agent, ns: &str, id: &str) -> Station {
        Station::connect_to(&agent.endpoint, ns, id).await
    }

    pub async fn connect_to(endpoint: &str, ns: &str, id: &str) -> Station {
        let session = session(None, Some(endpoint)).await;
        let beating = Arc::new(AtomicBool::new(true));
        let (s, flag, ns_owned, id_owned) = (
            session.clone(),
            beating.clone(),
            ns.to_owned(),
            id.to_owned(),
        );
        tokio::spawn(async move {
            let key = keys::station_heartbeat(&ns_owned, &id_owned);
            let publisher = s.declare_publisher(key).await.unwrap();
            let mut seq = 0;
            loop {
                if flag.load(Ordering::SeqCst) {
                    let beat = Heartbeat {
                        station_id: id_owned.clone(),
                        seq,
                        t_ns: 0,
                    };
                    if publisher.put(proto::encode(&beat).unwrap()).await.is_err() {
                        return;
                    }
                    seq += 1;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
        Station {
            session,
            ns: ns.to_owned(),
            id: id.to_owned(),
            beating,
            next_command_id: 1,
        }
    }

    pub async fn send_raw(&self, robot: &str, payload: Vec<u8>) -> Ack {
        let replies = self
            .session
            .get(keys::robot_command(&self.ns, robot, &self.id))
            .payload(payload)
            .timeout(Duration::from_secs(2))
            .await
            .unwrap();
        let reply = timeout(WAIT, replies.recv_async()).await.unwrap().unwrap();
        proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap()
    }

    pub async fn command(&mut self, robot: &str, kind: CommandKind) -> Ack {
        let command = Command {
            command_id: self.next_command_id,
            station_id: self.id.clone(),
            kind,
            sent_unix_ns: 0,
        };
        self.next_command_id += 1;
        let ack = self.send_raw(robot, proto::encode(&command).unwrap()).await;
        assert_eq!(ack.command_id, command.command_id);
        ack
    }

    /// Sends commands until the agent's queryable answers (the link may still be forming).
    pub async fn command_when_ready(&mut self, robot: &str, kind: CommandKind) -> Ack {
        let deadline = Instant::now() + WAIT;
        loop {
            let command = Command {
                command_id: self.next_command_id,
                station_id: self.id.clone(),
                kind,
                sent_unix_ns: 0,
            };
            self.next_command_id += 1;
            let replies = self
                .session
                .get(keys::robot_command(&self.ns, robot, &self.id))
                .payload(proto::encode(&command).unwrap())
                .timeout(Duration::from_millis(500))
                .await
                .unwrap();
            if let Ok(reply) = replies.recv_async().await {
                return proto::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
            }
            assert!(Instant::now() < deadline, "agent never answered");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}
