//! The services a Foxglove client may call (the `services` capability; Foxglove's
//! Service Call panel, or the teleop console): `/fleet/stop`, a stop to every online
//! robot, as `POST /fleet/stop` sends it. Typed as ROS 2's `std_srvs/srv/Trigger`, whose
//! request is empty and whose response says `success` and a `message`, so the panel
//! shows it as it shows a ROS service; the response also carries the REST answer's
//! fields.

use super::protocol::{ServerMessage, Service, ServiceSchema};
use crate::api::fleet_stop::FleetStopped;

/// The fleet stop's service id.
pub const FLEET_STOP: u32 = 1;
pub const FLEET_STOP_NAME: &str = "/fleet/stop";
/// Service calls one client may have waiting for their answers.
pub const CALLS_WAITING: usize = 64;

const REQUEST_SCHEMA: &str = r#"{"type":"object","properties":{}}"#;
const RESPONSE_SCHEMA: &str = r#"{"type":"object","properties":{"success":{"type":"boolean"},"message":{"type":"string"},"robots":{"type":"integer"},"stopped":{"type":"array","items":{"type":"string"}},"failed":{"type":"object"}},"required":["success","message"]}"#;

/// The `advertiseServices` every client gets after the server's info.
pub fn advertised() -> ServerMessage<'static> {
    ServerMessage::AdvertiseServices {
        services: vec![Service {
            id: FLEET_STOP,
            name: FLEET_STOP_NAME,
            type_name: "std_srvs/srv/Trigger",
            request: ServiceSchema {
                encoding: "json",
                schema_name: "std_srvs/srv/Trigger_Request",
                schema_encoding: "jsonschema",
                schema: REQUEST_SCHEMA,
            },
            response: ServiceSchema {
                encoding: "json",
                schema_name: "std_srvs/srv/Trigger_Response",
                schema_encoding: "jsonschema",
                schema: RESPONSE_SCHEMA,
            },
        }],
    }
}

/// Why a call cannot be made, as its `serviceCallFailure` says; `None` when it can.
pub fn refusal(service_id: u32, encoding: &str, payload: &[u8]) -> Option<String> {
    if service_id != FLEET_STOP {
        return Some(format!(
            "no service {service_id}: this server has {FLEET_STOP_NAME} ({FLEET_STOP})"
        ));
    }
    if encoding != "json" {
        return Some(format!("{FLEET_STOP_NAME} takes json, not {encoding:?}"));
    }
    // Trigger's request is empty: nothing, or a JSON object (whatever it holds).
    let empty = payload.iter().all(u8::is_ascii_whitespace);
    match serde_json::from_slice::<serde_json::Value>(payload) {
        _ if empty => None,
        Ok(serde_json::Value::Object(_)) => None,
        Ok(_) => Some(format!(
            "{FLEET_STOP_NAME} takes a JSON object (or nothing)"
        )),
        Err(e) => Some(format!("{FLEET_STOP_NAME}: the request is not JSON ({e})")),
    }
}

/// The fleet stop's response: Trigger's fields, then the REST answer's.
pub fn fleet_stop_response(stopped: &FleetStopped) -> Vec<u8> {
    let message = if stopped.failed.is_empty() {
        format!(
            "stopped {} of {} online robots",
            stopped.stopped.len(),
            stopped.robots
        )
    } else {
        let failed: Vec<String> = stopped
            .failed
            .iter()
            .map(|(id, why)| format!("{id}: {}", why.message))
            .collect();
        format!(
            "stopped {} of {} online robots; not: {}",
            stopped.stopped.len(),
            stopped.robots,
            failed.join("; ")
        )
    };
    let mut response = serde_json::to_value(stopped).unwrap_or_default();
    response["success"] = stopped.failed.is_empty().into();
    response["message"] = message.into();
    serde_json::to_vec(&response).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_fleet_stop_in_json_with_an_empty_request_is_called() {
        assert_eq!(refusal(FLEET_STOP, "json", b""), None);
        assert_eq!(refusal(FLEET_STOP, "json", b" {} "), None);
        assert_eq!(refusal(FLEET_STOP, "json", br#"{"anything":1}"#), None);
        assert!(refusal(2, "json", b"{}").unwrap().contains("no service 2"));
        assert!(refusal(FLEET_STOP, "cdr", b"{}").unwrap().contains("json"));
        assert!(refusal(FLEET_STOP, "json", b"[1]")
            .unwrap()
            .contains("object"));
        assert!(refusal(FLEET_STOP, "json", b"{")
            .unwrap()
            .contains("not JSON"));
    }

    #[test]
    fn the_response_is_a_trigger_response_with_the_rest_answer() {
        let mut stopped = FleetStopped {
            robots: 2,
            stopped: vec!["r1".to_owned()],
            ..FleetStopped::default()
        };
        stopped.failed.insert(
            "r2".to_owned(),
            crate::api::fleet_stop::StopFailure {
                code: "no_ack".to_owned(),
                message: "no ack".to_owned(),
            },
        );
        let response: serde_json::Value =
            serde_json::from_slice(&fleet_stop_response(&stopped)).unwrap();
        assert_eq!(response["success"], false);
        assert_eq!(
            response["message"],
            "stopped 1 of 2 online robots; not: r2: no ack"
        );
        assert_eq!(response["stopped"], serde_json::json!(["r1"]));
        assert_eq!(response["failed"]["r2"]["code"], "no_ack");
    }
}
