//! What the console shows of each robot's agent: asked of the station as Foxglove
//! parameters (`/robots/{id}.agent_version` …, which are what the robot said about
//! itself), once a robot appears, and again each second until the station knows it (it
//! asks a robot when it comes online, so the answer may trail the robot by a moment).

use std::collections::{BTreeMap, BTreeSet};

/// The request id of the console's questions.
pub const ASKED: &str = "about";
/// Robots asked about in one message.
const ASKED_AT_ONCE: usize = 32;
/// The parameters of a robot the line is made of.
const SHOWN: [&str; 3] = ["agent_version", "backend", "robot.oscillating_mass_kg"];

/// Which robots are still to be described.
#[derive(Debug, Default)]
pub struct Wanted {
    robots: BTreeSet<String>,
}

impl Wanted {
    /// A robot that appeared: to be asked about.
    pub fn appeared(&mut self, robot: &str) {
        if self.robots.len() < super::console::MAX_ROBOTS {
            self.robots.insert(robot.to_owned());
        }
    }

    /// A robot that left: when it comes back it may run another agent.
    pub fn left(&mut self, robot: &str) {
        self.robots.remove(robot);
    }

    /// The `getParameters` for robots not yet described, if any.
    pub fn question(&self) -> Option<String> {
        let names: Vec<String> = self
            .robots
            .iter()
            .take(ASKED_AT_ONCE)
            .flat_map(|robot| SHOWN.map(|p| format!("/robots/{robot}.{p}")))
            .collect();
        (!names.is_empty()).then(|| {
            serde_json::json!({"op": "getParameters", "parameterNames": names, "id": ASKED})
                .to_string()
        })
    }

    /// The lines that `parameterValues` answers make, per robot; those robots are
    /// described and not asked about again.
    pub fn answered(&mut self, parameters: &[serde_json::Value]) -> Vec<(String, String)> {
        let mut by_robot: BTreeMap<&str, BTreeMap<&str, &serde_json::Value>> = BTreeMap::new();
        for parameter in parameters {
            let Some(name) = parameter["name"].as_str() else {
                continue;
            };
            let Some((robot, leaf)) = name
                .strip_prefix("/robots/")
                .and_then(|rest| rest.split_once('.'))
            else {
                continue;
            };
            if self.robots.contains(robot) {
                by_robot
                    .entry(robot)
                    .or_default()
                    .insert(leaf, &parameter["value"]);
            }
        }
        let lines: Vec<(String, String)> = by_robot
            .into_iter()
            .filter_map(|(robot, values)| Some((robot.to_owned(), line(&values)?)))
            .collect();
        for (robot, _) in &lines {
            self.robots.remove(robot);
        }
        lines
    }
}

/// `0.1.0 (sim), M 1 kg` (what fits the panel's 26 columns), or `None` without a
/// version.
fn line(values: &BTreeMap<&str, &serde_json::Value>) -> Option<String> {
    // Text from the network: printable and short on a terminal.
    let printable = |v: &serde_json::Value| -> Option<String> {
        let text: String = v
            .as_str()?
            .chars()
            .filter(|c| !c.is_control())
            .take(12)
            .collect();
        Some(text)
    };
    let version = printable(values.get("agent_version")?)?;
    let backend = values
        .get("backend")
        .and_then(|v| printable(v))
        .unwrap_or_default();
    let mut line = format!("{version} ({backend})");
    if let Some(mass) = values
        .get("robot.oscillating_mass_kg")
        .and_then(|v| v.as_f64())
    {
        line.push_str(&format!(", M {mass} kg"));
    }
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn robots_are_asked_about_until_answered_and_again_after_they_left() {
        let mut wanted = Wanted::default();
        assert_eq!(wanted.question(), None);
        wanted.appeared("r1");
        wanted.appeared("r2");
        let question: serde_json::Value =
            serde_json::from_str(&wanted.question().unwrap()).unwrap();
        assert_eq!(question["id"], ASKED);
        assert_eq!(question["parameterNames"].as_array().unwrap().len(), 6);
        assert_eq!(question["parameterNames"][0], "/robots/r1.agent_version");
        // The station knows r1 only so far: r2 is asked again.
        let lines = wanted.answered(&[
            json!({"name": "/robots/r1.agent_version", "value": "0.1.0"}),
            json!({"name": "/robots/r1.backend", "value": "serial"}),
            json!({"name": "/robots/r1.robot.oscillating_mass_kg", "value": 1.6, "type": "float64"}),
        ]);
        assert_eq!(
            lines,
            [("r1".to_owned(), "0.1.0 (serial), M 1.6 kg".to_owned())]
        );
        let again: serde_json::Value = serde_json::from_str(&wanted.question().unwrap()).unwrap();
        assert_eq!(again["parameterNames"].as_array().unwrap().len(), 3);
        assert_eq!(again["parameterNames"][0], "/robots/r2.agent_version");
        wanted.left("r2");
        assert_eq!(wanted.question(), None);
    }

    #[test]
    fn a_version_with_terminal_escapes_is_shown_without_them() {
        let mut wanted = Wanted::default();
        wanted.appeared("r1");
        let lines = wanted
            .answered(&[json!({"name": "/robots/r1.agent_version", "value": "0.1\u{1b}[2J.0"})]);
        assert_eq!(lines[0].1, "0.1[2J.0 ()");
        // Nor is one not asked about taken.
        wanted.appeared("r2");
        assert!(wanted
            .answered(&[json!({"name": "/robots/r9.agent_version", "value": "x"})])
            .is_empty());
    }
}
