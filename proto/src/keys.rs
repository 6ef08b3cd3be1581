//! Zenoh key expressions of the outside contract (section 3). `ns` is the namespace,
//! `vibrobot` unless the user chose another.

use alloc::format;
use alloc::string::String;

/// Namespace used when the user gives none.
pub const DEFAULT_NAMESPACE: &str = "vibrobot";

/// `NS/robots/{id}/state`: the agent's periodic `State`.
pub fn robot_state(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/state")
}

/// `NS/robots/{id}/events`: the agent's `Event`s, published on change.
pub fn robot_events(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/events")
}

/// `NS/robots/{id}/cmd`: the agent's command queryable.
pub fn robot_command(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/cmd")
}

/// `NS/robots/{id}`: the agent's liveliness token.
pub fn robot_presence(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}")
}

/// `NS/robots/*`: every robot's liveliness token.
pub fn all_robots_presence(ns: &str) -> String {
    format!("{ns}/robots/*")
}

/// `NS/stations/{sid}/heartbeat`: a ground station's 10 Hz heartbeat.
pub fn station_heartbeat(ns: &str, station_id: &str) -> String {
    format!("{ns}/stations/{station_id}/heartbeat")
}

/// Whether `id` can be one chunk of a key expression: non-empty, and none of the
/// characters Zenoh gives a meaning (`/`, `*`, `$`, `?`, `#`) nor whitespace.
pub fn is_valid_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_contract() {
        assert_eq!(robot_state("vibrobot", "r1"), "vibrobot/robots/r1/state");
        assert_eq!(robot_events("ns", "r1"), "ns/robots/r1/events");
        assert_eq!(robot_command("ns", "r1"), "ns/robots/r1/cmd");
        assert_eq!(robot_presence("ns", "r1"), "ns/robots/r1");
        assert_eq!(all_robots_presence("ns"), "ns/robots/*");
        assert_eq!(station_heartbeat("ns", "gs"), "ns/stations/gs/heartbeat");
    }

    #[test]
    fn ids_with_key_expression_syntax_are_rejected() {
        assert!(is_valid_id("robot-1"));
        assert!(is_valid_id("r_2.a"));
        for bad in ["", "a/b", "a*", "$x", "a b", "a?b", "a#"] {
            assert!(!is_valid_id(bad), "{bad:?} accepted");
        }
    }
}
