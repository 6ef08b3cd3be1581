//! `--archive-max-gb`: a station that records for days keeps its folder within a size.
//! Each time a mission file starts, the oldest complete mission files (each with the
//! original a recovery kept of it) are deleted until the complete ones together fit;
//! the file being recorded comes on top. Off unless asked for: nothing is ever deleted
//! by default. A replay keeps the file it opened, so deleting a mission it plays does
//! not end it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use tracing::{info, warn};

/// A limit on the complete mission files of the folder, and what enforcing it did.
#[derive(Debug)]
pub struct Retention {
    max_bytes: u64,
    /// One pruning at a time: a burst of splits does not start a thread each.
    pruning: Arc<AtomicBool>,
    deleted: Arc<AtomicU64>,
}

impl Retention {
    pub fn new(max_bytes: u64) -> Retention {
        Retention {
            max_bytes,
            pruning: Arc::default(),
            deleted: Arc::default(),
        }
    }

    /// Mission files deleted since the station started.
    pub fn deleted(&self) -> u64 {
        self.deleted.load(Ordering::Relaxed)
    }

    /// Deletes, on a thread of its own (a large file's deletion takes a while, and the
    /// ingest thread starts files), the oldest complete missions of `dir` beyond the
    /// limit; `recording` is never touched.
    pub fn prune_in_background(&self, dir: &Path, recording: &str) {
        if self.pruning.swap(true, Ordering::AcqRel) {
            return;
        }
        let (dir, recording) = (dir.to_owned(), recording.to_owned());
        let (max_bytes, pruning, deleted) =
            (self.max_bytes, self.pruning.clone(), self.deleted.clone());
        let prune = move || {
            let gone = prune(&dir, max_bytes, &recording);
            deleted.fetch_add(gone, Ordering::Relaxed);
            pruning.store(false, Ordering::Release);
        };
        if let Err(e) = std::thread::Builder::new()
            .name("mcap-prune".into())
            .spawn(prune)
        {
            warn!("cannot start a thread to keep the archive within its size: {e}");
            self.pruning.store(false, Ordering::Release);
        }
    }
}

/// Deletes the oldest complete missions of `dir` beyond `max_bytes`, never
/// `recording`; how many it deleted.
pub fn prune(dir: &Path, max_bytes: u64, recording: &str) -> u64 {
    let files = match complete_missions(dir, recording) {
        Ok(files) => files,
        Err(e) => {
            warn!(dir = %dir.display(), "cannot list the archive to keep it within its size: {e}");
            return 0;
        }
    };
    let mut deleted = 0;
    for (path, size) in oldest_beyond(files, max_bytes) {
        match delete_mission(&path) {
            Ok(()) => {
                deleted += 1;
                info!(
                    file = %path.display(),
                    size_bytes = size,
                    "deleted the oldest mission: the archive keeps its complete missions within {max_bytes} bytes (--archive-max-gb)"
                );
            }
            Err(e) => warn!(file = %path.display(), "cannot delete an old mission: {e}"),
        }
    }
    deleted
}

/// Deletes the mission file `path` and the original it was recovered from, if any;
/// either may be gone already.
fn delete_mission(path: &Path) -> std::io::Result<()> {
    for file in [path.to_owned(), super::original_of(path)] {
        match std::fs::remove_file(file) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
    }
    Ok(())
}

/// The folder's complete missions but `recording`, each as its `.mcap` path and the
/// size of its files (the mission, and the original a recovery kept, which counts as
/// the archive's too: an original whose mission is gone is a mission of its own). A
/// file still being finished (a split's summary being written) is not complete yet,
/// and stays.
fn complete_missions(dir: &Path, recording: &str) -> std::io::Result<Vec<(PathBuf, u64)>> {
    let mut missions = std::collections::BTreeMap::<String, (bool, u64)>::new();
    for entry in std::fs::read_dir(dir)?.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let (mission, is_original) = match name.strip_suffix(super::ORIGINAL_SUFFIX) {
            Some(mission) => (mission, true),
            None => (name, false),
        };
        if !super::valid_name(mission) || mission == recording {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let complete = is_original || super::recover::is_complete(&entry.path()).unwrap_or(false);
        let (all_complete, size) = missions.entry(mission.to_owned()).or_insert((true, 0));
        *all_complete &= complete;
        *size += meta.len();
    }
    Ok(missions
        .into_iter()
        .filter(|(_, (complete, _))| *complete)
        .map(|(name, (_, size))| (dir.join(name), size))
        .collect())
}

/// Of `files`, the oldest (their names sort by their start) to delete for the others to
/// fit in `max_bytes`.
pub fn oldest_beyond(mut files: Vec<(PathBuf, u64)>, max_bytes: u64) -> Vec<(PathBuf, u64)> {
    files.sort();
    let mut total: u64 = files.iter().map(|(_, size)| size).sum();
    let mut beyond = Vec::new();
    for (path, size) in files {
        if total <= max_bytes {
            break;
        }
        total -= size;
        beyond.push((path, size));
    }
    beyond
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files(sizes: &[(&str, u64)]) -> Vec<(PathBuf, u64)> {
        sizes
            .iter()
            .map(|(name, size)| (PathBuf::from(name), *size))
            .collect()
    }

    #[test]
    fn a_recovered_missions_original_counts_and_goes_with_it() {
        use super::super::original_of;
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path();
        let old = super::super::replay_stream::tests::mission(dir);
        let old_name = "mission-20261225T010000Z-000.mcap";
        std::fs::rename(&old, dir.join(old_name)).unwrap();
        let new = super::super::replay_stream::tests::mission(dir);
        std::fs::rename(&new, dir.join("mission-20261225T020000Z-000.mcap")).unwrap();
        let mission_bytes = std::fs::metadata(dir.join(old_name)).unwrap().len();
        // The original a start-up recovered the old one from (`Archive::open`).
        let original = dir.join(format!("{old_name}.truncated"));
        std::fs::write(&original, vec![0u8; 100_000]).unwrap();
        // The two missions fit; with the original they do not.
        assert_eq!(prune(dir, 2 * mission_bytes + 1_000, "none"), 1);
        assert!(!dir.join(old_name).exists());
        assert!(!original.exists());
        assert!(dir.join("mission-20261225T020000Z-000.mcap").exists());
        // An original whose mission is gone goes too, when it is the oldest.
        let orphan = dir.join("mission-20261225T000000Z-000.mcap.truncated");
        std::fs::write(&orphan, vec![0u8; 100_000]).unwrap();
        assert_eq!(prune(dir, mission_bytes + 1_000, "none"), 1);
        assert!(!orphan.exists());
        assert!(dir.join("mission-20261225T020000Z-000.mcap").exists());
        // Never touched, whatever the limit: the mission being recorded (even when it
        // looks whole), a file not named as a mission, and a mission still being
        // finished (no end magic yet), original or not.
        let recording = "mission-20261225T020000Z-000.mcap";
        let not_a_mission = dir.join("a copy.mcap");
        std::fs::copy(dir.join(recording), &not_a_mission).unwrap();
        let finishing = dir.join("mission-20261225T000500Z-000.mcap");
        let whole = std::fs::read(dir.join(recording)).unwrap();
        std::fs::write(&finishing, &whole[..whole.len() - 8]).unwrap();
        std::fs::write(original_of(&finishing), vec![0u8; 1_000]).unwrap();
        assert_eq!(prune(dir, 0, recording), 0);
        for kept in [
            dir.join(recording),
            not_a_mission,
            finishing.clone(),
            original_of(&finishing),
        ] {
            assert!(kept.exists(), "{} deleted", kept.display());
        }
    }

    #[test]
    fn the_oldest_go_until_the_rest_fit() {
        let all = files(&[
            ("mission-20261225T030000Z-000.mcap", 30),
            ("mission-20261225T010000Z-000.mcap", 10),
            ("mission-20261225T020000Z-000.mcap", 20),
        ]);
        let names = |v: Vec<(PathBuf, u64)>| -> Vec<String> {
            v.into_iter()
                .map(|(p, _)| p.display().to_string())
                .collect()
        };
        assert_eq!(names(oldest_beyond(all.clone(), 60)), Vec::<String>::new());
        assert_eq!(
            names(oldest_beyond(all.clone(), 59)),
            ["mission-20261225T010000Z-000.mcap"]
        );
        assert_eq!(
            names(oldest_beyond(all.clone(), 30)),
            [
                "mission-20261225T010000Z-000.mcap",
                "mission-20261225T020000Z-000.mcap"
            ]
        );
        assert_eq!(names(oldest_beyond(all, 0)).len(), 3);
    }
}
