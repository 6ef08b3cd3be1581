//! The console's link to the station: the station's Foxglove WebSocket endpoint, which
//! already has what a teleop console needs — channels per robot, the token's access in
//! `serverInfo`, and `cmd_vel` with a deadman *in the station*: if this console dies or
//! its network does, the station stops the robot 0.5 s after the last Twist.
//!
//! One task owns the socket: it reconnects with backoff, subscribes to every robot's
//! state and events, and publishes the Twists the console asks for.

use super::console::MAX_ROBOTS;
use crate::archive::schema::{event_from_log, log_stamp_ns};
use futures_util::{SinkExt, StreamExt};
use proto::{Event, State};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// How often robots not yet described are asked about (`about.rs`).
const ASK_ABOUT_EVERY: Duration = Duration::from_secs(1);

/// What the console asks of the link.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    /// `linear.x` for the robot's cmd_vel: sign the direction, size the speed; 0 stops.
    Twist { robot: String, x: f64 },
    /// A call of the station's `/fleet/stop` service: every online robot stopped.
    StopFleet,
}

/// What the link tells the console.
#[derive(Debug, Clone)]
pub enum Incoming {
    Up {
        may_drive: bool,
    },
    Down {
        error: String,
        retry_in: Duration,
    },
    Appeared(String),
    Left(String),
    State(String, Box<State>),
    Event(String, Event),
    /// A `status` from the station (a refused command, a slow client).
    Status(String),
    /// A robot's agent in one line, as it told the station (`about.rs`).
    About(String, String),
}

/// Where and how to reach the station.
#[derive(Debug, Clone)]
pub struct Target {
    /// `http://host:port` or `https://host:port` (the API's base, without `/api/v1`).
    pub url: String,
    pub token: String,
    /// TLS for an `https` station: trusts the CA the operator gave.
    pub tls: Option<Arc<rustls::ClientConfig>>,
    /// States per robot and second the console asks for.
    pub hz: u32,
}

/// Why a connection ended.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("{0}")]
    Url(String),
    #[error("cannot connect: {0}")]
    Connect(std::io::Error),
    #[error("TLS: {0}")]
    Tls(std::io::Error),
    #[error("the station refused: {0}")]
    Handshake(String),
    #[error("the station closed the connection")]
    Closed,
    #[error("{0}")]
    Protocol(String),
}

/// Host, port and whether TLS, from `http(s)://host[:port]`.
pub fn parse_url(url: &str) -> Result<(String, u16, bool), LinkError> {
    let (tls, rest) = if let Some(rest) = url.strip_prefix("https://") {
        (true, rest)
    } else if let Some(rest) = url.strip_prefix("http://") {
        (false, rest)
    } else {
        return Err(LinkError::Url(format!(
            "--url {url:?} must start with http:// or https://"
        )));
    };
    let authority = rest.trim_end_matches('/').split('/').next().unwrap_or("");
    let (host, port) = match authority.rsplit_once(':') {
        Some((host, port)) if !host.ends_with(']') || host.starts_with('[') => {
            let port = port
                .parse()
                .map_err(|_| LinkError::Url(format!("--url {url:?}: {port:?} is not a port")))?;
            (host, port)
        }
        _ => (authority, if tls { 443 } else { 80 }),
    };
    if host.is_empty() {
        return Err(LinkError::Url(format!("--url {url:?} names no host")));
    }
    Ok((host.trim_matches(['[', ']']).to_owned(), port, tls))
}

/// A byte stream to the station: TCP, or TLS over TCP.
trait Io: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Io for T {}

type Socket = tokio_tungstenite::WebSocketStream<Box<dyn Io>>;

async fn connect(target: &Target) -> Result<Socket, LinkError> {
    let (host, port, tls) = parse_url(&target.url)?;
    let stream = tokio::time::timeout(
        Duration::from_secs(5),
        TcpStream::connect((host.as_str(), port)),
    )
    .await
    .map_err(|_| LinkError::Connect(std::io::Error::other("timed out after 5 s")))?
    .map_err(LinkError::Connect)?;
    let _ = stream.set_nodelay(true);
    let stream: Box<dyn Io> = match (tls, &target.tls) {
        (false, _) => Box::new(stream),
        (true, None) => {
            return Err(LinkError::Url(
                "an https station needs --ca-file (the PEM of the CA that signed its certificate)"
                    .to_owned(),
            ))
        }
        (true, Some(config)) => {
            let name = rustls::pki_types::ServerName::try_from(host.clone())
                .map_err(|e| LinkError::Url(format!("{host:?} is not a TLS server name: {e}")))?;
            let tls = tokio_rustls::TlsConnector::from(config.clone())
                .connect(name, stream)
                .await
                .map_err(LinkError::Tls)?;
            Box::new(tls)
        }
    };
    let scheme = if tls { "wss" } else { "ws" };
    let mut request = format!("{scheme}://{host}:{port}/api/v1/foxglove?hz={}", target.hz)
        .into_client_request()
        .map_err(|e| LinkError::Url(e.to_string()))?;
    let headers = request.headers_mut();
    let bearer = format!("Bearer {}", target.token)
        .parse()
        .map_err(|_| LinkError::Url("the token holds characters a header cannot".to_owned()))?;
    headers.insert("authorization", bearer);
    headers.insert(
        "sec-websocket-protocol",
        crate::foxglove::protocol::SUBPROTOCOLS[0]
            .parse()
            .map_err(|_| LinkError::Protocol("subprotocol".to_owned()))?,
    );
    let handshake = tokio::time::timeout(
        Duration::from_secs(5),
        tokio_tungstenite::client_async(request, stream),
    )
    .await
    .map_err(|_| LinkError::Handshake("no answer within 5 s".to_owned()))?;
    match handshake {
        Ok((socket, _)) => Ok(socket),
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
            let body = response
                .body()
                .as_deref()
                .map(String::from_utf8_lossy)
                .unwrap_or_default()
                .into_owned();
            let message = serde_json::from_str::<serde_json::Value>(&body)
                .ok()
                .and_then(|v| v["error"]["message"].as_str().map(str::to_owned))
                .unwrap_or(body);
            Err(LinkError::Handshake(format!(
                "{}: {message}",
                response.status()
            )))
        }
        Err(e) => Err(LinkError::Handshake(e.to_string())),
    }
}

/// One connection's bookkeeping.
#[derive(Debug, Default)]
struct Session {
    /// Server channel id → (robot, is the state channel).
    channels: HashMap<u32, (String, bool)>,
    /// Subscription id → (robot, is the state channel).
    subscriptions: HashMap<u32, (String, bool)>,
    /// Robot → our cmd_vel channel id.
    cmd_vel: HashMap<String, u32>,
    /// The station's `/fleet/stop` service id, once advertised.
    fleet_stop: Option<u32>,
    next_id: u32,
    /// The station answers `getParameters` (its `parameters` capability).
    parameters: bool,
    /// Robots whose agent is still to be shown.
    about: super::about::Wanted,
}

impl Session {
    fn next(&mut self) -> u32 {
        self.next_id += 1;
        self.next_id
    }
}

fn robot_of(topic: &str) -> Option<(&str, bool)> {
    let rest = topic.strip_prefix("/robots/")?;
    let (robot, leaf) = rest.split_once('/')?;
    match leaf {
        "state" => Some((robot, true)),
        "events" => Some((robot, false)),
        _ => None,
    }
}

/// A text message from the station: what to tell the console, what to answer.
fn on_text(
    session: &mut Session,
    text: &str,
    to_console: &mut Vec<Incoming>,
) -> Result<Option<String>, LinkError> {
    let value: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| LinkError::Protocol(format!("unreadable message from the station: {e}")))?;
    match value["op"].as_str() {
        Some("serverInfo") => {
            session.parameters = value["capabilities"]
                .as_array()
                .is_some_and(|c| c.contains(&serde_json::json!("parameters")));
            let may_drive = value["metadata"]["access"] != "viewer";
            to_console.push(Incoming::Up { may_drive });
            Ok(None)
        }
        Some("advertise") => {
            let mut subscriptions = Vec::new();
            for channel in value["channels"].as_array().into_iter().flatten() {
                let (Some(id), Some(topic)) = (channel["id"].as_u64(), channel["topic"].as_str())
                else {
                    continue;
                };
                let Some((robot, is_state)) = robot_of(topic) else {
                    continue;
                };
                if session.channels.len() >= 2 * MAX_ROBOTS || !proto::keys::is_valid_view_id(robot)
                {
                    continue;
                }
                let Ok(id) = u32::try_from(id) else { continue };
                session.channels.insert(id, (robot.to_owned(), is_state));
                let subscription = session.next();
                session
                    .subscriptions
                    .insert(subscription, (robot.to_owned(), is_state));
                subscriptions.push(serde_json::json!({"id": subscription, "channelId": id}));
                if is_state {
                    session.about.appeared(robot);
                    to_console.push(Incoming::Appeared(robot.to_owned()));
                }
            }
            Ok((!subscriptions.is_empty()).then(|| {
                serde_json::json!({"op": "subscribe", "subscriptions": subscriptions}).to_string()
            }))
        }
        Some("unadvertise") => {
            for id in value["channelIds"].as_array().into_iter().flatten() {
                let Some(id) = id.as_u64().and_then(|id| u32::try_from(id).ok()) else {
                    continue;
                };
                if let Some((robot, is_state)) = session.channels.remove(&id) {
                    session
                        .subscriptions
                        .retain(|_, (r, s)| !(*r == robot && *s == is_state));
                    if is_state {
                        session.about.left(&robot);
                        to_console.push(Incoming::Left(robot));
                    }
                }
            }
            Ok(None)
        }
        Some("status") => {
            let message = value["message"].as_str().unwrap_or_default().to_owned();
            to_console.push(Incoming::Status(message));
            Ok(None)
        }
        Some("advertiseServices") => {
            let services = value["services"].as_array().into_iter().flatten();
            for service in services.filter(|s| s["name"] == FLEET_STOP) {
                session.fleet_stop = service["id"].as_u64().and_then(|id| u32::try_from(id).ok());
            }
            Ok(None)
        }
        Some("parameterValues") if value["id"] == super::about::ASKED => {
            let parameters = value["parameters"]
                .as_array()
                .map_or(&[][..], Vec::as_slice);
            for (robot, line) in session.about.answered(parameters) {
                to_console.push(Incoming::About(robot, line));
            }
            Ok(None)
        }
        Some("serviceCallFailure") => {
            let message = value["message"].as_str().unwrap_or_default();
            to_console.push(Incoming::Status(format!("{FLEET_STOP}: {message}")));
            Ok(None)
        }
        _ => Ok(None),
    }
}

fn on_binary(session: &Session, data: &[u8]) -> Option<Incoming> {
    if data.first() == Some(&crate::foxglove::protocol::SERVICE_CALL_RESPONSE) {
        return fleet_stop_answer(data);
    }
    if data.len() < 13 || data[0] != crate::foxglove::protocol::MESSAGE_DATA {
        return None;
    }
    let subscription = u32::from_le_bytes(data[1..5].try_into().ok()?);
    let time_ns = u64::from_le_bytes(data[5..13].try_into().ok()?);
    let (robot, is_state) = session.subscriptions.get(&subscription)?;
    let payload = &data[13..];
    if *is_state {
        let state: State = serde_json::from_slice(payload).ok()?;
        Some(Incoming::State(robot.clone(), Box::new(state)))
    } else {
        let log: serde_json::Value = serde_json::from_slice(payload).ok()?;
        // The Log's own stamp is the robot's time (the frame's is the station's receipt):
        // the console shows events in robot seconds, as the state's `t_ns`.
        let robot_ns = log_stamp_ns(&log).unwrap_or(time_ns);
        event_from_log(&log, robot_ns).map(|event| Incoming::Event(robot.clone(), event))
    }
}

/// The service the console's fleet stop calls.
const FLEET_STOP: &str = "/fleet/stop";

/// What the station's answer to the fleet stop said (its Trigger `message`), as a status.
fn fleet_stop_answer(data: &[u8]) -> Option<Incoming> {
    let answer = crate::foxglove::protocol::service_call_response_of(data)?;
    let answer: serde_json::Value = serde_json::from_slice(answer.payload).ok()?;
    let message = answer["message"].as_str()?;
    Some(Incoming::Status(format!("{FLEET_STOP}: {message}")))
}

/// The Client Message Data of a Twist on `channel`.
fn twist_frame(channel: u32, x: f64) -> Vec<u8> {
    let twist = serde_json::json!({
        "linear": {"x": x, "y": 0.0, "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
    });
    let mut frame = vec![crate::foxglove::protocol::MESSAGE_DATA];
    frame.extend_from_slice(&channel.to_le_bytes());
    frame.extend_from_slice(twist.to_string().as_bytes());
    frame
}

/// One connection, until it fails or the console goes away (`Ok`).
async fn session(
    target: &Target,
    to_console: &mpsc::Sender<Incoming>,
    from_console: &mut mpsc::Receiver<Outgoing>,
) -> Result<(), LinkError> {
    let mut socket = connect(target).await?;
    let mut session = Session::default();
    let mut asking = tokio::time::interval(ASK_ABOUT_EVERY);
    loop {
        tokio::select! {
            _ = asking.tick() => {
                if let Some(question) = session.about.question().filter(|_| session.parameters) {
                    socket.send(Message::Text(question.into())).await.map_err(|e| LinkError::Protocol(e.to_string()))?;
                }
            }
            message = socket.next() => {
                let message = match message {
                    Some(Ok(message)) => message,
                    Some(Err(e)) => return Err(LinkError::Protocol(e.to_string())),
                    None => return Err(LinkError::Closed),
                };
                let mut tell = Vec::new();
                match message {
                    Message::Text(text) => {
                        if let Some(reply) = on_text(&mut session, text.as_str(), &mut tell)? {
                            socket.send(Message::Text(reply.into())).await.map_err(|e| LinkError::Protocol(e.to_string()))?;
                        }
                    }
                    Message::Binary(data) => tell.extend(on_binary(&session, &data)),
                    Message::Close(frame) => {
                        return Err(match frame.map(|f| f.reason.to_string()).filter(|why| !why.is_empty()) {
                            Some(why) => LinkError::Protocol(format!("the station closed the connection: {why}")),
                            None => LinkError::Closed,
                        });
                    }
                    _ => {}
                }
                for incoming in tell {
                    if to_console.send(incoming).await.is_err() {
                        return Ok(());
                    }
                }
            }
            outgoing = from_console.recv() => {
                let (robot, x) = match outgoing {
                    Some(Outgoing::Twist { robot, x }) => (robot, x),
                    Some(Outgoing::StopFleet) => {
                        let Some(service) = session.fleet_stop else {
                            let why = format!("this station has no {FLEET_STOP} service; stop robots one by one");
                            if to_console.send(Incoming::Status(why)).await.is_err() {
                                return Ok(());
                            }
                            continue;
                        };
                        let call = session.next();
                        let request = crate::foxglove::protocol::service_call_request_frame(&crate::foxglove::protocol::ServiceCall {
                            service_id: service,
                            call_id: call,
                            encoding: "json",
                            payload: b"{}",
                        });
                        socket.send(Message::Binary(request.into())).await.map_err(|e| LinkError::Protocol(e.to_string()))?;
                        continue;
                    }
                    None => {
                        // The console is gone: say goodbye so the station stops what we drove.
                        let _ = socket.close(None).await;
                        return Ok(());
                    }
                };
                let channel = match session.cmd_vel.get(&robot) {
                    Some(&channel) => channel,
                    None => {
                        let channel = session.next();
                        let advertise = serde_json::json!({"op": "advertise", "channels": [{
                            "id": channel,
                            "topic": format!("/robots/{robot}/cmd_vel"),
                            "encoding": "json",
                            "schemaName": "geometry_msgs/Twist",
                        }]});
                        socket.send(Message::Text(advertise.to_string().into())).await.map_err(|e| LinkError::Protocol(e.to_string()))?;
                        session.cmd_vel.insert(robot.clone(), channel);
                        channel
                    }
                };
                socket.send(Message::Binary(twist_frame(channel, x).into())).await.map_err(|e| LinkError::Protocol(e.to_string()))?;
            }
        }
    }
}

/// Keeps a link to the station until the console drops its sender: reconnects after
/// 0.5 s, doubling to 5 s; says each loss and each (re)connection.
pub async fn run(
    target: Target,
    to_console: mpsc::Sender<Incoming>,
    mut from_console: mpsc::Receiver<Outgoing>,
) {
    let mut backoff = Duration::from_millis(500);
    loop {
        match session(&target, &to_console, &mut from_console).await {
            Ok(()) => return,
            Err(e) => {
                let down = Incoming::Down {
                    error: e.to_string(),
                    retry_in: backoff,
                };
                if to_console.send(down).await.is_err() {
                    return;
                }
            }
        }
        // Twists asked for while the link is down are dropped: the station has stopped
        // the robot by then (its cmd_vel deadman), and a stale one must not restart it.
        let wait = tokio::time::sleep(backoff);
        tokio::pin!(wait);
        loop {
            tokio::select! {
                () = &mut wait => break,
                outgoing = from_console.recv() => if outgoing.is_none() { return },
            }
        }
        backoff = (backoff * 2).min(Duration::from_secs(5));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_name_host_port_and_tls() {
        assert_eq!(
            parse_url("http://127.0.0.1:8080").unwrap(),
            ("127.0.0.1".into(), 8080, false)
        );
        assert_eq!(
            parse_url("https://station.local/").unwrap(),
            ("station.local".into(), 443, true)
        );
        assert_eq!(
            parse_url("http://[::1]:9000").unwrap(),
            ("::1".into(), 9000, false)
        );
        for bad in ["station:8080", "ftp://x", "http://", "http://host:port"] {
            assert!(parse_url(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn advertised_robots_are_subscribed_and_their_data_read() {
        let mut session = Session::default();
        let mut tell = Vec::new();
        let advertise = r#"{"op":"advertise","channels":[
            {"id":3,"topic":"/robots/r1/state"},{"id":4,"topic":"/robots/r1/events"},
            {"id":5,"topic":"/elsewhere"},{"id":6,"topic":"/robots/*/state"}]}"#;
        let reply = on_text(&mut session, advertise, &mut tell)
            .unwrap()
            .unwrap();
        let reply: serde_json::Value = serde_json::from_str(&reply).unwrap();
        assert_eq!(reply["op"], "subscribe");
        assert_eq!(
            reply["subscriptions"].as_array().unwrap().len(),
            2,
            "{reply}"
        );
        assert!(matches!(&tell[..], [Incoming::Appeared(r)] if r == "r1"));
        let state_sub = reply["subscriptions"][0]["id"].as_u64().unwrap() as u32;
        let state = serde_json::to_vec(&State {
            seq: 9,
            ..State::default()
        })
        .unwrap();
        let frame = crate::foxglove::protocol::message_data(state_sub, 1, &state);
        match on_binary(&session, &frame) {
            Some(Incoming::State(robot, state)) => {
                assert_eq!((robot.as_str(), state.seq), ("r1", 9))
            }
            other => panic!("{other:?}"),
        }
        assert!(
            on_binary(&session, &frame[..12]).is_none(),
            "short frames are ignored"
        );
        // An event: the robot's time from the Log, not the station's stamp on the frame.
        let event = proto::Event {
            t_ns: 2_500_000_000,
            kind: proto::EventKind::Failsafe,
            level: proto::Level::Error,
            mode: proto::Mode::Failsafe,
            message: "heartbeat lost".into(),
        };
        let log = crate::archive::schema::event_as_log("r1", &event).to_string();
        let events_sub = reply["subscriptions"][1]["id"].as_u64().unwrap() as u32;
        let received_ns = 1_797_000_000_000_000_000;
        let frame_of_event =
            crate::foxglove::protocol::message_data(events_sub, received_ns, log.as_bytes());
        match on_binary(&session, &frame_of_event) {
            Some(Incoming::Event(robot, got)) => {
                assert_eq!(robot, "r1");
                assert_eq!((got.t_ns, got.kind), (event.t_ns, event.kind));
            }
            other => panic!("{other:?}"),
        }
        tell.clear();
        on_text(
            &mut session,
            r#"{"op":"unadvertise","channelIds":[3,4]}"#,
            &mut tell,
        )
        .unwrap();
        assert!(matches!(&tell[..], [Incoming::Left(r)] if r == "r1"));
        assert!(on_binary(&session, &frame).is_none());
        tell.clear();
        on_text(
            &mut session,
            r#"{"op":"serverInfo","metadata":{"access":"viewer"}}"#,
            &mut tell,
        )
        .unwrap();
        assert!(matches!(tell[..], [Incoming::Up { may_drive: false }]));
    }

    #[test]
    fn a_twist_is_client_message_data_the_station_reads() {
        let frame = twist_frame(7, -0.4);
        let (channel, payload) = crate::foxglove::protocol::client_message_data(&frame).unwrap();
        assert_eq!(channel, 7);
        assert_eq!(
            crate::foxglove::twist_command(payload).unwrap(),
            proto::CommandKind::Drive {
                direction: proto::Direction::Reverse,
                speed: 0.4
            }
        );
    }
}
