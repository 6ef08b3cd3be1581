//! One Foxglove client: advertise what is visible, forward what it subscribed to, take
//! what it publishes. One task per client, which never waits on the client's socket:
//! what it sends is queued for a writer (`outgoing.rs`), so a slow socket costs this
//! client alone its Message Data, and a client that stops reading is still heard.

use super::outgoing::{Gone, Outgoing};
use super::protocol::{self, ClientMessage, ServerMessage};
use super::services;
use super::teleop::{twist_command, CmdVelStreams, Target};
use super::Hub;
use crate::api::auth::Access;
use crate::api::closing;
use crate::api::robots::{parse_drive_value, rate_limit, send};
use crate::api::stops::StopLane;
pub(crate) use crate::api::ws::Peer;
use crate::api::ws::{CLOSE_TOO_SLOW, CLOSE_TOO_SLOW_REASON, COMMANDS_IN_FLIGHT, PING_EVERY};
use crate::api::AppState;
use crate::feed::{ClientFeed, Next};
use crate::fleet::{Frame, FrameKind};
use crate::metrics::{DropReason, Endpoint};
use axum::extract::ws::{CloseFrame, Message, WebSocket};
use futures_util::{FutureExt, StreamExt};
use proto::CommandKind;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Subscriptions and client channels one client may hold.
const MAX_SUBSCRIPTIONS: usize = 4 * crate::fleet::MAX_ROBOTS;
/// Two per robot (its command and its cmd_vel): a client may command the whole fleet.
const MAX_CLIENT_CHANNELS: usize = 2 * crate::fleet::MAX_ROBOTS;
/// Feed frames handled at most per turn of the session loop.
const FEED_BATCH: usize = 64;
/// How often the client's channels are brought up to date with the fleet, and the
/// cmd_vel deadman checked.
const TICK: Duration = Duration::from_millis(100);
/// At most one warning about dropped frames this often.
const DROP_WARNING_EVERY: Duration = Duration::from_secs(1);

/// Why a client's request was not done, as its `status` message says.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Refused(String);

/// A robot this client was told about: its channels and what it subscribed to.
#[derive(Debug, Default)]
struct Advertised {
    channel_ids: [u32; 2],
    /// Subscription ids on `[state, events]`.
    subscribed: [Option<u32>; 2],
}

struct Client {
    app: AppState,
    hub: Arc<Hub>,
    peer: Peer,
    robots: HashMap<Arc<str>, Advertised>,
    /// Channel id → robot and which of its two topics.
    channels: BTreeMap<u32, (Arc<str>, usize)>,
    /// Subscription id → channel id.
    subscriptions: HashMap<u32, u32>,
    publishing: HashMap<u32, Target>,
    cmd_vel: CmdVelStreams,
    dropped: u64,
    dropped_told: u64,
    last_drop_warning: Option<Instant>,
    outcomes: mpsc::Sender<(String, Result<(), Refused>)>,
    in_flight: Arc<tokio::sync::Semaphore>,
    stops: StopLane,
    /// Service calls waiting for their answers, which come back through the loop.
    calls_waiting: Arc<tokio::sync::Semaphore>,
    service_replies: mpsc::Sender<Message>,
}

pub async fn serve(app: AppState, socket: WebSocket, hz: Option<f64>, peer: Peer) {
    let (sink, mut stream) = socket.split();
    let (out, writer) = Outgoing::start(sink, peer.client);
    let _counted = app.metrics.client(Endpoint::Foxglove);
    let mut feed = ClientFeed::new(
        &app.fleet,
        None,
        hz,
        app.metrics.clone(),
        Endpoint::Foxglove,
    );
    // Room for a refusal per drive in flight and per robot stopped.
    let (outcomes, mut outcome_rx) = mpsc::channel(COMMANDS_IN_FLIGHT + crate::fleet::MAX_ROBOTS);
    let (service_replies, mut service_reply_rx) = mpsc::channel(services::CALLS_WAITING);
    let hub = app.foxglove.clone();
    // Held to the end: the station waits for it to go, the Close sent.
    let mut stopping = app.closing.watch();
    let stops = {
        let outcomes = outcomes.clone();
        StopLane::new(
            app.clone(),
            format!("foxglove {}", peer.client),
            Arc::new(move |robot, outcome, _count| {
                // Told once, however many stops it answers; dropped when the loop has no
                // room (the stop was sent all the same).
                if let Some(why) = refusal(outcome) {
                    let _ = outcomes.try_send((robot.to_owned(), Err(why)));
                }
            }),
        )
    };
    let mut client = Client {
        app,
        hub,
        peer,
        robots: HashMap::new(),
        channels: BTreeMap::new(),
        subscriptions: HashMap::new(),
        publishing: HashMap::new(),
        cmd_vel: CmdVelStreams::default(),
        dropped: 0,
        dropped_told: 0,
        last_drop_warning: None,
        outcomes,
        in_flight: Arc::new(tokio::sync::Semaphore::new(COMMANDS_IN_FLIGHT)),
        stops,
        calls_waiting: Arc::new(tokio::sync::Semaphore::new(services::CALLS_WAITING)),
        service_replies,
    };
    if client.greet(&out).is_err() {
        return;
    }
    let mut tick = tokio::time::interval(TICK);
    let mut ping = tokio::time::interval(PING_EVERY);
    ping.tick().await;
    let ended: Result<(), Gone> = 'session: loop {
        let step = tokio::select! {
            () = closing::stopped(&mut stopping) => {
                let close = CloseFrame { code: closing::CLOSE_GOING_AWAY, reason: closing::CLOSE_GOING_AWAY_REASON.into() };
                break 'session out.send(Message::Close(Some(close)));
            }
            // A slow client's states wait, and are thinned, in its feed's lane.
            next = feed.next(), if out.has_data_room() => {
                // What is ready now is handled in this turn, not a turn per message.
                let (mut next, mut handled, mut step) = (Some(next), 0, Ok(()));
                while let Some(item) = next.take() {
                    match item {
                        Next::Frame(frame) => step = client.forward(&out, &frame),
                        Next::StatesLost(lost) => client.dropped += lost,
                        Next::EventsOverflowed(lost) => {
                            client.app.metrics.frames_dropped(Endpoint::Foxglove, DropReason::SlowClient, lost);
                            let close = CloseFrame { code: CLOSE_TOO_SLOW, reason: CLOSE_TOO_SLOW_REASON.into() };
                            break 'session out.send(Message::Close(Some(close)));
                        }
                        Next::Closed => break 'session Ok(()),
                    }
                    handled += 1;
                    if step.is_ok() && handled < FEED_BATCH && out.has_data_room() {
                        next = feed.next().now_or_never();
                    }
                }
                step
            }
            message = stream.next() => match message {
                Some(Ok(Message::Text(text))) => client.on_text(&out, text.as_str()),
                Some(Ok(Message::Binary(data))) => client.on_binary(&out, &data),
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break Ok(()),
                Some(Ok(_)) => Ok(()),
            },
            () = out.data_room(), if !out.has_data_room() => Ok(()),
            _ = tick.tick() => client.on_tick(&out),
            Some((robot, outcome)) = outcome_rx.recv() => match outcome {
                Ok(()) => Ok(()),
                Err(why) => {
                    client.cmd_vel.forget(&robot);
                    status(&out, protocol::ERROR, format!("{robot}: {why}"))
                }
            },
            Some(reply) = service_reply_rx.recv() => out.send(reply),
            _ = ping.tick() => out.send(Message::Ping(Vec::new().into())),
            () = out.closed() => Err(Gone::Closed),
        };
        if step.is_err() {
            break step;
        }
    };
    if let Err(Gone::Behind) = ended {
        tracing::info!(client = %client.peer.client, "Foxglove client disconnected: {}", Gone::Behind);
    }
    // Whatever this client was driving by cmd_vel stops with it.
    for robot in client.cmd_vel.release_all() {
        client.dispatch(&robot, CommandKind::Stop);
    }
    // What is queued (a close) goes out if the client reads; a deaf one is not waited for.
    drop(out);
    let _ = tokio::time::timeout(closing::CLOSE_GRACE, writer).await;
}

fn parameter_values(
    out: &Outgoing,
    parameters: Vec<super::parameters::Parameter>,
    id: Option<String>,
) -> Result<(), Gone> {
    let text = ServerMessage::ParameterValues { parameters, id }.to_text();
    out.send(Message::Text(text.into()))
}

fn status(out: &Outgoing, level: u8, message: String) -> Result<(), Gone> {
    let text = ServerMessage::Status { level, message }.to_text();
    out.send(Message::Text(text.into()))
}

impl Client {
    fn greet(&mut self, out: &Outgoing) -> Result<(), Gone> {
        let capabilities: &[&str] = &["clientPublish", "services", "parameters"];
        let info = ServerMessage::ServerInfo {
            name: &self.hub.name,
            capabilities,
            supported_encodings: &["json"],
            metadata: serde_json::json!({
                "version": env!("CARGO_PKG_VERSION"),
                "access": match self.peer.access {
                    Access::Full => "full",
                    Access::Viewer => "viewer",
                },
            }),
            session_id: &self.hub.session_id,
        }
        .to_text();
        out.send(Message::Text(info.into()))?;
        // The spec wants at least one advertise at connection, even with no channels.
        let advertised = self.refresh(out)?;
        if !advertised {
            let empty = ServerMessage::Advertise {
                channels: Vec::new(),
            };
            out.send(Message::Text(empty.to_text().into()))?;
        }
        out.send(Message::Text(services::advertised().to_text().into()))
    }

    /// Advertises robots that appeared and unadvertises those that left; true when it
    /// advertised anything.
    fn refresh(&mut self, out: &Outgoing) -> Result<bool, Gone> {
        let visible: HashSet<Arc<str>> = self
            .app
            .fleet
            .visible()
            .into_iter()
            .map(Arc::from)
            .collect();
        let gone: Vec<Arc<str>> = self
            .robots
            .keys()
            .filter(|robot| !visible.contains(*robot))
            .cloned()
            .collect();
        if !gone.is_empty() {
            let mut channel_ids = Vec::new();
            for robot in gone {
                if let Some(advertised) = self.robots.remove(&robot) {
                    for (id, subscription) in
                        advertised.channel_ids.iter().zip(advertised.subscribed)
                    {
                        self.channels.remove(id);
                        if let Some(subscription) = subscription {
                            self.subscriptions.remove(&subscription);
                        }
                        channel_ids.push(*id);
                    }
                }
            }
            let text = ServerMessage::Unadvertise { channel_ids }.to_text();
            out.send(Message::Text(text.into()))?;
        }
        let new: Vec<Arc<str>> = visible
            .iter()
            .filter(|robot| !self.robots.contains_key(*robot))
            .cloned()
            .collect();
        if new.is_empty() {
            return Ok(false);
        }
        let mut channels = Vec::new();
        for robot in new {
            let ids = self.hub.channels.ids_of(&robot, &visible);
            for (slot, (id, kind)) in ids
                .iter()
                .zip([FrameKind::State, FrameKind::Event])
                .enumerate()
            {
                let topic = super::Topic {
                    robot: robot.clone(),
                    kind,
                };
                channels.push(self.hub.channel(*id, &topic));
                self.channels.insert(*id, (robot.clone(), slot));
            }
            self.robots.insert(
                robot,
                Advertised {
                    channel_ids: ids,
                    subscribed: [None, None],
                },
            );
        }
        let text = ServerMessage::Advertise { channels }.to_text();
        out.send(Message::Text(text.into()))?;
        Ok(true)
    }

    fn forward(&mut self, out: &Outgoing, frame: &Frame) -> Result<(), Gone> {
        let slot = match frame.kind {
            FrameKind::State => 0,
            FrameKind::Event => 1,
        };
        let Some(subscription) = self
            .robots
            .get(&*frame.robot_id)
            .and_then(|robot| robot.subscribed[slot])
        else {
            return Ok(());
        };
        let data = Message::Binary(
            protocol::message_data(subscription, frame.time_ns, &frame.payload).into(),
        );
        // The loop took this frame because there was room; should there be none, a
        // state may be thinned for a slow client, an event never (interfaces.md).
        if matches!(frame.kind, FrameKind::Event) {
            return out.send(data);
        }
        if !out.offer(data)? {
            self.dropped += 1;
            let metrics = &self.app.metrics;
            metrics.frames_dropped(Endpoint::Foxglove, DropReason::SlowClient, 1);
        }
        Ok(())
    }

    fn on_tick(&mut self, out: &Outgoing) -> Result<(), Gone> {
        self.refresh(out)?;
        for robot in self.cmd_vel.expired(Instant::now()) {
            self.dispatch(&robot, CommandKind::Stop);
        }
        let due = self
            .last_drop_warning
            .is_none_or(|at| at.elapsed() >= DROP_WARNING_EVERY);
        if self.dropped > self.dropped_told && due {
            let lost = self.dropped - self.dropped_told;
            self.dropped_told = self.dropped;
            self.last_drop_warning = Some(Instant::now());
            let message = format!(
                "this client reads too slowly: {lost} messages dropped ({} in all)",
                self.dropped
            );
            status(out, protocol::WARNING, message)?;
        }
        Ok(())
    }

    fn on_text(&mut self, out: &Outgoing, text: &str) -> Result<(), Gone> {
        let message = match serde_json::from_str::<ClientMessage>(text) {
            Ok(message) => message,
            Err(e) => {
                let why = format!("not a message this server takes ({e}); it supports subscribe, unsubscribe, advertise, unadvertise, getParameters and setParameters");
                return status(out, protocol::ERROR, why);
            }
        };
        match message {
            ClientMessage::Subscribe { subscriptions } => {
                for s in subscriptions {
                    if let Err(why) = self.subscribe(s.id, s.channel_id) {
                        status(out, protocol::ERROR, why.to_string())?;
                    }
                }
            }
            ClientMessage::Unsubscribe { subscription_ids } => {
                for id in subscription_ids {
                    if let Err(why) = self.unsubscribe(id) {
                        status(out, protocol::WARNING, why.to_string())?;
                    }
                }
            }
            ClientMessage::Advertise { channels } => {
                for channel in channels {
                    if let Err(why) = self.accept_channel(channel) {
                        status(out, protocol::ERROR, why.to_string())?;
                    }
                }
            }
            ClientMessage::GetParameters {
                parameter_names,
                id,
            } => {
                let parameters = super::parameters::values(&self.app.fleet, &parameter_names);
                parameter_values(out, parameters, id)?;
            }
            ClientMessage::SetParameters { parameters, id } => {
                let why = "the parameters are what each robot said about itself (its flags and robot.toml): read-only here".to_owned();
                status(out, protocol::ERROR, why)?;
                // Answered with the values as they are, as a refused set is.
                if id.is_some() {
                    let names: Vec<String> = parameters.into_iter().map(|p| p.name).collect();
                    let current = if names.is_empty() {
                        Vec::new()
                    } else {
                        super::parameters::values(&self.app.fleet, &names)
                    };
                    parameter_values(out, current, id)?;
                }
            }
            ClientMessage::Unadvertise { channel_ids } => {
                for id in channel_ids {
                    match self.publishing.remove(&id) {
                        Some(Target::CmdVel(robot)) => {
                            if self.cmd_vel.release(&robot) {
                                self.dispatch(&robot, CommandKind::Stop);
                            }
                        }
                        Some(Target::Command(_)) => {}
                        None => {
                            let why = format!(
                                "channel {id} was not advertised by this client: nothing to unadvertise"
                            );
                            status(out, protocol::WARNING, why)?;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn subscribe(&mut self, subscription: u32, channel: u32) -> Result<(), Refused> {
        if self.subscriptions.contains_key(&subscription) {
            return Err(Refused(format!(
                "subscription id {subscription} is already in use"
            )));
        }
        if self.subscriptions.len() >= MAX_SUBSCRIPTIONS {
            return Err(Refused(format!(
                "at most {MAX_SUBSCRIPTIONS} subscriptions per client"
            )));
        }
        let Some((robot, slot)) = self.channels.get(&channel).cloned() else {
            return Err(Refused(format!("no channel {channel} is advertised")));
        };
        let Some(advertised) = self.robots.get_mut(&robot) else {
            return Err(Refused(format!("no channel {channel} is advertised")));
        };
        if let Some(existing) = advertised.subscribed[slot] {
            return Err(Refused(format!(
                "channel {channel} is already subscribed as {existing}"
            )));
        }
        advertised.subscribed[slot] = Some(subscription);
        self.subscriptions.insert(subscription, channel);
        Ok(())
    }

    fn unsubscribe(&mut self, subscription: u32) -> Result<(), Refused> {
        let Some(channel) = self.subscriptions.remove(&subscription) else {
            return Err(Refused(format!(
                "subscription id {subscription} is not subscribed: nothing to unsubscribe"
            )));
        };
        if let Some((robot, slot)) = self.channels.get(&channel) {
            if let Some(advertised) = self.robots.get_mut(robot) {
                advertised.subscribed[*slot] = None;
            }
        }
        Ok(())
    }

    fn accept_channel(&mut self, channel: protocol::ClientChannel) -> Result<(), Refused> {
        if self.peer.access == Access::Viewer {
            return Err(Refused(format!(
                "cannot publish on {}: this connection's token is a viewer token, which may subscribe but never command",
                channel.topic
            )));
        }
        if channel.encoding != "json" {
            return Err(Refused(format!(
                "cannot publish on {} in {:?}: this server takes json",
                channel.topic, channel.encoding
            )));
        }
        let Some(target) = Target::of_topic(&channel.topic) else {
            return Err(Refused(format!(
                "cannot publish on {}: clients publish /robots/{{id}}/command ({{\"direction\",\"speed\"}}) or /robots/{{id}}/cmd_vel (geometry_msgs/Twist)",
                channel.topic
            )));
        };
        if !self.publishing.contains_key(&channel.id)
            && self.publishing.len() >= MAX_CLIENT_CHANNELS
        {
            return Err(Refused(format!(
                "at most {MAX_CLIENT_CHANNELS} client channels"
            )));
        }
        self.publishing.insert(channel.id, target);
        Ok(())
    }

    fn on_binary(&mut self, out: &Outgoing, data: &[u8]) -> Result<(), Gone> {
        if data.first() == Some(&protocol::SERVICE_CALL_REQUEST) {
            return self.on_service_call(out, data);
        }
        let Some((channel, payload)) = protocol::client_message_data(data) else {
            let why =
                "a binary message must be Client Message Data (opcode 1, channel id, payload) or a Service Call Request (opcode 2)";
            return status(out, protocol::ERROR, why.to_owned());
        };
        let Some(target) = self.publishing.get(&channel).cloned() else {
            let why = format!("channel {channel} was not advertised by this client");
            return status(out, protocol::ERROR, why);
        };
        let kind = match &target {
            Target::Command(_) => crate::api::strict_json::from_slice(payload)
                .map_err(|e| e.to_string())
                .and_then(|value| parse_drive_value(&value, &[]).map_err(|e| e.message)),
            Target::CmdVel(_) => twist_command(payload).map_err(|e| e.to_string()),
        };
        let kind = match kind {
            Ok(kind) => kind,
            Err(why) => {
                let why = format!("{}: {why}; nothing was sent", target.robot());
                return status(out, protocol::ERROR, why);
            }
        };
        let kind = match &target {
            Target::CmdVel(robot) => match self.cmd_vel.on_twist(robot, kind, Instant::now()) {
                Some(kind) => kind,
                None => return Ok(()),
            },
            Target::Command(_) => kind,
        };
        if let Err(e) = rate_limit(&self.app, &self.peer.connection, kind) {
            let why = format!("{}: {}", target.robot(), e.message);
            self.cmd_vel.forget(target.robot());
            return status(out, protocol::ERROR, why);
        }
        self.dispatch(target.robot(), kind);
        Ok(())
    }

    /// A Service Call Request: the fleet stop, answered when its round of stops has come
    /// back (through the loop), or a `serviceCallFailure` saying why not.
    fn on_service_call(&mut self, out: &Outgoing, data: &[u8]) -> Result<(), Gone> {
        let Some(call) = protocol::service_call_request(data) else {
            let why = "a Service Call Request must be opcode 2, service id, call id, encoding length, encoding, payload";
            return status(out, protocol::ERROR, why.to_owned());
        };
        let (service_id, call_id) = (call.service_id, call.call_id);
        let fail = |message: String| {
            let failure = ServerMessage::ServiceCallFailure {
                service_id,
                call_id,
                message,
            };
            out.send(Message::Text(failure.to_text().into()))
        };
        if let Some(why) = services::refusal(service_id, call.encoding, call.payload) {
            return fail(why);
        }
        if self.peer.access == Access::Viewer {
            return fail(format!(
                "{}: this connection's token is a viewer token, which may watch but never command",
                services::FLEET_STOP_NAME
            ));
        }
        let Ok(permit) = self.calls_waiting.clone().try_acquire_owned() else {
            return fail(format!(
                "{} calls of this client are waiting already; each of them stops the fleet when its round comes",
                services::CALLS_WAITING
            ));
        };
        let app = self.app.clone();
        let client = format!("foxglove {}", self.peer.client);
        let replies = self.service_replies.clone();
        tokio::spawn(async move {
            let stopped = crate::api::fleet_stop::FleetStops::request(&app, client).await;
            let payload = services::fleet_stop_response(&stopped);
            let response = protocol::service_call_response(&protocol::ServiceCall {
                service_id,
                call_id,
                encoding: "json",
                payload: &payload,
            });
            drop(permit);
            // The client may be gone; its stops were sent all the same.
            let _ = replies.send(Message::Binary(response.into())).await;
        });
        Ok(())
    }

    /// Sends `kind` to `robot` in a task of its own; its outcome comes back to the loop.
    /// Beyond the drives in flight a drive is refused (told); a stop never is.
    fn dispatch(&self, robot: &str, kind: CommandKind) {
        if kind.is_stop() {
            self.stops.stop(robot, kind);
            return;
        }
        let outcomes = self.outcomes.clone();
        let robot = robot.to_owned();
        let Ok(permit) = self.in_flight.clone().try_acquire_owned() else {
            let _ = outcomes.try_send((
                robot,
                Err(Refused("too many commands waiting for acks".to_owned())),
            ));
            return;
        };
        let app = self.app.clone();
        let client = format!("foxglove {}", self.peer.client);
        tokio::spawn(async move {
            let outcome = send(&app, &robot, kind, &client).await;
            drop(permit);
            let outcome = refusal(&outcome).map_or(Ok(()), Err);
            // The client may be gone.
            let _ = outcomes.send((robot, outcome)).await;
        });
    }
}

/// Why a command did not do what it asked, or `None` when the robot accepted it.
fn refusal(
    outcome: &Result<crate::api::robots::AckView, crate::api::error::ApiError>,
) -> Option<Refused> {
    match outcome {
        Ok(ack) if ack.result == proto::AckResult::Accepted => None,
        Ok(ack) => Some(Refused(format!(
            "refused: {}",
            ack.reason
                .clone()
                .unwrap_or_else(|| format!("{:?}", ack.result))
        ))),
        Err(e) => Some(Refused(e.message.clone())),
    }
}
