//! `serve`: the station's Zenoh link plus the HTTP API on a listener, until shutdown.

use crate::api::{self, AppState, BucketConfig, RateLimiter};
use crate::archive::Archive;
use crate::fleet::Fleet;
use crate::http_server::{HttpLimits, Routes};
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
    /// A token that may only watch (GET routes, WebSocket feeds).
    pub viewer_token: Option<String>,
    /// How long a command waits for the robot's ack before 504.
    pub ack_timeout: Duration,
    /// Commands (stops excepted): steady rate and burst per connection ...
    pub commands_per_s: f64,
    pub command_burst: f64,
    /// ... and for the station token over all its connections together.
    pub token_commands_per_s: f64,
    pub token_command_burst: f64,
    /// Connection cap and timeouts of the API.
    pub http: HttpLimits,
    /// Where missions are recorded; `None` records nothing.
    pub archive_dir: Option<std::path::PathBuf>,
    /// When to continue a mission in a new file.
    pub split: crate::archive::Split,
    /// Keep the complete missions within this many bytes, deleting the oldest.
    pub archive_max_bytes: Option<u64>,
    /// The label of the mission recorded from start (`--mission-label`).
    pub mission_label: Option<crate::archive::MissionLabel>,
    /// Serve HTTPS with this config instead of plain HTTP.
    pub tls: Option<Arc<rustls::ServerConfig>>,
    /// Browser origins (`https://ops.example.com`) allowed to open WebSockets besides
    /// the station's own.
    pub allowed_origins: Vec<String>,
    /// How long the duplicate-id probe waits for a first Zenoh link before it listens
    /// (`link::LINK_WAIT`); zero where none is expected (a listening station, the demo).
    pub link_wait: Duration,
    /// The most states a second taken from one live robot (`state_rate.rs`; no flag:
    /// tests that stand one robot in for a fleet's traffic raise it).
    pub states_per_robot_s: f64,
}

impl StationOptions {
    pub fn new(station_id: impl Into<String>, token: impl Into<String>) -> Self {
        StationOptions {
            namespace: proto::keys::DEFAULT_NAMESPACE.to_owned(),
            station_id: station_id.into(),
            token: token.into(),
            viewer_token: None,
            ack_timeout: Duration::from_secs(1),
            commands_per_s: 20.0,
            command_burst: 40.0,
            token_commands_per_s: 100.0,
            token_command_burst: 200.0,
            http: HttpLimits::default(),
            archive_dir: None,
            split: crate::archive::Split::default(),
            archive_max_bytes: None,
            mission_label: None,
            tls: None,
            allowed_origins: Vec::new(),
            link_wait: crate::link::LINK_WAIT,
            states_per_robot_s: crate::state_rate::MAX_STATES_PER_S,
        }
    }
}

/// Why the station could not start or serve. The variants that say their cause in
/// their own message do not also give it as their `source`: a program printing the
/// chain (`{:#}`) said it twice.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Link(#[from] CommandError),
    #[error("HTTP server: {0}")]
    Http(std::io::Error),
    #[error("mission archive: {0}")]
    Archive(crate::archive::ArchiveError),
    /// The blocking task that opens the archive did not finish (it panicked).
    #[error("opening the mission archive: {0}")]
    OpeningArchive(tokio::task::JoinError),
}

impl From<std::io::Error> for ServeError {
    fn from(e: std::io::Error) -> Self {
        ServeError::Http(e)
    }
}

impl From<crate::archive::ArchiveError> for ServeError {
    fn from(e: crate::archive::ArchiveError) -> Self {
        ServeError::Archive(e)
    }
}

impl From<tokio::task::JoinError> for ServeError {
    fn from(e: tokio::task::JoinError) -> Self {
        ServeError::OpeningArchive(e)
    }
}

/// A running station's shared parts, for tests and the demo.
#[derive(Debug, Clone)]
pub struct StationHandle {
    pub fleet: Arc<Fleet>,
    pub local_addr: SocketAddr,
    pub archive: Option<Arc<Archive>>,
}

/// Runs the station on `listener` and `session` until `shutdown` resolves. The API
/// answers from the start: `/ready` is 503 until the station is up. `ready` receives
/// the handle once the whole API is.
pub async fn run(
    listener: tokio::net::TcpListener,
    session: zenoh::Session,
    options: StationOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
    ready: Option<tokio::sync::oneshot::Sender<StationHandle>>,
) -> Result<(), ServeError> {
    let local_addr = listener.local_addr()?;
    let per_connection = BucketConfig {
        per_second: options.commands_per_s,
        burst: options.command_burst,
    };
    let phase: api::starting::Phase = Arc::new(std::sync::Mutex::new(
        "checking that no other station beats under its id".to_owned(),
    ));
    let (routes, live) = Routes::staged(api::starting::router(phase.clone()));
    // A start-up that fails stops the API it opened.
    let (abort, aborted) = tokio::sync::oneshot::channel::<()>();
    let closing = Arc::new(api::closing::Closing::default());
    let sockets_told = closing.clone();
    let http = tokio::spawn(crate::http_server::serve(
        listener,
        options.tls.clone(),
        routes,
        options.http,
        per_connection,
        async move {
            tokio::select! {
                () = shutdown => {}
                _ = aborted => {}
            }
            sockets_told.begin();
        },
    ));
    let started = start(session, &options, per_connection, &phase, closing.clone()).await;
    let (app, archive) = match started {
        Ok(started) => started,
        Err(e) => {
            let _ = abort.send(());
            let _ = http.await;
            return Err(e);
        }
    };
    let fleet = app.fleet.clone();
    let replays = app.replays.clone();
    let _ = live.set(api::router(app));
    let scheme = if options.tls.is_some() {
        "https"
    } else {
        "http"
    };
    info!(station = %options.station_id, namespace = %options.namespace, "API on {scheme}://{local_addr}/api/v1");
    if let Some(ready) = ready {
        let _ = ready.send(StationHandle {
            fleet,
            local_addr,
            archive: archive.clone(),
        });
    }
    let served = http
        .await
        .map_err(|e| ServeError::Http(std::io::Error::other(e.to_string())));
    // The WebSocket sessions' Close frames go out before the process may end.
    closing.sessions_ended().await;
    // Their threads are not the runtime's: they are told to end.
    replays.stop_all();
    let served = served?;
    // A clean stop leaves a fully indexed file.
    if let Some(archive) = archive {
        if let Some(name) = archive.stop_mission()? {
            info!(mission = %name, "mission archive closed");
        }
    }
    served?;
    info!(station = %options.station_id, "station stopped");
    Ok(())
}

fn set_phase(phase: &api::starting::Phase, what: &str) {
    *phase.lock().unwrap_or_else(|p| p.into_inner()) = what.to_owned();
}

/// Everything before the API proper: the id probe, the archive, the Zenoh link.
async fn start(
    session: zenoh::Session,
    options: &StationOptions,
    per_connection: BucketConfig,
    phase: &api::starting::Phase,
    closing: Arc<api::closing::Closing>,
) -> Result<(AppState, Option<Arc<Archive>>), ServeError> {
    crate::link::refuse_duplicate_station_id(
        &session,
        &options.namespace,
        &options.station_id,
        options.link_wait,
    )
    .await?;
    let fleet = Arc::new(Fleet::default());
    let archive = match &options.archive_dir {
        Some(dir) => {
            set_phase(phase, "opening the archive (repairing truncated missions)");
            let dir = dir.clone();
            let (split, max_bytes) = (options.split, options.archive_max_bytes);
            let label = options.mission_label.clone();
            let archive = tokio::task::spawn_blocking(move || {
                let archive = Archive::open(&dir)?.with_split(split);
                let archive = match max_bytes {
                    Some(bytes) => archive.with_size_limit(bytes),
                    None => archive,
                };
                archive.start_mission(label)?;
                Ok::<_, crate::archive::ArchiveError>(archive)
            })
            .await??;
            Some(Arc::new(archive))
        }
        None => None,
    };
    set_phase(phase, "joining the fleet on Zenoh");
    let link = StationLink::start(
        session,
        &options.namespace,
        &options.station_id,
        options.ack_timeout,
        options.states_per_robot_s,
        fleet.clone(),
        archive.clone(),
    )
    .await?;
    let link = Arc::new(link);
    let metrics = Arc::new(crate::metrics::StationMetrics::default());
    metrics.attach(fleet.clone(), link.clone(), archive.clone());
    let app = AppState {
        fleet,
        link,
        token: options.token.as_str().into(),
        viewer_token: options.viewer_token.as_deref().map(Into::into),
        limiter: Arc::new(RateLimiter::new(
            per_connection,
            BucketConfig {
                per_second: options.token_commands_per_s,
                burst: options.token_command_burst,
            },
        )),
        archive: archive.clone(),
        replays: Arc::default(),
        allowed_origins: options.allowed_origins.clone().into(),
        foxglove: Arc::new(crate::foxglove::Hub::new(&options.station_id)),
        readiness: Arc::default(),
        metrics,
        fleet_stops: Arc::default(),
        archive_limits: Arc::default(),
        closing,
    };
    Ok((app, archive))
}
