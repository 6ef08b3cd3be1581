//! The Foxglove WebSocket protocol's messages (foxglove/ws-protocol `docs/spec.md`):
//! the JSON ones as serde types, the binary ones as byte layouts (little-endian).

use serde::{Deserialize, Serialize};

/// The subprotocols answered, newest first: Foxglove's SDK name, and the legacy one
/// that older Foxglove releases and Lichtblick offer.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// Binary opcode of Message Data (server) and Client Message Data (client).
pub const MESSAGE_DATA: u8 = 0x01;
/// Binary opcodes of a Service Call Request (client) and its Response (server).
pub const SERVICE_CALL_REQUEST: u8 = 0x02;
pub const SERVICE_CALL_RESPONSE: u8 = 0x03;

/// Status levels.
pub const INFO: u8 = 0;
pub const WARNING: u8 = 1;
pub const ERROR: u8 = 2;

/// What the server sends as text.
#[derive(Debug, Serialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ServerMessage<'a> {
    #[serde(rename_all = "camelCase")]
    ServerInfo {
        name: &'a str,
        capabilities: &'a [&'a str],
        supported_encodings: &'a [&'a str],
        metadata: serde_json::Value,
        session_id: &'a str,
    },
    Status {
        level: u8,
        message: String,
    },
    Advertise {
        channels: Vec<Channel<'a>>,
    },
    #[serde(rename_all = "camelCase")]
    Unadvertise {
        channel_ids: Vec<u32>,
    },
    AdvertiseServices {
        services: Vec<Service<'a>>,
    },
    #[serde(rename_all = "camelCase")]
    ServiceCallFailure {
        service_id: u32,
        call_id: u32,
        message: String,
    },
    ParameterValues {
        parameters: Vec<super::parameters::Parameter>,
        /// The request's id, when it gave one.
        #[serde(skip_serializing_if = "Option::is_none")]
        id: Option<String>,
    },
}

impl ServerMessage<'_> {
    pub fn to_text(&self) -> String {
        // Serialising these types cannot fail (no maps with non-string keys, no floats
        // that JSON cannot hold); an empty string would only be ignored by the client.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// A channel the server advertises.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct Channel<'a> {
    pub id: u32,
    pub topic: String,
    pub encoding: &'a str,
    pub schema_name: &'a str,
    pub schema: &'a str,
    pub schema_encoding: &'a str,
}

/// A service the server advertises.
#[derive(Debug, Clone, Serialize)]
pub struct Service<'a> {
    pub id: u32,
    pub name: &'a str,
    #[serde(rename = "type")]
    pub type_name: &'a str,
    pub request: ServiceSchema<'a>,
    pub response: ServiceSchema<'a>,
}

/// How a service's request or response is encoded.
#[derive(Debug, Clone, Serialize)]
#[serde(rename_all = "camelCase")]
pub struct ServiceSchema<'a> {
    pub encoding: &'a str,
    pub schema_name: &'a str,
    pub schema_encoding: &'a str,
    pub schema: &'a str,
}

/// What a client sends as text (the operations this server supports).
#[derive(Debug, Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
pub enum ClientMessage {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
    Advertise {
        channels: Vec<ClientChannel>,
    },
    #[serde(rename_all = "camelCase")]
    Unadvertise {
        channel_ids: Vec<u32>,
    },
    #[serde(rename_all = "camelCase")]
    GetParameters {
        parameter_names: Vec<String>,
        #[serde(default)]
        id: Option<String>,
    },
    SetParameters {
        parameters: Vec<ParameterToSet>,
        #[serde(default)]
        id: Option<String>,
    },
}

/// A parameter a client would set: only its name is read (they are read-only here).
#[derive(Debug, Clone, Deserialize)]
pub struct ParameterToSet {
    pub name: String,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Subscription {
    pub id: u32,
    pub channel_id: u32,
}

/// A channel a client advertises to publish on.
#[derive(Debug, Clone, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct ClientChannel {
    pub id: u32,
    pub topic: String,
    pub encoding: String,
    #[serde(default)]
    pub schema_name: String,
}

/// Message Data: opcode, subscription id, timestamp (ns), payload.
pub fn message_data(subscription_id: u32, time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + payload.len());
    frame.push(MESSAGE_DATA);
    frame.extend_from_slice(&subscription_id.to_le_bytes());
    frame.extend_from_slice(&time_ns.to_le_bytes());
    frame.extend_from_slice(payload);
    frame
}

/// A Client Message Data frame's channel id and payload; `None` for any other binary
/// message or one too short to be one.
pub fn client_message_data(frame: &[u8]) -> Option<(u32, &[u8])> {
    let (&opcode, rest) = frame.split_first()?;
    if opcode != MESSAGE_DATA || rest.len() < 4 {
        return None;
    }
    let (id, payload) = rest.split_at(4);
    Some((u32::from_le_bytes(id.try_into().ok()?), payload))
}

/// A Service Call Request, as the client sent it.
#[derive(Debug, PartialEq, Eq)]
pub struct ServiceCall<'a> {
    pub service_id: u32,
    pub call_id: u32,
    pub encoding: &'a str,
    pub payload: &'a [u8],
}

/// A Service Call Request frame (opcode, service id, call id, encoding length, encoding,
/// payload); `None` for any other binary message or one that does not hold together.
pub fn service_call_request(frame: &[u8]) -> Option<ServiceCall<'_>> {
    parse_service_call(SERVICE_CALL_REQUEST, frame)
}

/// A Service Call Response frame, laid out as the request (what a client reads).
pub fn service_call_response_of(frame: &[u8]) -> Option<ServiceCall<'_>> {
    parse_service_call(SERVICE_CALL_RESPONSE, frame)
}

fn parse_service_call(expected: u8, frame: &[u8]) -> Option<ServiceCall<'_>> {
    let (&opcode, rest) = frame.split_first()?;
    if opcode != expected {
        return None;
    }
    let word = |bytes: &[u8], at: usize| -> Option<u32> {
        Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?))
    };
    let service_id = word(rest, 0)?;
    let call_id = word(rest, 4)?;
    let length = usize::try_from(word(rest, 8)?).ok()?;
    let encoding = rest.get(12..12usize.checked_add(length)?)?;
    Some(ServiceCall {
        service_id,
        call_id,
        encoding: std::str::from_utf8(encoding).ok()?,
        payload: &rest[12 + length..],
    })
}

/// A Service Call Response frame (what the server sends).
pub fn service_call_response(call: &ServiceCall<'_>) -> Vec<u8> {
    service_call_frame(SERVICE_CALL_RESPONSE, call)
}

/// A Service Call Request frame (what a client sends).
pub fn service_call_request_frame(call: &ServiceCall<'_>) -> Vec<u8> {
    service_call_frame(SERVICE_CALL_REQUEST, call)
}

fn service_call_frame(opcode: u8, call: &ServiceCall<'_>) -> Vec<u8> {
    let mut frame = Vec::with_capacity(13 + call.encoding.len() + call.payload.len());
    frame.push(opcode);
    frame.extend_from_slice(&call.service_id.to_le_bytes());
    frame.extend_from_slice(&call.call_id.to_le_bytes());
    let length = u32::try_from(call.encoding.len()).unwrap_or(u32::MAX);
    frame.extend_from_slice(&length.to_le_bytes());
    frame.extend_from_slice(call.encoding.as_bytes());
    frame.extend_from_slice(call.payload);
    frame
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_is_opcode_subscription_time_payload_little_endian() {
        let frame = message_data(0x0102_0304, 0x1122_3344_5566_7788, b"{}");
        assert_eq!(
            frame,
            [
                1, 0x04, 0x03, 0x02, 0x01, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11, b'{',
                b'}'
            ]
        );
    }

    #[test]
    fn client_message_data_is_read_or_refused() {
        assert_eq!(
            client_message_data(&[1, 7, 0, 0, 0, b'x']),
            Some((7, &b"x"[..]))
        );
        assert_eq!(client_message_data(&[1, 7, 0, 0, 0]), Some((7, &b""[..])));
        assert_eq!(client_message_data(&[1, 7, 0]), None);
        assert_eq!(client_message_data(&[2, 7, 0, 0, 0]), None);
        assert_eq!(client_message_data(&[]), None);
    }

    #[test]
    fn service_calls_are_read_and_answered_in_the_specs_layout() {
        let mut request = vec![2, 1, 0, 0, 0, 9, 0, 0, 0, 4, 0, 0, 0];
        request.extend_from_slice(b"json{}");
        assert_eq!(
            service_call_request(&request),
            Some(ServiceCall {
                service_id: 1,
                call_id: 9,
                encoding: "json",
                payload: b"{}",
            })
        );
        // Short, an encoding longer than the frame, not UTF-8, another opcode.
        assert_eq!(service_call_request(&request[..10]), None);
        assert_eq!(
            service_call_request(&[2, 1, 0, 0, 0, 9, 0, 0, 0, 255, 255, 255, 255]),
            None
        );
        assert_eq!(
            service_call_request(&[2, 1, 0, 0, 0, 9, 0, 0, 0, 1, 0, 0, 0, 0xff]),
            None
        );
        let mut other = request.clone();
        other[0] = 1;
        assert_eq!(service_call_request(&other), None);
        let call = service_call_request(&request).unwrap();
        assert_eq!(service_call_request_frame(&call), request);
        let mut response = request.clone();
        response[0] = 3;
        assert_eq!(service_call_response(&call), response);
        assert_eq!(service_call_response_of(&response), Some(call));
        assert_eq!(service_call_response_of(&request), None);
    }

    #[test]
    fn server_messages_use_the_specs_names() {
        let text = ServerMessage::Unadvertise {
            channel_ids: vec![3],
        }
        .to_text();
        assert_eq!(text, r#"{"op":"unadvertise","channelIds":[3]}"#);
        let parsed: ClientMessage =
            serde_json::from_str(r#"{"op":"unsubscribe","subscriptionIds":[1,2]}"#).unwrap();
        assert!(
            matches!(parsed, ClientMessage::Unsubscribe { subscription_ids } if subscription_ids == [1, 2])
        );
    }
}
