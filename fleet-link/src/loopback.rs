//! Loopback-only, scouting-free Zenoh sessions: what `demo`, the tests and the
//! benchmarks run on, so that nothing they start can be reached from the network.

use crate::zenoh_args::{ZenohArgs, ZenohMode};

/// A loopback session that could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LoopbackError {
    #[error("zenoh: {0}")]
    Zenoh(String),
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
) -> Result<zenoh::Config, LoopbackError> {
    let args = ZenohArgs {
        mode: Some(ZenohMode::Peer),
        listen: vec![listen.unwrap_or(LOOPBACK_ANY_PORT).to_owned()],
        connect: connect.into_iter().map(str::to_owned).collect(),
        no_multicast_scouting: true,
        ..ZenohArgs::default()
    };
    args.to_config()
        .map_err(|e| LoopbackError::Zenoh(e.to_string()))
}

/// A loopback-only, scouting-free session in `mode` (`Router` listens on `endpoint`,
/// `Client` connects to it and listens nowhere): what the demo runs its fleet on, since
/// a hundred peers would mesh into ten thousand links where clients of one router need
/// one each.
pub fn loopback_hub_config(
    mode: ZenohMode,
    endpoint: &str,
) -> Result<zenoh::Config, LoopbackError> {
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
        .map_err(|e| LoopbackError::Zenoh(e.to_string()))?;
    if mode == ZenohMode::Client {
        config
            .insert_json5("listen/endpoints", "[]")
            .map_err(|e| LoopbackError::Zenoh(e.to_string()))?;
    }
    Ok(config)
}

/// A loopback-only, scouting-free peer session.
pub async fn loopback_session(
    listen: Option<&str>,
    connect: Option<&str>,
) -> Result<zenoh::Session, LoopbackError> {
    zenoh::open(loopback_config(listen, connect)?)
        .await
        .map_err(|e| LoopbackError::Zenoh(e.to_string()))
}

/// A free TCP endpoint on loopback.
pub fn free_loopback_endpoint() -> Result<String, LoopbackError> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").map_err(LoopbackError::Port)?;
    let port = listener.local_addr().map_err(LoopbackError::Port)?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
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
