//! WebSocket feeds: every state and event frame of one robot (`/robots/{id}/ws`) or all
//! (`/ws`); clients may send commands and get acks. A client too slow to keep up loses
//! frames (its own buffer overflows; nobody else is slowed) and is told how many.

use super::auth::Access;
use super::closing;
use super::error::{query_params, quoted_in_part, ApiError};
use super::robots::{parse_drive_value, rate_limit, send};
use super::stops::StopLane;
use super::AppState;
use crate::feed::{ClientFeed, Next};
use crate::http_server::Connection;
use crate::metrics::{DropReason, Endpoint};
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::FromRequestParts;
use axum::extract::{ConnectInfo, Path, State};
use axum::http::request::Parts;
use axum::http::HeaderMap;
use axum::response::Response;
use futures_util::{FutureExt, SinkExt, StreamExt};
use proto::CommandKind;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::task::AbortOnDropHandle;

/// A feed's query: `?hz=N` (at most N states per robot and second for this client,
/// latest wins) and, on `/ws`, `?robots=r1,r7` (only those robots).
#[derive(Debug, Clone)]
pub(crate) struct FeedQuery {
    pub(crate) hz: Option<f64>,
    pub(crate) robots: Option<Vec<String>>,
}

/// What a feed's query may hold (the token too, for clients that cannot send headers).
const FEED_QUERY_KEYS: [&str; 3] = ["hz", "robots", "access_token"];

/// `r1,r7`: robot ids, at most the fleet's size of them.
fn parse_robots(text: &str) -> Result<Vec<String>, ApiError> {
    let ids: Vec<String> = text
        .split(',')
        .map(str::trim)
        .filter(|id| !id.is_empty())
        .map(str::to_owned)
        .collect();
    if ids.is_empty() || ids.len() > crate::fleet::MAX_ROBOTS {
        return Err(ApiError::out_of_range(
            "robots",
            format!(
                "must list 1 to {} robot ids, comma-separated",
                crate::fleet::MAX_ROBOTS
            ),
        ));
    }
    if let Some(bad) = ids.iter().find(|id| !proto::keys::is_valid_view_id(id)) {
        return Err(ApiError::out_of_range(
            "robots",
            format!("{bad:?} is not a robot id: {}", proto::keys::VIEW_ID_RULE),
        ));
    }
    Ok(ids)
}

impl<S: Send + Sync> FromRequestParts<S> for FeedQuery {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        let params = query_params(&parts.uri, &FEED_QUERY_KEYS, "a feed")?;
        let hz = params
            .get("hz")
            .map(|hz| {
                crate::feed::parse_hz(hz).map_err(|e| ApiError::out_of_range("hz", e.to_string()))
            })
            .transpose()?;
        let robots = params.get("robots").map(|r| parse_robots(r)).transpose()?;
        Ok(FeedQuery { hz, robots })
    }
}

/// The whole fleet's feed.
#[utoipa::path(
    get,
    path = "/ws",
    operation_id = "fleet_feed",
    tag = "feeds",
    params(("hz" = Option<f64>, Query, description = "At most this many states per robot and second for this client, the latest winning (0 < hz <= 1000); events are never throttled"), ("robots" = Option<String>, Query, description = "Only these robots, comma-separated ids (r1,r7)"), ("access_token" = Option<String>, Query, description = "The token, for clients that cannot send headers")),
    responses(
        (status = 101, description = "A WebSocket of `{\"type\":\"state\"|\"event\",\"robot_id\",...}` frames; the client may send `{\"type\":\"command\",\"robot_id\",\"direction\",\"speed\"}` or `{\"type\":\"stop\",\"robot_id\"}` and gets `ack` or `error` frames"),
        (status = 400, description = "Not a WebSocket handshake, or an unknown or repeated query parameter (`malformed_query`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A web page from a foreign origin (`forbidden_origin`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "hz out of range (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn all(
    State(app): State<AppState>,
    peer: Peer,
    query: FeedQuery,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Response {
    answer_protocol(upgrade, &headers)
        .on_upgrade(move |socket| serve(app, socket, None, query, peer))
}

/// One robot's feed.
#[utoipa::path(
    get,
    path = "/robots/{id}/ws",
    operation_id = "robot_feed",
    tag = "feeds",
    params(("id" = String, Path, description = "The robot's id", example = "r1"), ("hz" = Option<f64>, Query, description = "At most this many states per robot and second for this client, the latest winning (0 < hz <= 1000); events are never throttled"), ("access_token" = Option<String>, Query, description = "The token, for clients that cannot send headers")),
    responses(
        (status = 101, description = "A WebSocket of this robot's state and event frames; commands need no robot_id"),
        (status = 400, description = "Not a WebSocket handshake, or an unknown or repeated query parameter (`malformed_query`)", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A web page from a foreign origin (`forbidden_origin`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "hz out of range (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
        (status = 404, description = "No robot with this id has been seen (`unknown_robot`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub async fn robot(
    State(app): State<AppState>,
    Path(id): Path<String>,
    peer: Peer,
    FeedQuery { hz, .. }: FeedQuery,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    if app.fleet.online(&id).is_none() {
        return Err(ApiError::unknown_robot(&id));
    }
    Ok(
        answer_protocol(upgrade, &headers).on_upgrade(move |socket| {
            let query = FeedQuery {
                hz,
                robots: Some(vec![id.clone()]),
            };
            serve(app, socket, Some(id), query, peer)
        }),
    )
}

/// Who is on the other end of a WebSocket (this API's or Foxglove's).
#[derive(Debug, Clone)]
pub(crate) struct Peer {
    pub(crate) client: SocketAddr,
    pub(crate) access: Access,
    pub(crate) connection: Arc<Connection>,
}

impl<S: Send + Sync> FromRequestParts<S> for Peer {
    type Rejection = ApiError;

    /// What the accept loop (address, connection) and the token check (access) left.
    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        let extension = |what: &str| {
            ApiError::new(
                axum::http::StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                format!("the request has no {what}"),
            )
        };
        Ok(Peer {
            client: parts
                .extensions
                .get::<ConnectInfo<SocketAddr>>()
                .ok_or_else(|| extension("peer address"))?
                .0,
            access: *parts
                .extensions
                .get::<Access>()
                .ok_or_else(|| extension("access"))?,
            connection: parts
                .extensions
                .get::<Arc<Connection>>()
                .ok_or_else(|| extension("connection"))?
                .clone(),
        })
    }
}

/// The server pings a quiet socket this often, so that the API's idle timeout only
/// closes sockets whose client is gone.
pub(crate) const PING_EVERY: Duration = Duration::from_secs(15);

/// How long a write to a client's socket (`/ws`, Foxglove) may wait for the client
/// beyond the time its bytes take at [`SLOWEST_CLIENT_BYTES_PER_S`]. A client that takes
/// nothing for that long (a peer gone without a word, a program stuck) is let go: its
/// session, feed and place among the clients were held for as long as the TCP
/// connection lived. A slow client is not: its states are thinned in its feed, and what
/// it is sent (a fleet's Foxglove advertisement is megabytes) it may take slowly.
pub const WRITE_STALL: Duration = Duration::from_secs(10);

/// The slowest a client may take what it is sent and be served: 16 KiB/s.
pub const SLOWEST_CLIENT_BYTES_PER_S: f64 = 16.0 * 1024.0;

/// What the socket's writer (tungstenite) buffers before a write waits for the client:
/// a write may have that much to push out besides its own bytes.
const SOCKET_WRITE_BUFFER: usize = 128 * 1024;

/// How long a write of `bytes` may wait for the client.
pub fn write_limit(bytes: usize) -> Duration {
    let pushed = (bytes + SOCKET_WRITE_BUFFER) as f64;
    WRITE_STALL + Duration::from_secs_f64(pushed / SLOWEST_CLIENT_BYTES_PER_S)
}

/// The bytes of `message` a write puts on the socket (its payload).
pub(crate) fn message_bytes(message: &Message) -> usize {
    match message {
        Message::Text(text) => text.len(),
        Message::Binary(data) | Message::Ping(data) | Message::Pong(data) => data.len(),
        Message::Close(frame) => frame.as_ref().map_or(0, |f| f.reason.len()),
    }
}

/// Whether `write` (a feed, a flush, a send) of `bytes` to `client` ended well within
/// [`write_limit`]; a client let go for taking nothing is logged.
pub(crate) async fn written<E>(
    client: SocketAddr,
    bytes: usize,
    write: impl std::future::Future<Output = Result<(), E>>,
) -> bool {
    let limit = write_limit(bytes);
    match tokio::time::timeout(limit, write).await {
        Ok(result) => result.is_ok(),
        Err(_) => {
            tracing::info!(%client, "WebSocket client did not take {bytes} bytes within {} s: let go", limit.as_secs());
            false
        }
    }
}

/// Drives a WebSocket client may have waiting for their acks at once; more are answered
/// with an error rather than queued (stops never are: `stops.rs`).
pub(crate) const COMMANDS_IN_FLIGHT: usize = 8;

/// A browser that offered subprotocols fails the connection unless the answer names one
/// of them: `vibrobot.v1` when offered, else the token protocol it sent.
fn answer_protocol(upgrade: WebSocketUpgrade, headers: &HeaderMap) -> WebSocketUpgrade {
    let mut known = vec![super::auth::WS_PROTOCOL.to_owned()];
    known.extend(super::auth::offered_token_protocol(headers).map(str::to_owned));
    sized(upgrade).protocols(known)
}

/// Acks and error frames waiting for the writer: room for a burst of refusals (the
/// rate limit answers each command it refuses), bounded for a client that sends and
/// never reads.
const REPLIES_WAITING: usize = 1024;

/// Frames written at most per flush, on `/ws` and to Foxglove clients: a busy feed goes
/// out in large writes (a viewer wakes to ~100 ready frames at 50,000 states/s), and
/// other frames (acks, pings) are not kept waiting behind an unbounded one.
pub(crate) const WRITE_BATCH: usize = 256;

/// Largest text or binary message a client may send on `/ws` or to Foxglove: commands,
/// stops and subscriptions are small. A larger one ends the socket instead of being
/// buffered (tungstenite's own default is 64 MiB).
const MAX_CLIENT_MESSAGE: usize = 64 * 1024;

/// Each socket's read buffer. tungstenite zero-fills the free part of it before every
/// read attempt, and a serve loop polls for a read between its batches: at tungstenite's
/// default 128 KiB that zeroing was 5.5 % of the station's CPU at 50,000 states/s.
const READ_BUFFER: usize = 4 * 1024;

/// The limits and buffers every WebSocket of the station (`/ws`, Foxglove) has.
pub(crate) fn sized(upgrade: WebSocketUpgrade) -> WebSocketUpgrade {
    upgrade
        .read_buffer_size(READ_BUFFER)
        .max_message_size(MAX_CLIENT_MESSAGE)
        .max_frame_size(MAX_CLIENT_MESSAGE)
}

/// Close code of a client whose event lane overflowed (RFC 6455: try again later).
pub(crate) const CLOSE_TOO_SLOW: u16 = 1013;
pub(crate) const CLOSE_TOO_SLOW_REASON: &str =
    "events lost: this client reads too slowly (states are dropped first; events never)";

async fn serve(
    app: AppState,
    socket: WebSocket,
    only: Option<String>,
    query: FeedQuery,
    peer: Peer,
) {
    let (mut sink, stream) = socket.split();
    let _counted = app.metrics.client(Endpoint::WebSocket);
    let mut feed = ClientFeed::new(
        &app.fleet,
        query.robots.as_deref(),
        query.hz,
        app.metrics.clone(),
        Endpoint::WebSocket,
    );
    let client = peer.client;
    let (replies_tx, mut replies) = mpsc::channel::<String>(REPLIES_WAITING);
    // The client's messages are read on a task of their own: a client that stops
    // reading fills its socket, the writes below wait for it, and its stop must still
    // be read. Dropping the handle (the session ends) ends the reader.
    let mut reader = AbortOnDropHandle::new(tokio::spawn(read_client(
        app.clone(),
        stream,
        only,
        peer,
        replies_tx,
    )));
    let mut dropped: u64 = 0;
    let mut stopping = app.closing.watch();
    let mut ping = tokio::time::interval(PING_EVERY);
    ping.tick().await;
    'session: loop {
        tokio::select! {
            () = closing::stopped(&mut stopping) => {
                let close = CloseFrame { code: closing::CLOSE_GOING_AWAY, reason: closing::CLOSE_GOING_AWAY_REASON.into() };
                // A client that does not read is not waited for.
                let _ = tokio::time::timeout(closing::CLOSE_GRACE, sink.send(Message::Close(Some(close)))).await;
                break 'session;
            }
            _ = ping.tick() => {
                if !written(client, 0, sink.send(Message::Ping(Vec::new().into()))).await {
                    break 'session;
                }
            }
            next = feed.next() => {
                // What is ready now goes out in one write, not a write (a send syscall)
                // per frame: per-frame writes were a third of the station's CPU at
                // 50,000 states/s with one viewer.
                let mut next = Some(next);
                let (mut batched, mut batch_bytes) = (0, 0);
                while let Some(item) = next.take() {
                    let message = match item {
                        Next::Frame(frame) => Message::Text(frame.json),
                        Next::StatesLost(lost) => {
                            dropped += lost;
                            let notice = serde_json::json!({ "type": "dropped", "count": lost, "total": dropped });
                            Message::Text(notice.to_string().into())
                        }
                        Next::EventsOverflowed(lost) => {
                            app.metrics.frames_dropped(Endpoint::WebSocket, DropReason::SlowClient, lost);
                            let close = CloseFrame { code: CLOSE_TOO_SLOW, reason: CLOSE_TOO_SLOW_REASON.into() };
                            // Its socket is full by now: a client that does not read is not waited for.
                            let _ = tokio::time::timeout(closing::CLOSE_GRACE, sink.send(Message::Close(Some(close)))).await;
                            break 'session;
                        }
                        Next::Closed => break 'session,
                    };
                    let bytes = message_bytes(&message);
                    batch_bytes += bytes;
                    if !written(client, bytes, sink.feed(message)).await {
                        break 'session;
                    }
                    batched += 1;
                    if batched < WRITE_BATCH {
                        // Cancel-safe (`ClientFeed::next`): nothing is lost when it is
                        // not ready.
                        next = feed.next().now_or_never();
                    }
                }
                if !written(client, batch_bytes, sink.flush()).await {
                    break 'session;
                }
            }
            Some(reply) = replies.recv() => {
                if !written(client, reply.len(), sink.send(Message::Text(reply.into()))).await {
                    break 'session;
                }
            }
            // The client closed, or its socket failed.
            _ = &mut reader => break 'session,
        }
    }
    // A Close the client sent is answered (the library queues the answer; closing sends
    // it), and one the station sent is finished; a deaf client is not waited for.
    let _ = tokio::time::timeout(closing::CLOSE_GRACE, sink.close()).await;
}

/// Reads the client's messages until it closes: each checked and rate-limited here,
/// then sent on a task of its own, whose ack (or error) goes to the writer through
/// `replies`. A socket may have only so many drives waiting; its stops are never
/// refused (`stops.rs`). Never waits for the writer: an ack or error frame the writer has
/// no room for is dropped (the client is not reading), a command is sent regardless.
async fn read_client(
    app: AppState,
    mut stream: futures_util::stream::SplitStream<WebSocket>,
    only: Option<String>,
    peer: Peer,
    replies: mpsc::Sender<String>,
) {
    let in_flight = Arc::new(tokio::sync::Semaphore::new(COMMANDS_IN_FLIGHT));
    let client = format!("ws:{}", peer.client);
    let stops = {
        let replies = replies.clone();
        StopLane::new(
            app.clone(),
            client.clone(),
            Arc::new(move |robot_id, outcome, count| {
                let reply = answer_frame(robot_id, outcome);
                // A frame for each stop the client sent (folded ones share the outcome
                // of the stop that answered them); dropped when the writer has no room
                // (the client is not reading), as any reply.
                for _ in 0..count {
                    if replies.try_send(reply.clone()).is_err() {
                        break;
                    }
                }
            }),
        )
    };
    loop {
        let text = match stream.next().await {
            Some(Ok(Message::Text(text))) => text,
            // Some client libraries send bytes: a stop sent so must not be ignored.
            Some(Ok(Message::Binary(bytes))) => match String::from_utf8(bytes.to_vec()) {
                Ok(text) => text.into(),
                Err(_) => {
                    let why = "a message must be JSON text; this binary one is not UTF-8";
                    let _ = replies.try_send(error_frame(&ApiError::malformed(why)));
                    continue;
                }
            },
            Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
            Some(Ok(_)) => continue,
        };
        let (robot_id, kind) =
            match check_client_message(&app, only.as_deref(), text.as_str(), &peer) {
                Ok(checked) => checked,
                Err(e) => {
                    let _ = replies.try_send(error_frame(&e));
                    continue;
                }
            };
        if kind.is_stop() {
            stops.stop(&robot_id, kind);
            continue;
        }
        let Ok(permit) = in_flight.clone().try_acquire_owned() else {
            let e = ApiError::new(
                axum::http::StatusCode::TOO_MANY_REQUESTS,
                crate::api::error::RATE_LIMITED,
                "too many commands waiting for their acks on this socket",
            );
            let _ = replies.try_send(error_frame(&e));
            continue;
        };
        let (app, replies, client) = (app.clone(), replies.clone(), client.clone());
        tokio::spawn(async move {
            let outcome = send(&app, &robot_id, kind, &client).await;
            drop(permit);
            // Not waiting either: a client that sends commands and never reads would
            // otherwise leave a task per command behind.
            let _ = replies.try_send(answer_frame(&robot_id, &outcome));
        });
    }
}

/// The ack frame of a command's outcome, or its error frame.
fn answer_frame(robot_id: &str, outcome: &Result<super::robots::AckView, ApiError>) -> String {
    match outcome {
        Ok(ack) => ack_frame(robot_id, ack),
        Err(e) => error_frame(e),
    }
}

/// `{"type":"command","direction","speed"[,"robot_id"]}` or `{"type":"stop"[,"robot_id"]}`
/// (on `/ws` the robot id is required), checked and rate-limited: the robot and what to
/// send it, or the error frame's error.
fn check_client_message(
    app: &AppState,
    only: Option<&str>,
    text: &str,
    peer: &Peer,
) -> Result<(String, CommandKind), super::error::ApiError> {
    let value =
        super::strict_json::from_str(text).map_err(|e| ApiError::malformed(e.to_string()))?;
    let stop = match value.get("type").and_then(|t| t.as_str()) {
        Some("command") => false,
        Some("stop") => true,
        _ => {
            return Err(ApiError::malformed(
                "expected {\"type\":\"command\",...} or {\"type\":\"stop\",...}",
            ))
        }
    };
    let named = match value.get("robot_id") {
        None => None,
        Some(v) => Some(
            v.as_str()
                .ok_or_else(|| ApiError::malformed("\"robot_id\" must be a string"))?,
        ),
    };
    let robot_id = match (only, named) {
        // On a robot's own socket a message naming another robot is a mistake, not a
        // command for this one: sending it here would move the wrong robot.
        (Some(id), Some(named)) if named != id => {
            return Err(ApiError::malformed(format!(
                "robot_id {} is not this socket's robot {id:?}; nothing was sent",
                quoted_in_part(named)
            )))
        }
        (Some(id), _) => id.to_owned(),
        (None, Some(id)) => id.to_owned(),
        (None, None) => return Err(ApiError::malformed("missing field \"robot_id\"")),
    };
    let kind = if stop {
        CommandKind::Stop
    } else {
        parse_drive_value(&value, &["type", "robot_id"])?
    };
    if peer.access == Access::Viewer {
        return Err(ApiError::viewer_only());
    }
    rate_limit(app, &peer.connection, kind)?;
    Ok((robot_id, kind))
}

fn ack_frame(robot_id: &str, ack: &super::robots::AckView) -> String {
    let mut v = serde_json::to_value(ack).unwrap_or_default();
    v["type"] = "ack".into();
    v["robot_id"] = robot_id.into();
    v.to_string()
}

fn error_frame(e: &super::error::ApiError) -> String {
    serde_json::json!({
        "type": "error",
        "error": { "code": e.code, "message": e.message, "status": e.status.as_u16() }
    })
    .to_string()
}
