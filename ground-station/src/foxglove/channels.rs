//! Channel ids: one per topic for the station's lifetime, the same for every client, and
//! never given to another topic (Foxglove clients cache a channel's schema by its id).

use crate::fleet::{FrameKind, MAX_ROBOTS};
use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};

/// A topic the station serves: one robot's states or events.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Topic {
    pub robot: Arc<str>,
    pub kind: FrameKind,
}

impl Topic {
    /// `/robots/{id}/state` or `/robots/{id}/events`: the mission archive's topic names,
    /// so that a live view and a recorded one look the same in Foxglove.
    pub fn name(&self) -> String {
        let archived = match self.kind {
            FrameKind::State => crate::archive::Topic::State,
            FrameKind::Event => crate::archive::Topic::Events,
        };
        archived.name(&self.robot)
    }
}

/// Topics kept at most; past it, those of robots no longer visible are forgotten (their
/// ids are never reused: a topic that comes back gets a new one).
const MAX_TOPICS: usize = 4 * MAX_ROBOTS;

#[derive(Debug, Default)]
pub struct ChannelRegistry {
    inner: Mutex<Registry>,
}

#[derive(Debug, Default)]
struct Registry {
    ids: HashMap<Topic, u32>,
    last: u32,
}

impl ChannelRegistry {
    /// The ids of `robot`'s two topics, `[state, events]`; `visible` (the robots shown
    /// now) says what may be forgotten when the table is full.
    pub fn ids_of(&self, robot: &Arc<str>, visible: &HashSet<Arc<str>>) -> [u32; 2] {
        let mut registry = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if registry.ids.len() + 2 > MAX_TOPICS {
            registry
                .ids
                .retain(|topic, _| visible.contains(&topic.robot));
        }
        [FrameKind::State, FrameKind::Event].map(|kind| {
            let topic = Topic {
                robot: robot.clone(),
                kind,
            };
            if let Some(id) = registry.ids.get(&topic) {
                return *id;
            }
            registry.last = registry.last.wrapping_add(1);
            let id = registry.last;
            registry.ids.insert(topic, id);
            id
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_topic_keeps_its_id_and_ids_are_never_shared() {
        let registry = ChannelRegistry::default();
        let r1: Arc<str> = "r1".into();
        let r2: Arc<str> = "r2".into();
        let visible = HashSet::from([r1.clone(), r2.clone()]);
        let first = registry.ids_of(&r1, &visible);
        assert_eq!(registry.ids_of(&r1, &visible), first);
        let second = registry.ids_of(&r2, &visible);
        assert!(first.iter().all(|id| !second.contains(id)));
        assert_ne!(first[0], first[1]);
    }

    #[test]
    fn a_full_table_forgets_what_is_not_visible_and_never_reuses_an_id() {
        let registry = ChannelRegistry::default();
        let gone: Arc<str> = "gone".into();
        let none = HashSet::new();
        let old = registry.ids_of(&gone, &none);
        for i in 0..MAX_TOPICS / 2 {
            let robot: Arc<str> = format!("r{i}").into();
            registry.ids_of(&robot, &none);
        }
        let new = registry.ids_of(&gone, &none);
        assert!(new.iter().all(|id| !old.contains(id)), "{old:?} {new:?}");
        assert!(registry.inner.lock().unwrap().ids.len() <= MAX_TOPICS);
    }
}
