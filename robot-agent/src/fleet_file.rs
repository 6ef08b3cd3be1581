//! `--fleet-file FLEET.toml`: a simulated fleet of different robots, by group.
//!
//! ```toml
//! [[robots]]
//! count = 600
//! robot = "table1-a.toml"  # robot.toml, relative to this file; default: the prototype
//! surface = "tarmac"       # default: pv (or the robot file's own surface table)
//!
//! [[robots]]
//! count = 400
//! robot = "table1-b.toml"
//! prefix = "b"             # ids b1..b400; default "r", numbered on across groups
//! ```

use robot_model::{ConfigError, RobotFile, SyntaxError};
use serde::Deserialize;
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// One robot of the fleet: its id, its description and its ground.
#[derive(Debug, Clone)]
pub struct Member {
    pub id: String,
    pub robot: RobotFile,
    pub surface: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum FleetFileError {
    #[error("cannot read {}: {reason}", path.display())]
    Io {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
    #[error("{}, group {group}: {error}", path.display())]
    Robot {
        path: PathBuf,
        group: usize,
        error: ConfigError,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileText {
    robots: Vec<Group>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Group {
    count: usize,
    robot: Option<PathBuf>,
    surface: Option<String>,
    prefix: Option<String>,
}

/// Reads `path`: every group's robots, `max` at most in all, each id valid and unique.
pub fn load(path: &Path, max: usize) -> Result<Vec<Member>, FleetFileError> {
    let invalid = |message: String| FleetFileError::Invalid {
        path: path.to_owned(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|reason| FleetFileError::Io {
        path: path.to_owned(),
        reason,
    })?;
    let file: FileText =
        toml::from_str(&text).map_err(|e| invalid(SyntaxError::new(&text, &e).to_string()))?;
    if file.robots.is_empty() {
        return Err(invalid("no [[robots]] group".into()));
    }
    let total: usize = file.robots.iter().map(|g| g.count).sum();
    if total == 0 || total > max {
        return Err(invalid(format!(
            "the groups hold {total} robots; a fleet file holds 1 to {max}"
        )));
    }
    let folder = path.parent().unwrap_or(Path::new("."));
    let mut next_number: HashMap<String, usize> = HashMap::new();
    let mut ids = BTreeSet::new();
    let mut members = Vec::with_capacity(total);
    for (index, group) in file.robots.iter().enumerate() {
        let number = index + 1;
        let robot = match &group.robot {
            Some(file) => RobotFile::load(&folder.join(file)),
            None => Ok(RobotFile::default()),
        }
        .and_then(|robot| {
            robot.validate(group.surface.as_deref())?;
            Ok(robot)
        })
        .map_err(|error| FleetFileError::Robot {
            path: path.to_owned(),
            group: number,
            error,
        })?;
        let prefix = group.prefix.clone().unwrap_or_else(|| "r".into());
        let counter = next_number.entry(prefix.clone()).or_insert(1);
        for _ in 0..group.count {
            let id = format!("{prefix}{counter}");
            *counter += 1;
            if let Some(why) = proto::keys::robot_id_refusal(&id) {
                return Err(invalid(format!(
                    "group {number} makes the id {id:?}, which {why}"
                )));
            }
            if !ids.insert(id.clone()) {
                return Err(invalid(format!("the id {id:?} is in two groups")));
            }
            members.push(Member {
                id,
                robot: robot.clone(),
                surface: group.surface.clone(),
            });
        }
    }
    Ok(members)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn groups_give_ids_configs_and_surfaces() {
        let dir = tempfile::tempdir().unwrap();
        write(
            dir.path(),
            "heavy.toml",
            "[robot]\noscillating_mass_kg = 1.6\n",
        );
        let path = write(
            dir.path(),
            "fleet.toml",
            "[[robots]]\ncount = 2\nsurface = \"tarmac\"\n\n[[robots]]\ncount = 1\nrobot = \"heavy.toml\"\n\n[[robots]]\ncount = 2\nprefix = \"b\"\nsurface = \"cement\"\n",
        );
        let members = load(&path, 10).unwrap();
        let ids: Vec<&str> = members.iter().map(|m| m.id.as_str()).collect();
        assert_eq!(ids, ["r1", "r2", "r3", "b1", "b2"]);
        assert_eq!(members[0].surface.as_deref(), Some("tarmac"));
        assert_eq!(members[2].surface, None);
        assert_ne!(members[2].robot, members[0].robot);
        assert_eq!(members[4].surface.as_deref(), Some("cement"));
    }

    #[test]
    fn bad_files_say_what_and_where() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            ("[[robots]]\ncount = 3000\n", "1 to 2048"),
            (
                "[[robots]]\ncount = 1\nsurface = \"ice\"\n",
                "group 1: unknown surface",
            ),
            (
                "[[robots]]\ncount = 1\nrobot = \"missing.toml\"\n",
                "cannot read",
            ),
            ("[[robots]]\ncount = 1\nprefix = \"a b\"\n", "must be"),
            (
                "[[robots]]\ncount = 1\nprefix = \"replay.\"\n",
                "must not begin with \"replay.\"",
            ),
            // x1..x11, then x1's first robot is x11 again.
            (
                "[[robots]]\ncount = 11\nprefix = \"x\"\n[[robots]]\ncount = 1\nprefix = \"x1\"\n",
                "in two groups",
            ),
            (
                "[[robots]]\ncount = 1\ncolour = \"red\"\n",
                "fleet.toml: line 3: unknown field `colour`",
            ),
            // Not TOML: one line that says where.
            (
                "robots = [\n  { count = 2\n",
                "fleet.toml: line 2: invalid inline table expected `}`",
            ),
            ("robots = []\n", "no [[robots]]"),
        ];
        for (text, expected) in cases {
            let path = write(dir.path(), "fleet.toml", text);
            match load(&path, 2048) {
                Err(e) => {
                    let message = e.to_string();
                    assert!(message.contains("fleet.toml"), "{message}");
                    assert!(message.contains(expected), "{text}: {message}");
                    assert!(!message.contains('\n'), "one line: {message}");
                }
                Ok(members) => panic!("{text} loaded {} robots", members.len()),
            }
        }
    }
}
