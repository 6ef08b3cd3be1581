//! `serve`: the station's Zenoh link plus the HTTP API on a listener, until shutdown.

use crate::api::{self, AppState, RateLimiter};
use crate::fleet::Fleet;
use crate::link::{CommandError, StationLink};
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tracing::info;

#[derive(Debug, Clone)]
pub struct StationOptions {
    pub namespace: String,
    pub station_id: String,
    pub token: String,
    /// How long a command waits for the robot's ack before 504.
    pub ack_timeout: Duration,
    /// Command routes: steady rate and burst per client.
    pub commands_per_s: f64,
    pub command_burst: f64,
}

impl StationOptions {
    pub fn new(station_id: impl Into<String>, token: impl Into<String>) -> Self {
        StationOptions {
            namespace: proto::keys::DEFAULT_NAMESPACE.to_owned(),
            station_id: station_id.into(),
            token: token.into(),
            ack_timeout: Duration::from_secs(1),
            commands_per_s: 20.0,
            command_burst: 40.0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Link(#[from] CommandError),
    #[error("HTTP server: {0}")]
    Http(#[from] std::io::Error),
}

/// A running station's shared parts, for tests and the demo.
#[derive(Debug, Clone)]
pub struct StationHandle {
    pub fleet: Arc<Fleet>,
    pub local_addr: SocketAddr,
}

/// Runs the station on `listener` and `session` until `shutdown` resolves. `ready`
/// receives the handle once the API accepts connections.
pub async fn run(
    listener: tokio::net::TcpListener,
    session: zenoh::Session,
    options: StationOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
    ready: Option<tokio::sync::oneshot::Sender<StationHandle>>,
) -> Result<(), ServeError> {
    let fleet = Arc::new(Fleet::default());
    let link = StationLink::start(
        session,
        &options.namespace,
        &options.station_id,
        options.ack_timeout,
        fleet.clone(),
    )
    .await?;
    let app = AppState {
        fleet: fleet.clone(),
        link: Arc::new(link),
        token: options.token.as_str().into(),
        limiter: Arc::new(RateLimiter::new(
            options.commands_per_s,
            options.command_burst,
        )),
    };
    let local_addr = listener.local_addr()?;
    info!(station = %options.station_id, namespace = %options.namespace, "API on http://{local_addr}/api/v1");
    if let Some(ready) = ready {
        let _ = ready.send(StationHandle { fleet, local_addr });
    }
    // Small WebSocket frames must not wait for Nagle's algorithm (40 ms stalls).
    let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("cannot set TCP_NODELAY: {e}");
        }
    });
    axum::serve(
        listener,
        api::router(app).into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown)
    .await?;
    info!(station = %options.station_id, "station stopped");
    Ok(())
}
