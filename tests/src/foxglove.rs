//! A Foxglove WebSocket protocol client, as Foxglove itself speaks to the station.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use crate::WAIT;
use futures_util::{SinkExt, StreamExt};
use serde_json::Value;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::{self, Message};
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

/// What the server sent.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    Json(Value),
    Data {
        subscription: u32,
        time_ns: u64,
        payload: Vec<u8>,
    },
    /// A Service Call Response (opcode 3).
    ServiceResponse {
        service: u32,
        call: u32,
        encoding: String,
        payload: Vec<u8>,
    },
}

#[derive(Debug)]
pub struct FoxgloveClient {
    socket: WebSocketStream<MaybeTlsStream<TcpStream>>,
    /// The subprotocol the server answered.
    pub protocol: String,
}

/// The handshake request for `/api/v1/foxglove` under `base` (`http://host/api/v1`).
pub fn request(
    base: &str,
    token: Option<&str>,
    protocol: &str,
) -> tungstenite::handshake::client::Request {
    let url = format!("{}/foxglove", base.replacen("http", "ws", 1));
    let mut request = url.into_client_request().unwrap();
    let headers = request.headers_mut();
    headers.insert("sec-websocket-protocol", protocol.parse().unwrap());
    if let Some(token) = token {
        headers.insert("authorization", format!("Bearer {token}").parse().unwrap());
    }
    request
}

impl FoxgloveClient {
    pub async fn connect(
        base: &str,
        token: Option<&str>,
        protocol: &str,
    ) -> Result<FoxgloveClient, tungstenite::Error> {
        FoxgloveClient::connect_request(request(base, token, protocol)).await
    }

    /// With a handshake the caller adjusted (a query string, say).
    pub async fn connect_request(
        request: tungstenite::handshake::client::Request,
    ) -> Result<FoxgloveClient, tungstenite::Error> {
        let (socket, response) =
            tokio::time::timeout(WAIT, tokio_tungstenite::connect_async(request))
                .await
                .expect("handshake in time")?;
        let protocol = response
            .headers()
            .get("sec-websocket-protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_owned();
        Ok(FoxgloveClient { socket, protocol })
    }

    /// On a socket the caller made (say, with a tiny receive buffer).
    pub async fn connect_on(
        stream: TcpStream,
        base: &str,
        token: Option<&str>,
        protocol: &str,
    ) -> FoxgloveClient {
        let request = request(base, token, protocol);
        let (socket, _) = tokio_tungstenite::client_async(request, MaybeTlsStream::Plain(stream))
            .await
            .unwrap();
        FoxgloveClient {
            socket,
            protocol: protocol.to_owned(),
        }
    }

    /// The next message, or `None` when nothing came within `timeout` (or it closed).
    pub async fn next_within(&mut self, timeout: std::time::Duration) -> Option<Incoming> {
        loop {
            let message = tokio::time::timeout(timeout, self.socket.next())
                .await
                .ok()??
                .ok()?;
            match message {
                Message::Text(text) => {
                    return Some(Incoming::Json(serde_json::from_str(&text).unwrap()))
                }
                Message::Binary(data) if data[0] == 3 => {
                    let length = u32::from_le_bytes(data[9..13].try_into().unwrap()) as usize;
                    return Some(Incoming::ServiceResponse {
                        service: u32::from_le_bytes(data[1..5].try_into().unwrap()),
                        call: u32::from_le_bytes(data[5..9].try_into().unwrap()),
                        encoding: String::from_utf8(data[13..13 + length].to_vec()).unwrap(),
                        payload: data[13 + length..].to_vec(),
                    });
                }
                Message::Binary(data) => {
                    assert_eq!(data[0], 1, "server binary opcode");
                    return Some(Incoming::Data {
                        subscription: u32::from_le_bytes(data[1..5].try_into().unwrap()),
                        time_ns: u64::from_le_bytes(data[5..13].try_into().unwrap()),
                        payload: data[13..].to_vec(),
                    });
                }
                Message::Close(_) => return None,
                _ => {}
            }
        }
    }

    /// The next JSON message whose `op` is `op` (others skipped); fails after `WAIT`.
    pub async fn next_op(&mut self, op: &str) -> Value {
        let deadline = tokio::time::Instant::now() + WAIT;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            match self.next_within(left).await {
                Some(Incoming::Json(value)) if value["op"] == op => return value,
                Some(_) => {}
                None => panic!("no {op:?} message in time"),
            }
        }
    }

    /// Reads advertisements until `topic` is among them; its channel (as advertised).
    pub async fn channel(&mut self, topic: &str) -> Value {
        let deadline = tokio::time::Instant::now() + WAIT;
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            match self.next_within(left).await {
                Some(Incoming::Json(value)) if value["op"] == "advertise" => {
                    let channels = value["channels"].as_array().unwrap();
                    if let Some(channel) = channels.iter().find(|c| c["topic"] == topic) {
                        return channel.clone();
                    }
                }
                Some(_) => {}
                None => panic!("{topic} never advertised"),
            }
        }
    }

    pub async fn send(&mut self, value: Value) {
        self.socket
            .send(Message::Text(value.to_string().into()))
            .await
            .unwrap();
    }

    /// Client Message Data on `channel`.
    pub async fn publish(&mut self, channel: u32, payload: &[u8]) {
        let mut frame = vec![1u8];
        frame.extend_from_slice(&channel.to_le_bytes());
        frame.extend_from_slice(payload);
        self.send_binary(frame).await;
    }

    /// A Service Call Request (opcode 2) to `service`, numbered `call`.
    pub async fn call_service(&mut self, service: u32, call: u32, encoding: &str, payload: &[u8]) {
        let mut frame = vec![2u8];
        frame.extend_from_slice(&service.to_le_bytes());
        frame.extend_from_slice(&call.to_le_bytes());
        frame.extend_from_slice(&(encoding.len() as u32).to_le_bytes());
        frame.extend_from_slice(encoding.as_bytes());
        frame.extend_from_slice(payload);
        self.send_binary(frame).await;
    }

    /// Any binary message, as it is.
    pub async fn send_binary(&mut self, frame: Vec<u8>) {
        self.socket
            .send(Message::Binary(frame.into()))
            .await
            .unwrap();
    }
}

/// Whether `value` fits `schema`, for the JSON Schema subset schemars writes (`type`,
/// `properties`, `required`, `$ref` into `$defs`, `enum`, `const`, `oneOf`/`anyOf`,
/// `items`, `minimum`); the first mismatch is the error.
pub fn check_schema(schema: &Value, value: &Value) -> Result<(), String> {
    check_at(schema, schema, value, "$")
}

fn check_at(root: &Value, schema: &Value, value: &Value, at: &str) -> Result<(), String> {
    if let Some(reference) = schema["$ref"].as_str() {
        let name = reference
            .rsplit('/')
            .next()
            .ok_or_else(|| format!("{at}: bad $ref {reference}"))?;
        let target = &root["$defs"][name];
        if target.is_null() {
            return Err(format!("{at}: $ref {reference} not in $defs"));
        }
        return check_at(root, target, value, at);
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(options) = schema[key].as_array() {
            if !options.iter().any(|o| check_at(root, o, value, at).is_ok()) {
                return Err(format!("{at}: {value} fits none of {key}"));
            }
        }
    }
    if let Some(allowed) = schema["enum"].as_array() {
        if !allowed.contains(value) {
            return Err(format!("{at}: {value} not in {allowed:?}"));
        }
    }
    if !schema["const"].is_null() && schema["const"] != *value {
        return Err(format!("{at}: {value} is not {}", schema["const"]));
    }
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => Vec::new(),
    };
    if !types.is_empty() && !types.iter().any(|t| fits_type(t, value)) {
        return Err(format!("{at}: {value} is not {types:?}"));
    }
    if let (Some(minimum), Some(number)) = (schema["minimum"].as_f64(), value.as_f64()) {
        if number < minimum {
            return Err(format!("{at}: {number} below {minimum}"));
        }
    }
    if let Some(object) = value.as_object() {
        for required in schema["required"].as_array().into_iter().flatten() {
            let name = required.as_str().unwrap_or_default();
            if !object.contains_key(name) {
                return Err(format!("{at}: required {name} missing"));
            }
        }
        if let Some(properties) = schema["properties"].as_object() {
            for (name, property) in properties {
                if let Some(field) = object.get(name) {
                    check_at(root, property, field, &format!("{at}.{name}"))?;
                }
            }
        }
    }
    if let (Some(items), Some(array)) = (schema.get("items"), value.as_array()) {
        for (i, item) in array.iter().enumerate() {
            check_at(root, items, item, &format!("{at}[{i}]"))?;
        }
    }
    Ok(())
}

fn fits_type(kind: &str, value: &Value) -> bool {
    match kind {
        "object" => value.is_object(),
        "array" => value.is_array(),
        "string" => value.is_string(),
        "boolean" => value.is_boolean(),
        "null" => value.is_null(),
        "integer" => value.is_i64() || value.is_u64(),
        "number" => value.is_number(),
        _ => false,
    }
}
