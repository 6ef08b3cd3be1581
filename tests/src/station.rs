//! A station and simulated robots in this process, on loopback Zenoh and HTTP.
#![allow(
    dead_code,
    missing_debug_implementations,
    clippy::unwrap_used,
    clippy::expect_used
)]

use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
use ground_station::server::{self, StationHandle, StationOptions};
use reqwest::StatusCode;
use robot_agent::sim_agent::SimAgent;
use serde_json::Value;
use sim_backend::SimConfig;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

pub use crate::WAIT;
pub const TOKEN: &str = "test-token-0123456789abcdef";

/// A station serving HTTP on a free loopback port.
pub struct TestStation {
    pub base: String,
    pub handle: StationHandle,
    session: zenoh::Session,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), server::ServeError>>,
}

impl TestStation {
    pub async fn start(
        hub: &str,
        ns: &str,
        id: &str,
        tune: impl FnOnce(&mut StationOptions),
    ) -> TestStation {
        let session = loopback_session(None, Some(hub)).await.unwrap();
        TestStation::start_on(session, ns, id, tune).await
    }

    /// A station on a session the caller opened (client mode, TLS, a login ...).
    pub async fn start_on(
        session: zenoh::Session,
        ns: &str,
        id: &str,
        tune: impl FnOnce(&mut StationOptions),
    ) -> TestStation {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let mut options = StationOptions {
            namespace: ns.to_owned(),
            ..StationOptions::new(id, TOKEN)
        };
        tune(&mut options);
        let (stop, stopped) = oneshot::channel::<()>();
        let (ready, handle) = oneshot::channel();
        let task = tokio::spawn(server::run(
            listener,
            session.clone(),
            options,
            async {
                let _ = stopped.await;
            },
            Some(ready),
        ));
        let handle = tokio::time::timeout(WAIT, handle).await.unwrap().unwrap();
        TestStation {
            base: format!("http://{}/api/v1", handle.local_addr),
            handle,
            session,
            stop: Some(stop),
            task,
        }
    }

    /// Stops the station: its heartbeat ends with it.
    pub async fn kill(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        let _ = tokio::time::timeout(WAIT, self.task).await;
        let _ = self.session.close().await;
    }

    pub async fn wait_online(&self, robot: &str) {
        let deadline = Instant::now() + WAIT;
        while self.handle.fleet.online(robot) != Some(true) {
            assert!(Instant::now() < deadline, "{robot} never came online");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// What a robot played on the hub heard, in order.
pub type Heard = std::sync::Arc<std::sync::Mutex<Vec<proto::CommandKind>>>;

/// A hub session, simulated agents r1..rN connected to it, and one station.
pub struct Rig {
    pub hub_endpoint: String,
    pub hub: zenoh::Session,
    pub ns: String,
    pub agents: Vec<SimAgent>,
    pub station: TestStation,
    pub http: reqwest::Client,
}

impl Rig {
    pub async fn start(ns: &str, robots: usize) -> Rig {
        Rig::start_with(ns, robots, |_| {}).await
    }

    /// A rig whose station takes a played robot's bursts whole (tens of thousands of
    /// states a second from one robot, standing in for a fleet's traffic), past the cap
    /// a station keeps on each robot (`ground_station::state_rate`).
    pub async fn start_bursting(ns: &str, robots: usize) -> Rig {
        Rig::start_with(ns, robots, |o| o.states_per_robot_s = 1e9).await
    }

    pub async fn start_with(
        ns: &str,
        robots: usize,
        tune: impl FnOnce(&mut StationOptions),
    ) -> Rig {
        let hub_endpoint = free_loopback_endpoint().unwrap();
        let hub = loopback_session(Some(&hub_endpoint), None).await.unwrap();
        let mut agents = Vec::new();
        for i in 1..=robots {
            agents.push(
                SimAgent::spawn(&hub_endpoint, ns, &format!("r{i}"), SimConfig::default())
                    .await
                    .unwrap(),
            );
        }
        let station = TestStation::start(&hub_endpoint, ns, "gs-a", tune).await;
        for i in 1..=robots {
            station.wait_online(&format!("r{i}")).await;
        }
        Rig {
            hub_endpoint,
            hub,
            ns: ns.to_owned(),
            agents,
            station,
            http: reqwest::Client::new(),
        }
    }

    /// A robot the test plays itself, on the hub: its presence token (without one the
    /// station refuses its states), held until dropped, and its state publisher; the
    /// station has seen it come online.
    pub async fn played_robot(
        &self,
        id: &str,
    ) -> (
        zenoh::liveliness::LivelinessToken,
        zenoh::pubsub::Publisher<'static>,
    ) {
        let token = self.presence(id).await;
        self.station.wait_online(id).await;
        let publisher = self
            .hub
            .declare_publisher(proto::keys::robot_state(&self.ns, id))
            .await
            .unwrap();
        (token, publisher)
    }

    /// Robot `id`'s info queryable, played on the hub: it answers every question with
    /// `answer` (encoded as given, so a test may give bytes no robot would), while held.
    pub async fn answering_info(&self, id: &str, answer: Vec<u8>) -> zenoh::query::Queryable<()> {
        let key = proto::keys::robot_info(&self.ns, id);
        self.hub
            .declare_queryable(key.clone())
            .callback(move |query| {
                let _ = zenoh::Wait::wait(query.reply(&key, answer.clone()));
            })
            .await
            .unwrap()
    }

    /// Robot `id`'s presence token, declared on the hub (the station then sees it online).
    async fn presence(&self, id: &str) -> zenoh::liveliness::LivelinessToken {
        self.hub
            .liveliness()
            .declare_token(proto::keys::robot_presence(&self.ns, id))
            .await
            .unwrap()
    }

    /// Robot `id` played on the hub: `answer` gives each command's ack and how long after
    /// the command it goes (each on its own task); the station has seen it come online.
    /// Held while the token and the task are.
    async fn answering_robot(
        &self,
        id: &str,
        answer: impl Fn(&proto::Command) -> (Duration, proto::Ack) + Send + 'static,
    ) -> (
        zenoh::liveliness::LivelinessToken,
        tokio::task::JoinHandle<()>,
    ) {
        let token = self.presence(id).await;
        let queryable = self
            .hub
            .declare_queryable(proto::keys::robot_commands(&self.ns, id))
            .await
            .unwrap();
        let answering = tokio::spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let payload = query.payload().map(|p| p.to_bytes().to_vec()).unwrap();
                let command: proto::Command = proto::decode(&payload).unwrap();
                let (delay, ack) = answer(&command);
                tokio::spawn(async move {
                    tokio::time::sleep(delay).await;
                    let _ = query
                        .reply(query.key_expr().clone(), proto::encode(&ack).unwrap())
                        .await;
                });
            }
        });
        self.station.wait_online(id).await;
        (token, answering)
    }

    /// Robot `id` played on the hub, its link slow: it acks each command 300 ms after it
    /// came, and notes what it heard in `heard`.
    pub async fn slow_robot(
        &self,
        id: &str,
        heard: Heard,
    ) -> (
        zenoh::liveliness::LivelinessToken,
        tokio::task::JoinHandle<()>,
    ) {
        self.answering_robot(id, move |command| {
            heard.lock().unwrap().push(command.kind);
            let ack = proto::Ack::accepted(command.command_id);
            (Duration::from_millis(300), ack)
        })
        .await
    }

    /// Robot `id` played on the hub, taking every command and answering none for a
    /// minute: longer than any station waits for an ack.
    pub async fn mute_robot(
        &self,
        id: &str,
    ) -> (
        zenoh::liveliness::LivelinessToken,
        tokio::task::JoinHandle<()>,
    ) {
        self.answering_robot(id, move |command| {
            let ack = proto::Ack::accepted(command.command_id);
            (Duration::from_secs(60), ack)
        })
        .await
    }

    /// Robot `id` played on the hub, refusing every command at once with `reason` (no
    /// agent refuses a stop; a broken or forged robot might).
    pub async fn refusing_robot(
        &self,
        id: &str,
        reason: &'static str,
    ) -> (
        zenoh::liveliness::LivelinessToken,
        tokio::task::JoinHandle<()>,
    ) {
        self.answering_robot(id, move |command| {
            let ack = proto::Ack::rejected(command.command_id, None, reason);
            (Duration::ZERO, ack)
        })
        .await
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.station.base)
    }

    /// A WebSocket to the API's `path` (`/ws`, `/robots/{id}/ws`) with the station token,
    /// within [`crate::WAIT`].
    pub async fn websocket(
        &self,
        path: &str,
    ) -> tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>
    {
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        let url = self.url(path).replace("http://", "ws://");
        let mut request = url.as_str().into_client_request().unwrap();
        request
            .headers_mut()
            .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        tokio::time::timeout(crate::WAIT, tokio_tungstenite::connect_async(request))
            .await
            .unwrap()
            .unwrap()
            .0
    }
}

/// `count` states (sequence numbers from 0) on `publisher`, at about 50,000 a second (a
/// thousand robots at 50 Hz): enough to fill a socket nobody reads.
pub async fn publish_burst(publisher: &zenoh::pubsub::Publisher<'_>, count: u64) {
    for seq in 0..count {
        let state = proto::State {
            seq,
            ..proto::State::default()
        };
        publisher.put(proto::encode(&state).unwrap()).await.unwrap();
        if seq % 250 == 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
}

/// `POST` with the token; returns status and JSON body.
pub async fn post(http: &reqwest::Client, url: &str, body: &str) -> (StatusCode, Value) {
    post_as(http, url, TOKEN, body).await
}

pub async fn get(http: &reqwest::Client, url: &str) -> (StatusCode, Value) {
    get_as(http, url, TOKEN).await
}

/// `POST` with `token`; returns status and JSON body (`null` if not JSON).
pub async fn post_as(
    http: &reqwest::Client,
    url: &str,
    token: &str,
    body: &str,
) -> (StatusCode, Value) {
    let response = http
        .post(url)
        .bearer_auth(token)
        .header("content-type", "application/json")
        .body(body.to_owned())
        .send()
        .await
        .unwrap();
    let status = response.status();
    (status, response.json().await.unwrap_or(Value::Null))
}

pub async fn get_as(http: &reqwest::Client, url: &str, token: &str) -> (StatusCode, Value) {
    let response = http.get(url).bearer_auth(token).send().await.unwrap();
    let status = response.status();
    (status, response.json().await.unwrap_or(Value::Null))
}

/// A WebSocket's incoming side, as the tests read it.
pub trait FrameStream:
    futures_util::Stream<
        Item = Result<
            tokio_tungstenite::tungstenite::Message,
            tokio_tungstenite::tungstenite::Error,
        >,
    > + Unpin
{
}

impl<S> FrameStream for S where
    S: futures_util::Stream<
            Item = Result<
                tokio_tungstenite::tungstenite::Message,
                tokio_tungstenite::tungstenite::Error,
            >,
        > + Unpin
{
}

/// The next text frame of a WebSocket as JSON, skipping pings and the like; fails after
/// `WAIT` without one.
pub async fn next_json_frame<S>(socket: &mut S) -> Value
where
    S: FrameStream,
{
    use futures_util::StreamExt;
    loop {
        let message = tokio::time::timeout(WAIT, socket.next())
            .await
            .expect("no WebSocket frame in time")
            .expect("the WebSocket closed")
            .expect("WebSocket error");
        if let tokio_tungstenite::tungstenite::Message::Text(text) = message {
            return serde_json::from_str(&text).unwrap();
        }
    }
}

/// The next ack or error frame of a WebSocket, skipping states and events; fails after
/// `WAIT` without one (states alone never end the wait).
pub async fn next_reply_frame<S>(socket: &mut S) -> Value
where
    S: FrameStream,
{
    let reply = async {
        loop {
            let frame = next_json_frame(socket).await;
            if frame["type"] == "ack" || frame["type"] == "error" {
                return frame;
            }
        }
    };
    tokio::time::timeout(WAIT, reply)
        .await
        .expect("no ack or error frame in time")
}

/// A client-mode session through the router at `router`, with `tune` adding TLS or a login.
pub async fn client_session(
    router: &str,
    tune: impl FnOnce(&mut fleet_link::ZenohArgs),
) -> zenoh::Result<zenoh::Session> {
    let mut args = fleet_link::ZenohArgs {
        mode: Some(fleet_link::ZenohMode::Client),
        connect: vec![router.to_owned()],
        no_multicast_scouting: true,
        ..Default::default()
    };
    tune(&mut args);
    let config = args.to_config().expect("client config");
    zenoh::open(config).await
}

/// A router on `endpoint`, optionally enforcing `acl`.
pub async fn start_router(
    endpoint: &str,
    tune: impl FnOnce(&mut fleet_link::ZenohArgs),
    acl: Option<&fleet_link::FleetAcl>,
) -> zenoh::Session {
    let mut args = fleet_link::ZenohArgs {
        listen: vec![endpoint.to_owned()],
        no_multicast_scouting: true,
        ..Default::default()
    };
    tune(&mut args);
    let config = fleet_link::router_config(&args, acl).expect("router config");
    zenoh::open(config).await.expect("router starts")
}

/// Waits until `condition` holds, or fails naming `what`.
pub async fn wait_until(what: &str, timeout: Duration, mut condition: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !condition() {
        assert!(Instant::now() < deadline, "timed out waiting: {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// An empty folder for one test's files, named after `name`, removed when dropped.
pub fn scratch_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("{name}-"))
        .tempdir()
        .unwrap()
}

/// `ground-station demo` with `robots` on `127.0.0.1:port`, its missions in `dir`: the
/// program as a newcomer starts it. The caller sets its output and spawns it.
pub fn demo_command(robots: usize, port: u16, dir: &std::path::Path) -> std::process::Command {
    let mut command = std::process::Command::new(crate::bins::path("ground-station"));
    command
        .args(["demo", "--robots", &robots.to_string()])
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .arg("--archive-dir")
        .arg(dir);
    command
}
