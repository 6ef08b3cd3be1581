//! WebSocket feeds: every state and event frame of one robot (`/robots/{id}/ws`) or all
//! (`/ws`); clients may send commands and get acks. A client too slow to keep up loses
//! frames (its own buffer overflows; nobody else is slowed) and is told how many.

use super::auth::Access;
use super::robots::{parse_drive_value, send};
use super::AppState;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Path, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::Extension;
use futures_util::{SinkExt, StreamExt};
use std::net::SocketAddr;
use tokio::sync::{broadcast, mpsc};

pub async fn all(
    State(app): State<AppState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    Extension(access): Extension<Access>,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Response {
    answer_protocol(upgrade, &headers)
        .on_upgrade(move |socket| serve(app, socket, None, client, access))
}

pub async fn robot(
    State(app): State<AppState>,
    Path(id): Path<String>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    Extension(access): Extension<Access>,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Result<Response, super::error::ApiError> {
    if app.fleet.online(&id).is_none() {
        return Err(super::error::ApiError::unknown_robot(&id));
    }
    Ok(answer_protocol(upgrade, &headers)
        .on_upgrade(move |socket| serve(app, socket, Some(id), client, access)))
}

/// A browser that offered subprotocols fails the connection unless the answer names one
/// of them: `vibrobot.v1` when offered, else the token protocol it sent.
fn answer_protocol(upgrade: WebSocketUpgrade, headers: &HeaderMap) -> WebSocketUpgrade {
    let mut known = vec![super::auth::WS_PROTOCOL.to_owned()];
    known.extend(super::auth::offered_token_protocol(headers).map(str::to_owned));
    upgrade.protocols(known)
}

async fn serve(
    app: AppState,
    socket: WebSocket,
    only: Option<String>,
    client: SocketAddr,
    access: Access,
) {
    let (mut sink, mut stream) = socket.split();
    let mut feed = app.fleet.subscribe();
    let (replies_tx, mut replies) = mpsc::channel::<String>(16);
    let mut dropped: u64 = 0;
    loop {
        tokio::select! {
            frame = feed.recv() => match frame {
                Ok(frame) => {
                    if only.as_deref().is_some_and(|id| id != &*frame.robot_id) {
                        continue;
                    }
                    if sink.send(Message::Text(Utf8Bytes::from(&*frame.json))).await.is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(lost)) => {
                    dropped += lost;
                    let notice = serde_json::json!({ "type": "dropped", "count": lost, "total": dropped });
                    if sink.send(Message::Text(notice.to_string().into())).await.is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Closed) => return,
            },
            Some(reply) = replies.recv() => {
                if sink.send(Message::Text(reply.into())).await.is_err() {
                    return;
                }
            }
            message = stream.next() => match message {
                Some(Ok(Message::Text(text))) => {
                    // Commands wait for an ack; do not hold up the feed meanwhile.
                    let (app, only, replies) = (app.clone(), only.clone(), replies_tx.clone());
                    tokio::spawn(async move {
                        let who = format!("ws:{client}");
                        let reply = handle_client_message(&app, only.as_deref(), text.as_str(), &who, access).await;
                        let _ = replies.send(reply).await;
                    });
                }
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => {}
            },
        }
    }
}

/// `{"type":"command","direction","speed"[,"robot_id"]}` → `{"type":"ack",...}` or
/// `{"type":"error","error":{...}}`.
async fn handle_client_message(
    app: &AppState,
    only: Option<&str>,
    text: &str,
    client: &str,
    access: Access,
) -> String {
    let result = async {
        let value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| super::error::ApiError::malformed(format!("not JSON: {e}")))?;
        if value.get("type").and_then(|t| t.as_str()) != Some("command") {
            return Err(super::error::ApiError::malformed(
                "expected {\"type\":\"command\",...}",
            ));
        }
        let robot_id = match (only, value.get("robot_id").and_then(|v| v.as_str())) {
            (Some(id), _) => id.to_owned(),
            (None, Some(id)) => id.to_owned(),
            (None, None) => {
                return Err(super::error::ApiError::malformed(
                    "missing field \"robot_id\"",
                ))
            }
        };
        let kind = parse_drive_value(&value)?;
        if access == Access::Viewer {
            return Err(super::error::ApiError::viewer_only());
        }
        let ack = send(app, &robot_id, kind, client).await?;
        Ok((robot_id, ack))
    }
    .await;
    match result {
        Ok((robot_id, ack)) => {
            let mut v = serde_json::to_value(&ack).unwrap_or_default();
            v["type"] = "ack".into();
            v["robot_id"] = robot_id.into();
            v.to_string()
        }
        Err(e) => serde_json::json!({
            "type": "error",
            "error": { "code": e.code, "message": e.message, "status": e.status.as_u16() }
        })
        .to_string(),
    }
}
