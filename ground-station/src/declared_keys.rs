//! Declares each present robot's state and events key expressions on the station's
//! session.
//!
//! Why: the station subscribes with wildcards (`<ns>/*/state`). Zenoh caches the route
//! of a message only on a resource its tables hold; a key it does not hold is matched
//! against every resource the session knows, on the link's one receive thread, for
//! every message. With a thousand robots (a thousand presence tokens and command
//! queryables known) that matching cost more than everything else the station does per
//! state, and the station fell behind. Declaring `<ns>/<id>/state` and
//! `<ns>/<id>/events` once per robot makes each message a table lookup and a cached
//! route.
//!
//! The presence callback hands ids over without waiting; one task declares them. The
//! set is bounded by [`crate::fleet::MAX_ROBOTS`] like the fleet itself, and a robot
//! that leaves keeps its keys (it usually comes back).

use proto::keys;
use std::collections::HashSet;
use tokio::sync::mpsc;
use tracing::debug;

/// Ids waiting to be declared; a full queue loses nothing but speed (the next presence
/// change of that robot offers it again).
const PENDING: usize = 1024;

/// The presence callback's end. Cheap to clone.
#[derive(Debug, Clone)]
pub struct KeyDeclarer {
    tx: mpsc::Sender<String>,
}

impl KeyDeclarer {
    /// Starts the declaring task on the current runtime; it ends when every
    /// [`KeyDeclarer`] is dropped.
    pub fn start(session: zenoh::Session, namespace: &str) -> KeyDeclarer {
        let (tx, rx) = mpsc::channel(PENDING);
        tokio::spawn(declare_each(session, namespace.to_owned(), rx));
        KeyDeclarer { tx }
    }

    /// Offers a robot that is present; never waits.
    pub fn offer(&self, robot_id: &str) {
        // A full queue or a closed task costs only the optimisation.
        let _ = self.tx.try_send(robot_id.to_owned());
    }
}

async fn declare_each(session: zenoh::Session, namespace: String, mut rx: mpsc::Receiver<String>) {
    let mut declared: HashSet<String> = HashSet::new();
    // The key expressions live as long as the session; holding them is what keeps
    // them declared.
    let mut held = Vec::new();
    while let Some(robot) = rx.recv().await {
        if declared.len() >= crate::fleet::MAX_ROBOTS || declared.contains(&robot) {
            continue;
        }
        for key in [
            keys::robot_state(&namespace, &robot),
            keys::robot_events(&namespace, &robot),
        ] {
            match session.declare_keyexpr(key).await {
                Ok(expr) => held.push(expr),
                Err(e) => debug!(%robot, "key expression not declared: {e}"),
            }
        }
        declared.insert(robot);
    }
}
