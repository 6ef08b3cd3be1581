//! Foxglove live (interfaces §4): `GET /api/v1/foxglove` speaks the Foxglove WebSocket
//! protocol behind the station's tokens, on its port and TLS.
//!
//! Per robot the station advertises `/robots/{id}/state` (json, the archive's schemars
//! schema) and `/robots/{id}/events` (`foxglove.Log`); a client subscribes, and may
//! publish `/robots/{id}/command` or `/robots/{id}/cmd_vel` (`geometry_msgs/Twist`, what
//! Foxglove's Teleop panel sends) when its token may command, and call the service
//! `/fleet/stop` (`services.rs`). Each client follows the
//! fleet's broadcast feed, whose frames are serialised once for everyone; a client that
//! reads too slowly loses frames of its own and is told, and slows nobody else.

mod channels;
mod outgoing;
mod parameters;
pub mod protocol;
mod services;
mod session;
mod teleop;

pub use channels::{ChannelRegistry, Topic};
pub use teleop::twist_command;

use crate::api::error::ApiError;
use crate::api::ws::FeedQuery;
use crate::api::AppState;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;

/// What every Foxglove client of one station shares.
#[derive(Debug)]
pub struct Hub {
    /// Shown by Foxglove as the server's name.
    pub name: String,
    /// New at every station start: a client can tell a reconnection from a new server.
    pub session_id: String,
    pub channels: ChannelRegistry,
    state_schema: String,
    log_schema: String,
}

impl Hub {
    pub fn new(station_id: &str) -> Hub {
        let started = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        Hub {
            name: format!("vibrobot ground station {station_id}"),
            session_id: format!("{station_id}-{started:x}-{:08x}", rand::random::<u32>()),
            channels: ChannelRegistry::default(),
            state_schema: String::from_utf8(crate::archive::schema::state_schema())
                .unwrap_or_default(),
            log_schema: String::from_utf8(crate::archive::schema::foxglove_log_schema())
                .unwrap_or_default(),
        }
    }

    /// The channel of `topic` as it is advertised.
    fn channel(&self, id: u32, topic: &Topic) -> protocol::Channel<'_> {
        let (schema_name, schema) = match topic.kind {
            crate::fleet::FrameKind::State => ("vibrobot.State", self.state_schema.as_str()),
            crate::fleet::FrameKind::Event => ("foxglove.Log", self.log_schema.as_str()),
        };
        protocol::Channel {
            id,
            topic: topic.name(),
            encoding: "json",
            schema_name,
            schema,
            schema_encoding: "jsonschema",
        }
    }
}

/// `GET /api/v1/foxglove`: the upgrade, answered with the Foxglove subprotocol the
/// client offered (the token may come as for `/ws`: header, subprotocol or query).
#[utoipa::path(
    get,
    path = "/foxglove",
    operation_id = "foxglove",
    tag = "feeds",
    params(("hz" = Option<f64>, Query, description = "At most this many states per robot and second for this client, the latest winning (0 < hz <= 1000); events are never throttled"), ("access_token" = Option<String>, Query, description = "The token, for clients that cannot send headers")),
    responses(
        (status = 101, description = "The Foxglove WebSocket protocol (foxglove.sdk.v1 or foxglove.websocket.v1, as offered)"),
        (status = 400, description = "Neither Foxglove subprotocol was offered (`unsupported_subprotocol`), or not a WebSocket handshake", body = crate::api::openapi::ErrorBody),
        (status = 401, description = "No or a wrong token", body = crate::api::openapi::ErrorBody),
        (status = 403, description = "A web page from a foreign origin (`forbidden_origin`)", body = crate::api::openapi::ErrorBody),
        (status = 422, description = "hz out of range (`value_out_of_range`)", body = crate::api::openapi::ErrorBody),
    )
)]
pub(crate) async fn upgrade(
    State(app): State<AppState>,
    peer: session::Peer,
    FeedQuery { hz, .. }: FeedQuery,
    headers: HeaderMap,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let offered: Vec<&str> = crate::api::auth::offered_protocols(&headers).collect();
    let Some(protocol) = protocol::SUBPROTOCOLS
        .into_iter()
        .find(|p| offered.contains(p))
    else {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "unsupported_subprotocol",
            format!(
                "offer the WebSocket subprotocol {} (Foxglove does)",
                protocol::SUBPROTOCOLS.join(" or ")
            ),
        ));
    };
    Ok(crate::api::ws::sized(upgrade)
        .protocols([protocol])
        .on_upgrade(move |socket| session::serve(app, socket, hz, peer)))
}
