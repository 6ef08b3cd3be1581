//! Driving from Foxglove: what a client may publish, read as commands, and the cmd_vel
//! deadman (twist_mux's convention: a Twist stream that stops for 0.5 s stops the robot).

use proto::{CommandKind, Direction};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// A cmd_vel stream silent this long stops its robot.
pub const CMD_VEL_TIMEOUT: Duration = Duration::from_millis(500);

/// What a client channel publishes to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// `/robots/{id}/command`: `{"direction","speed"}`, as REST takes it.
    Command(String),
    /// `/robots/{id}/cmd_vel`: `geometry_msgs/Twist` in JSON.
    CmdVel(String),
}

impl Target {
    /// The target of a topic a client advertises, if it is one this server takes.
    pub fn of_topic(topic: &str) -> Option<Target> {
        let rest = topic.strip_prefix("/robots/")?;
        let (robot, leaf) = rest.split_once('/')?;
        // No robot has a replayed robot's name: there is nothing to drive there.
        if proto::keys::robot_id_refusal(robot).is_some() {
            return None;
        }
        match leaf {
            "command" => Some(Target::Command(robot.to_owned())),
            "cmd_vel" => Some(Target::CmdVel(robot.to_owned())),
            _ => None,
        }
    }

    pub fn robot(&self) -> &str {
        match self {
            Target::Command(robot) | Target::CmdVel(robot) => robot,
        }
    }
}

/// A Twist that cannot drive a robot.
#[derive(Debug, thiserror::Error)]
pub enum TwistError {
    #[error("a cmd_vel message must be a geometry_msgs/Twist in JSON: {0}")]
    NotTwist(String),
    #[error("linear.x must be a finite number, got {0}")]
    NotFinite(f64),
}

/// `linear.x`'s sign is the direction, `|linear.x|` clamped to 1 the speed; 0 stops.
pub fn twist_command(payload: &[u8]) -> Result<CommandKind, TwistError> {
    use crate::api::strict_json::{from_slice, StrictJsonError};
    let value = from_slice(payload).map_err(|e| match e {
        // The variant's message says "a Twist in JSON" already.
        StrictJsonError::NotJson(e) => TwistError::NotTwist(e.to_string()),
        twice @ StrictJsonError::KeyGivenTwice(_) => TwistError::NotTwist(twice.to_string()),
    })?;
    let x = value
        .get("linear")
        .and_then(|linear| linear.get("x"))
        .ok_or_else(|| TwistError::NotTwist("no linear.x".to_owned()))?;
    // JSON cannot hold NaN or infinities, but a number too large for f64 parses as one.
    let x = x
        .as_f64()
        .ok_or_else(|| TwistError::NotTwist(format!("linear.x is {x}, not a number")))?;
    if !x.is_finite() {
        return Err(TwistError::NotFinite(x));
    }
    if x == 0.0 {
        return Ok(CommandKind::Stop);
    }
    let direction = if x > 0.0 {
        Direction::Forward
    } else {
        Direction::Reverse
    };
    Ok(CommandKind::Drive {
        direction,
        speed: x.abs().min(1.0),
    })
}

/// The cmd_vel streams of one client: per robot, when the last Twist came and what was
/// last sent.
#[derive(Debug, Default)]
pub struct CmdVelStreams {
    robots: HashMap<String, Stream>,
}

#[derive(Debug, Clone, Copy)]
struct Stream {
    last_twist: Instant,
    last_sent: CommandKind,
}

impl CmdVelStreams {
    /// A Twist arrived for `robot`: the command to send, or `None` when the robot already
    /// does it (a Teleop panel repeats its Twist many times a second).
    pub fn on_twist(
        &mut self,
        robot: &str,
        kind: CommandKind,
        now: Instant,
    ) -> Option<CommandKind> {
        match self.robots.get_mut(robot) {
            Some(stream) => {
                stream.last_twist = now;
                if stream.last_sent == kind {
                    return None;
                }
                stream.last_sent = kind;
            }
            None => {
                self.robots.insert(
                    robot.to_owned(),
                    Stream {
                        last_twist: now,
                        last_sent: kind,
                    },
                );
            }
        }
        Some(kind)
    }

    /// A sent command failed: the next Twist sends again.
    pub fn forget(&mut self, robot: &str) {
        self.robots.remove(robot);
    }

    /// Robots whose stream went silent while driving: each is owed one stop.
    pub fn expired(&mut self, now: Instant) -> Vec<String> {
        let silent: Vec<String> = self
            .robots
            .iter()
            .filter(|(_, s)| now.duration_since(s.last_twist) >= CMD_VEL_TIMEOUT)
            .map(|(robot, _)| robot.clone())
            .collect();
        silent
            .into_iter()
            .filter(|robot| self.release(robot))
            .collect()
    }

    /// The stream for `robot` ends (unadvertised, or the client left): whether it was
    /// driving, so that a stop is owed.
    pub fn release(&mut self, robot: &str) -> bool {
        self.robots
            .remove(robot)
            .is_some_and(|s| s.last_sent != CommandKind::Stop)
    }

    /// Every robot a stream is driving, released (the client is leaving).
    pub fn release_all(&mut self) -> Vec<String> {
        let robots: Vec<String> = self.robots.keys().cloned().collect();
        robots.into_iter().filter(|r| self.release(r)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn twist(x: &str) -> Result<CommandKind, TwistError> {
        twist_command(
            format!(r#"{{"linear":{{"x":{x},"y":0,"z":0}},"angular":{{"x":0,"y":0,"z":0.3}}}}"#)
                .as_bytes(),
        )
    }

    #[test]
    fn the_sign_is_the_direction_and_the_size_the_speed_clamped_to_one() {
        let drive = |direction, speed| CommandKind::Drive { direction, speed };
        assert_eq!(twist("0.5").unwrap(), drive(Direction::Forward, 0.5));
        assert_eq!(twist("-0.25").unwrap(), drive(Direction::Reverse, 0.25));
        assert_eq!(twist("3").unwrap(), drive(Direction::Forward, 1.0));
        assert_eq!(twist("0").unwrap(), CommandKind::Stop);
        assert_eq!(twist("-0.0").unwrap(), CommandKind::Stop);
        assert!(twist("1e400").is_err());
        assert!(twist("\"fast\"").is_err());
        assert!(twist_command(b"{}").is_err());
        assert!(twist_command(b"not json").is_err());
    }

    /// The panel's stop (x = 0) beside a drive in one message: which counts was the
    /// parser's guess (the last).
    #[test]
    fn a_twist_naming_a_key_twice_is_refused() {
        let twice = br#"{"linear":{"x":0,"x":0.8,"y":0,"z":0},"angular":{"x":0,"y":0,"z":0}}"#;
        let refused = twist_command(twice).unwrap_err().to_string();
        assert!(refused.contains("key \"x\" is given twice"), "{refused}");
    }

    #[test]
    fn topics_name_a_valid_live_robot_and_a_known_leaf() {
        assert_eq!(
            Target::of_topic("/robots/r1/cmd_vel"),
            Some(Target::CmdVel("r1".into()))
        );
        assert_eq!(
            Target::of_topic("/robots/r1/command"),
            Some(Target::Command("r1".into()))
        );
        for bad in [
            "/robots/r1/state",
            "/robots/*/command",
            "/robots/replay.r1/command",
            "/cmd_vel",
            "/robots//command",
        ] {
            assert_eq!(Target::of_topic(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_repeated_twist_sends_once_and_a_silent_stream_owes_one_stop() {
        let mut streams = CmdVelStreams::default();
        let t0 = Instant::now();
        let go = CommandKind::Drive {
            direction: Direction::Forward,
            speed: 0.5,
        };
        assert_eq!(streams.on_twist("r1", go, t0), Some(go));
        assert_eq!(
            streams.on_twist("r1", go, t0 + Duration::from_millis(100)),
            None
        );
        assert!(streams.expired(t0 + Duration::from_millis(550)).is_empty());
        assert_eq!(streams.expired(t0 + Duration::from_millis(600)), ["r1"]);
        assert!(streams.expired(t0 + Duration::from_millis(700)).is_empty());
        // A stream that ended on a stop owes nothing.
        assert_eq!(
            streams.on_twist("r2", CommandKind::Stop, t0),
            Some(CommandKind::Stop)
        );
        assert!(streams.expired(t0 + Duration::from_secs(1)).is_empty());
        assert_eq!(streams.on_twist("r3", go, t0), Some(go));
        assert_eq!(streams.release_all(), ["r3"]);
    }
}
