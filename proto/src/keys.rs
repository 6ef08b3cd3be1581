//! Zenoh key expressions of the outside contract (docs/interfaces.md §3). `ns` is the namespace,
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

/// `NS/robots/{id}/cmd/{sid}`: a command from station `sid` to robot `id`. The station
/// is named in the key, where the router's access control can vouch for it.
pub fn robot_command(ns: &str, robot_id: &str, station_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/cmd/{station_id}")
}

/// `NS/robots/{id}/cmd/*`: the agent's command queryable, for every station.
pub fn robot_commands(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/cmd/*")
}

/// The station id in `NS/robots/{id}/cmd/{sid}`, if it is a valid id: who commands, as
/// the key (not the payload) says.
pub fn station_id_in_command<'k>(ns: &str, robot_id: &str, key: &'k str) -> Option<&'k str> {
    let id = key
        .strip_prefix(ns)?
        .strip_prefix("/robots/")?
        .strip_prefix(robot_id)?
        .strip_prefix("/cmd/")?;
    is_valid_id(id).then_some(id)
}

/// `NS/robots/{id}/info`: the agent's queryable answering a `RobotInfo`.
pub fn robot_info(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}/info")
}

/// `NS/robots/{id}`: the agent's liveliness token.
pub fn robot_presence(ns: &str, robot_id: &str) -> String {
    format!("{ns}/robots/{robot_id}")
}

/// `NS/robots/*`: every robot's liveliness token.
pub fn all_robots_presence(ns: &str) -> String {
    format!("{ns}/robots/*")
}

/// `NS/robots/*/state`: every robot's state.
pub fn all_robots_state(ns: &str) -> String {
    format!("{ns}/robots/*/state")
}

/// `NS/robots/*/events`: every robot's events.
pub fn all_robots_events(ns: &str) -> String {
    format!("{ns}/robots/*/events")
}

/// `NS/replay`: the namespace `replay` republishes a mission under.
pub fn replay_namespace(ns: &str) -> String {
    format!("{ns}/replay")
}

/// What a station calls a robot it replays from a mission: `replay.{robot}` (interfaces
/// §4); no robot's id may begin so ([`robot_id_refusal`]).
pub const REPLAY_PREFIX: &str = "replay.";

/// The station's id for replayed robot `robot_id`.
pub fn replayed_robot_id(robot_id: &str) -> String {
    format!("{REPLAY_PREFIX}{robot_id}")
}

/// `NS/stations/{sid}/heartbeat`: a ground station's 10 Hz heartbeat.
pub fn station_heartbeat(ns: &str, station_id: &str) -> String {
    format!("{ns}/stations/{station_id}/heartbeat")
}

/// Longest robot or station id (bytes): ids are table keys everywhere, so an outsider
/// must not be able to grow them.
pub const MAX_ID_LEN: usize = 64;

/// What an id may be, in words for error messages.
pub const ID_RULE: &str = "1 to 64 ASCII letters, digits, '-', '_' or '.'";

/// What an id in a station's view may be ([`is_valid_view_id`]), in words.
pub const VIEW_ID_RULE: &str =
    "1 to 64 ASCII letters, digits, '-', '_' or '.', after `replay.` for a replayed robot";

/// Whether `id` can be one chunk of a key expression: 1 to [`MAX_ID_LEN`] of ASCII
/// letters, digits, `-`, `_` and `.`, so none of the characters Zenoh gives a meaning
/// (`/`, `*`, `$`, `?`, `#`), no whitespace and nothing a terminal interprets.
pub fn is_valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= MAX_ID_LEN
        && id
            .bytes()
            .all(|c| c.is_ascii_alphanumeric() || c == b'-' || c == b'_' || c == b'.')
}

/// Why `id` may not be a robot's, if it may not: not a valid id, or one beginning
/// with [`REPLAY_PREFIX`], a station's name for a replayed robot (which Foxglove's
/// drives pass over). Asked wherever a robot id is given: the agent's `--id`,
/// `--fleet-prefix` and fleet files, and the fleet ACL.
pub fn robot_id_refusal(id: &str) -> Option<String> {
    if !is_valid_id(id) {
        return Some(format!("must be {ID_RULE}"));
    }
    id.starts_with(REPLAY_PREFIX).then(|| {
        format!("must not begin with {REPLAY_PREFIX:?}: a station names the robots it replays so")
    })
}

/// Whether `id` names a robot of a station's view: a robot id, or a replayed robot's
/// (`replay.` and a robot id, which may be longer than [`MAX_ID_LEN`] by the prefix).
pub fn is_valid_view_id(id: &str) -> bool {
    is_valid_id(id) || id.strip_prefix(REPLAY_PREFIX).is_some_and(is_valid_id)
}

/// The robot id in `NS/robots/{id}[/...]`, if it is a valid id.
pub fn robot_id_in<'k>(ns: &str, key: &'k str) -> Option<&'k str> {
    let rest = key.strip_prefix(ns)?.strip_prefix("/robots/")?;
    rest.split('/').next().filter(|id| is_valid_id(id))
}

/// The station id in `NS/stations/{sid}/heartbeat`, if it is a valid id. The key, not
/// the payload, says who beats: the router's access control vouches for the key only.
pub fn station_id_in_heartbeat<'k>(ns: &str, key: &'k str) -> Option<&'k str> {
    let id = key
        .strip_prefix(ns)?
        .strip_prefix("/stations/")?
        .strip_suffix("/heartbeat")?;
    is_valid_id(id).then_some(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_contract() {
        assert_eq!(robot_state("vibrobot", "r1"), "vibrobot/robots/r1/state");
        assert_eq!(robot_events("ns", "r1"), "ns/robots/r1/events");
        assert_eq!(robot_command("ns", "r1", "gs"), "ns/robots/r1/cmd/gs");
        assert_eq!(robot_commands("ns", "r1"), "ns/robots/r1/cmd/*");
        assert_eq!(robot_info("ns", "r1"), "ns/robots/r1/info");
        assert_eq!(
            station_id_in_command("ns", "r1", "ns/robots/r1/cmd/gs-a"),
            Some("gs-a")
        );
        for not_one in [
            "ns/robots/r1/cmd/*",
            "ns/robots/r1/cmd/a/b",
            "ns/robots/r2/cmd/gs",
            "ns/robots/r1/cmd",
            "xx/robots/r1/cmd/gs",
        ] {
            assert_eq!(
                station_id_in_command("ns", "r1", not_one),
                None,
                "{not_one}"
            );
        }
        assert_eq!(robot_presence("ns", "r1"), "ns/robots/r1");
        assert_eq!(all_robots_presence("ns"), "ns/robots/*");
        assert_eq!(all_robots_state("ns"), "ns/robots/*/state");
        assert_eq!(all_robots_events("ns"), "ns/robots/*/events");
        assert_eq!(replay_namespace("ns"), "ns/replay");
        assert_eq!(replayed_robot_id("r1"), "replay.r1");
        assert_eq!(station_heartbeat("ns", "gs"), "ns/stations/gs/heartbeat");
    }

    #[test]
    fn ids_with_key_expression_syntax_are_rejected() {
        assert!(is_valid_id("robot-1"));
        assert!(is_valid_id("r_2.a"));
        for bad in [
            "",
            "a/b",
            "a*",
            "*",
            "**",
            "$x",
            "a b",
            "a?b",
            "a#",
            "a\nb",
            "\u{1b}[31m",
        ] {
            assert!(!is_valid_id(bad), "{bad:?} accepted");
        }
        assert!(is_valid_id(&"x".repeat(MAX_ID_LEN)));
        assert!(!is_valid_id(&"x".repeat(MAX_ID_LEN + 1)));
        // A replayed robot of the longest id is in a station's view as such.
        let longest = "x".repeat(MAX_ID_LEN);
        assert!(is_valid_view_id(&replayed_robot_id(&longest)));
        assert!(is_valid_view_id(&longest));
        assert!(!is_valid_view_id(&replayed_robot_id(&format!(
            "{longest}x"
        ))));
        assert!(!is_valid_view_id(&format!("other.{longest}")));
        // A robot may not take a replayed robot's name.
        assert_eq!(robot_id_refusal("r1"), None);
        assert_eq!(robot_id_refusal("replayer"), None);
        assert!(robot_id_refusal("replay.r1").unwrap().contains("replay."));
        assert!(robot_id_refusal("a/b").unwrap().contains("ASCII"));
    }

    #[test]
    fn ids_are_read_from_keys_and_checked() {
        assert_eq!(
            robot_id_in("vibrobot", "vibrobot/robots/r1/state"),
            Some("r1")
        );
        assert_eq!(robot_id_in("a/b", "a/b/robots/x"), Some("x"));
        assert_eq!(robot_id_in("vibrobot", "other/robots/r1/state"), None);
        assert_eq!(robot_id_in("vibrobot", "vibrobot/robots/"), None);
        let long = format!("vibrobot/robots/{}/state", "x".repeat(MAX_ID_LEN + 1));
        assert_eq!(robot_id_in("vibrobot", &long), None);
        assert_eq!(
            station_id_in_heartbeat("ns", "ns/stations/gs-b/heartbeat"),
            Some("gs-b")
        );
        assert_eq!(
            station_id_in_heartbeat("ns", "ns/stations/a/b/heartbeat"),
            None
        );
        assert_eq!(station_id_in_heartbeat("ns", "ns/stations/gs/other"), None);
        assert_eq!(
            station_id_in_heartbeat("ns", "xx/stations/gs/heartbeat"),
            None
        );
    }
}
