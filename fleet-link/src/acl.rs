//! The fleet's access-control policy, as a Zenoh router enforces it: stations may command
//! robots, viewers may only watch, and each robot may only publish its own state and
//! events, answer its own command queries and hold its own presence token.
//!
//! Zenoh checks rules per link at the router, from the router's side: `ingress` is what a
//! process sends into the router, `egress` what the router passes on to it. Identities are
//! Zenoh user names (`--zenoh-user`) or, with mutual TLS, certificate common names.

use serde::Deserialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How the router recognises who is on the other end of a link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IdentifyBy {
    /// The user name of Zenoh's user/password login.
    #[default]
    Username,
    /// The common name of the certificate shown on a mutual-TLS link.
    CertCommonName,
}

/// A fleet ACL file that cannot be used, said in one line naming the file.
#[derive(Debug, thiserror::Error)]
pub enum AclError {
    #[error("cannot read {}: {reason}", path.display())]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{}: line {line}: {message}", path.display())]
    Syntax {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{}: {problem}", path.display())]
    Policy { path: PathBuf, problem: PolicyError },
}

/// A policy that would not mean what it says.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct PolicyError(String);

/// `fleet-acl.toml`: who may do what on the fleet's Zenoh network.
///
/// ```toml
/// namespace = "vibrobot"
/// identify_by = "username"            # or "cert_common_name"
/// stations = ["station"]              # may command every robot
/// viewers = ["dashboard"]             # may watch, never command
/// [robots]                            # robot id = identity
/// r1 = "robot-r1"
/// [station_ids]                       # optional: the --station-id(s) each station
/// station = ["gs-ops"]                # identity may beat as
/// ```
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FleetAcl {
    pub namespace: Option<String>,
    pub identify_by: IdentifyBy,
    pub stations: Vec<String>,
    pub viewers: Vec<String>,
    pub robots: BTreeMap<String, String>,
    /// Station identity → the station ids it may publish heartbeats as. A station
    /// identity not named here may beat as any id.
    pub station_ids: BTreeMap<String, Vec<String>>,
}

/// Every message kind Zenoh's access control knows.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

impl FleetAcl {
    /// Reads and checks a fleet ACL file.
    pub fn load(path: &Path) -> Result<FleetAcl, AclError> {
        let text = std::fs::read_to_string(path).map_err(|reason| AclError::Read {
            path: path.to_owned(),
            reason,
        })?;
        let acl: FleetAcl = toml::from_str(&text).map_err(|e| AclError::Syntax {
            path: path.to_owned(),
            line: e
                .span()
                .map_or(0, |span| text[..span.start].matches('\n').count() + 1),
            message: e.message().replace('\n', " "),
        })?;
        acl.check().map_err(|problem| AclError::Policy {
            path: path.to_owned(),
            problem,
        })?;
        Ok(acl)
    }

    /// Refuses policies that would not mean what they say.
    pub fn check(&self) -> Result<(), PolicyError> {
        if self.stations.is_empty() && self.robots.is_empty() && self.viewers.is_empty() {
            return Err(PolicyError(
                "names no stations, viewers or robots: everything would be denied".to_owned(),
            ));
        }
        let mut roles: BTreeMap<&str, String> = BTreeMap::new();
        let named = self
            .stations
            .iter()
            .map(|s| (s.as_str(), "station".to_owned()))
            .chain(
                self.viewers
                    .iter()
                    .map(|v| (v.as_str(), "viewer".to_owned())),
            )
            .chain(
                self.robots
                    .iter()
                    .map(|(id, who)| (who.as_str(), format!("robot {id}"))),
            );
        for (identity, role) in named {
            if identity.trim().is_empty() {
                return Err(PolicyError(format!("the {role} has an empty identity")));
            }
            if let Some(earlier) = roles.insert(identity, role.clone()) {
                return Err(PolicyError(format!(
                    "identity {identity:?} is both {earlier} and {role}; give each its own"
                )));
            }
        }
        for (identity, ids) in &self.station_ids {
            if !self.stations.contains(identity) {
                return Err(PolicyError(format!(
                    "station_ids names {identity:?}, which is not in stations"
                )));
            }
            if ids.is_empty() {
                return Err(PolicyError(format!(
                    "station_ids gives {identity:?} no id: it could not beat at all"
                )));
            }
            if let Some(bad) = ids.iter().find(|id| !proto::keys::is_valid_id(id)) {
                return Err(PolicyError(format!(
                    "station id {bad:?} must be {}",
                    proto::keys::ID_RULE
                )));
            }
        }
        for id in self.robots.keys() {
            if let Some(why) = proto::keys::robot_id_refusal(id) {
                return Err(PolicyError(format!("robot id {id:?} {why}")));
            }
        }
        Ok(())
    }

    fn namespace(&self) -> &str {
        self.namespace
            .as_deref()
            .unwrap_or(proto::keys::DEFAULT_NAMESPACE)
    }

    fn subject(&self, id: String, identity: &str) -> Value {
        match self.identify_by {
            IdentifyBy::Username => json!({"id": id, "usernames": [identity]}),
            IdentifyBy::CertCommonName => json!({"id": id, "cert_common_names": [identity]}),
        }
    }

    /// The `access_control` section of a router's Zenoh configuration: deny by default,
    /// then allow each role exactly its part of the contract's key expressions.
    pub fn to_zenoh(&self) -> Value {
        let ns = self.namespace();
        let rule = |id: &str, messages: &[&str], flow: &str, keys: Vec<String>| {
            json!({
                "id": id,
                "messages": messages,
                "flows": [flow],
                "permission": "allow",
                "key_exprs": keys,
            })
        };
        let mut rules = vec![
            // Members see the whole fleet; what they may send is what the rules below limit.
            rule(
                "see-fleet",
                &ALL_MESSAGES,
                "egress",
                vec![format!("{ns}/**")],
            ),
            rule(
                "station-watch",
                &[
                    "declare_subscriber",
                    "declare_liveliness_subscriber",
                    "liveliness_query",
                ],
                "ingress",
                vec![format!("{ns}/**")],
            ),
            rule(
                "station-command",
                &["query"],
                "ingress",
                vec![format!("{ns}/robots/*/cmd/*")],
            ),
            // Asking a robot about itself changes nothing: stations and viewers may.
            rule(
                "fleet-info",
                &["query"],
                "ingress",
                vec![proto::keys::robot_info(ns, "*")],
            ),
            rule(
                "station-publish",
                &["put", "liveliness_token"],
                "ingress",
                vec![format!("{ns}/stations/**"), format!("{ns}/replay/**")],
            ),
        ];
        let mut subjects = Vec::new();
        let mut policies = Vec::new();
        let mut station_subjects = Vec::new();
        for (i, name) in self.stations.iter().enumerate() {
            let subject = format!("station-{i}");
            subjects.push(self.subject(subject.clone(), name));
            let Some(ids) = self.station_ids.get(name) else {
                station_subjects.push(subject);
                continue;
            };
            // Bound to its ids: its heartbeats cannot keep alive a robot that another
            // station commanded.
            let publish = format!("{subject}-publish");
            let mut keys: Vec<String> = ids
                .iter()
                .map(|id| format!("{ns}/stations/{id}/**"))
                .collect();
            keys.push(format!("{ns}/replay/**"));
            rules.push(rule(
                &publish,
                &["put", "liveliness_token"],
                "ingress",
                keys,
            ));
            // Nor command as another station: a robot follows the heartbeats of the
            // station its command's key names.
            let command = format!("{subject}-command");
            rules.push(rule(
                &command,
                &["query"],
                "ingress",
                ids.iter()
                    .map(|id| proto::keys::robot_command(ns, "*", id))
                    .collect(),
            ));
            policies.push(json!({
                "id": subject,
                "rules": ["see-fleet", "station-watch", "fleet-info", command, publish],
                "subjects": [subject],
            }));
        }
        if !station_subjects.is_empty() {
            policies.push(json!({
                "id": "stations",
                "rules": ["see-fleet", "station-watch", "fleet-info", "station-command", "station-publish"],
                "subjects": station_subjects,
            }));
        }
        let viewer_subjects: Vec<String> = (0..self.viewers.len())
            .map(|i| format!("viewer-{i}"))
            .collect();
        for (i, name) in self.viewers.iter().enumerate() {
            subjects.push(self.subject(format!("viewer-{i}"), name));
        }
        if !viewer_subjects.is_empty() {
            policies.push(json!({
                "id": "viewers",
                "rules": ["see-fleet", "station-watch", "fleet-info"],
                "subjects": viewer_subjects,
            }));
        }
        for (id, identity) in &self.robots {
            let own = |key: String| vec![key];
            let rule_id = format!("robot-{id}");
            rules.push(rule(
                &format!("{rule_id}-publish"),
                &["put"],
                "ingress",
                vec![
                    proto::keys::robot_state(ns, id),
                    proto::keys::robot_events(ns, id),
                ],
            ));
            rules.push(rule(
                &format!("{rule_id}-answer"),
                &["declare_queryable", "reply"],
                "ingress",
                vec![
                    proto::keys::robot_commands(ns, id),
                    proto::keys::robot_info(ns, id),
                ],
            ));
            rules.push(rule(
                &format!("{rule_id}-presence"),
                // The query: a starting agent asks whether its id is already taken.
                &["liveliness_token", "liveliness_query"],
                "ingress",
                own(proto::keys::robot_presence(ns, id)),
            ));
            rules.push(rule(
                &format!("{rule_id}-heartbeats"),
                &["declare_subscriber"],
                "ingress",
                own(proto::keys::station_heartbeat(ns, "*")),
            ));
            subjects.push(self.subject(rule_id.clone(), identity));
            policies.push(json!({
                "id": rule_id,
                "rules": [
                    "see-fleet",
                    format!("{rule_id}-publish"),
                    format!("{rule_id}-answer"),
                    format!("{rule_id}-presence"),
                    format!("{rule_id}-heartbeats"),
                ],
                "subjects": [rule_id],
            }));
        }
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fleet() -> FleetAcl {
        FleetAcl {
            stations: vec!["station".into()],
            viewers: vec!["dashboard".into()],
            robots: [("r1".to_owned(), "robot-r1".to_owned())].into(),
            ..FleetAcl::default()
        }
    }

    #[test]
    fn zenoh_accepts_the_generated_policy() {
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &fleet().to_zenoh().to_string())
            .unwrap();
        assert_eq!(
            config
                .get_json("access_control/default_permission")
                .unwrap(),
            "\"deny\""
        );
    }

    #[test]
    fn a_robot_may_only_publish_its_own_keys() {
        let policy = fleet().to_zenoh();
        let rules = policy["rules"].as_array().unwrap();
        let publish = rules
            .iter()
            .find(|r| r["id"] == "robot-r1-publish")
            .unwrap();
        assert_eq!(
            publish["key_exprs"],
            json!(["vibrobot/robots/r1/state", "vibrobot/robots/r1/events"])
        );
        assert_eq!(publish["flows"], json!(["ingress"]));
        let query_rules: Vec<(&str, &Value)> = rules
            .iter()
            .filter(|r| r["messages"].as_array().unwrap().contains(&json!("query")))
            .filter(|r| r["flows"] == json!(["ingress"]))
            .map(|r| (r["id"].as_str().unwrap(), &r["key_exprs"]))
            .collect();
        let (commands, info) = (
            json!(["vibrobot/robots/*/cmd/*"]),
            json!(["vibrobot/robots/*/info"]),
        );
        assert_eq!(
            query_rules,
            [("station-command", &commands), ("fleet-info", &info)]
        );
        let answer = rules.iter().find(|r| r["id"] == "robot-r1-answer").unwrap();
        assert_eq!(
            answer["key_exprs"],
            json!(["vibrobot/robots/r1/cmd/*", "vibrobot/robots/r1/info"])
        );
    }

    #[test]
    fn a_bound_station_may_beat_only_as_its_own_ids() {
        let mut acl = fleet();
        acl.stations.push("night-shift".into());
        acl.station_ids = [("station".to_owned(), vec!["gs-ops".to_owned()])].into();
        acl.check().unwrap();
        let policy = acl.to_zenoh();
        let rules = policy["rules"].as_array().unwrap();
        let bound = rules
            .iter()
            .find(|r| r["id"] == "station-0-publish")
            .unwrap();
        assert_eq!(
            bound["key_exprs"],
            json!(["vibrobot/stations/gs-ops/**", "vibrobot/replay/**"])
        );
        let policies = policy["policies"].as_array().unwrap();
        let own = policies.iter().find(|p| p["id"] == "station-0").unwrap();
        assert!(!own["rules"]
            .as_array()
            .unwrap()
            .contains(&json!("station-publish")));
        // The unbound station keeps the shared rule.
        let shared = policies.iter().find(|p| p["id"] == "stations").unwrap();
        assert_eq!(shared["subjects"], json!(["station-1"]));

        acl.station_ids = [("dashboard".to_owned(), vec!["gs-x".to_owned()])].into();
        assert!(acl
            .check()
            .unwrap_err()
            .to_string()
            .contains("not in stations"));
    }

    #[test]
    fn an_identity_in_two_roles_is_refused() {
        let mut acl = fleet();
        acl.viewers.push("robot-r1".into());
        let err = acl.check().unwrap_err().to_string();
        assert!(err.contains("both viewer and robot r1"), "{err}");
        assert!(FleetAcl::default().check().is_err());
    }

    /// As the agent refuses them (`proto::keys::robot_id_refusal`): a robot named
    /// `replay.…` in the ACL was let through, for a robot that could never start.
    #[test]
    fn a_robot_id_no_agent_may_take_is_refused() {
        for (id, why) in [("r/1", "ASCII"), ("replay.r1", "replay.")] {
            let mut acl = fleet();
            acl.robots.insert(id.to_owned(), "robot-x".to_owned());
            let err = acl.check().unwrap_err().to_string();
            assert!(err.contains(&format!("robot id {id:?} must")), "{err}");
            assert!(err.contains(why), "{err}");
        }
    }

    #[test]
    fn any_one_role_is_enough_for_a_policy() {
        let only = |stations: &[&str], viewers: &[&str], robots: &[(&str, &str)]| FleetAcl {
            stations: stations.iter().map(|s| (*s).to_owned()).collect(),
            viewers: viewers.iter().map(|s| (*s).to_owned()).collect(),
            robots: robots
                .iter()
                .map(|(id, who)| ((*id).to_owned(), (*who).to_owned()))
                .collect(),
            ..FleetAcl::default()
        };
        only(&["station"], &[], &[]).check().unwrap();
        only(&[], &["dashboard"], &[]).check().unwrap();
        only(&[], &[], &[("r1", "robot-r1")]).check().unwrap();
    }

    /// The entry of the generated policy's `section` (rules, subjects, policies) with `id`.
    fn entry<'a>(policy: &'a Value, section: &str, id: &str) -> &'a Value {
        policy[section]
            .as_array()
            .unwrap()
            .iter()
            .find(|e| e["id"] == id)
            .unwrap_or_else(|| panic!("no {section} entry {id:?} in {policy}"))
    }

    #[test]
    fn viewers_watch_under_their_own_policy_and_only_when_there_are_some() {
        let policy_ids = |acl: &FleetAcl| -> Vec<String> {
            acl.to_zenoh()["policies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| p["id"].as_str().unwrap().to_owned())
                .collect()
        };
        let policy = fleet().to_zenoh();
        let viewers = entry(&policy, "policies", "viewers");
        // Watching, and asking robots about themselves: never commanding.
        assert_eq!(
            viewers["rules"],
            json!(["see-fleet", "station-watch", "fleet-info"])
        );
        assert_eq!(viewers["subjects"], json!(["viewer-0"]));
        let subject = entry(&policy, "subjects", "viewer-0");
        assert_eq!(subject["usernames"], json!(["dashboard"]));

        let mut without = fleet();
        without.viewers.clear();
        // Zenoh refuses a policy with no subjects.
        assert!(!policy_ids(&without).contains(&"viewers".to_owned()));
    }

    #[test]
    fn a_file_is_read_checked_and_its_mistakes_placed_on_their_line() {
        let dir = std::env::temp_dir().join(format!("fleet-acl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("fleet-acl.toml");
        std::fs::write(
            &file,
            "namespace = \"site\"\nstations = [\"station\"]\n[robots]\nr1 = \"robot-r1\"\n",
        )
        .unwrap();
        let acl = FleetAcl::load(&file).unwrap();
        assert_eq!(acl.namespace.as_deref(), Some("site"));
        assert_eq!(acl.stations, ["station"]);
        assert_eq!(acl.robots["r1"], "robot-r1");

        std::fs::write(&file, "stations = [\"station\"]\n\nviewers = 3\n").unwrap();
        let err = FleetAcl::load(&file).unwrap_err().to_string();
        assert!(err.contains("fleet-acl.toml: line 3:"), "{err}");

        std::fs::write(&file, "stations = []\n").unwrap();
        let err = FleetAcl::load(&file).unwrap_err().to_string();
        assert!(err.contains("everything would be denied"), "{err}");

        std::fs::remove_file(&file).unwrap();
        let err = FleetAcl::load(&file).unwrap_err().to_string();
        assert!(err.starts_with("cannot read"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
