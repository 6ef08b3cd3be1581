//! `--archive-max-gb`: a station that records for days keeps its folder within a size.
//! Each time a mission file starts, the oldest complete mission files are deleted until
//! the complete ones together fit; the file being recorded comes on top. Off unless
//! asked for: nothing is ever deleted by default.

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
        match std::fs::remove_file(&path) {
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

/// The folder's complete mission files but `recording`, with their sizes. A file still
/// being finished (a split's summary being written) is not complete yet, and stays.
fn complete_missions(dir: &Path, recording: &str) -> std::io::Result<Vec<(PathBuf, u64)>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir)?.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if !super::valid_name(name) || name == recording {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        let path = entry.path();
        if meta.is_file() && super::recover::is_complete(&path).unwrap_or(false) {
            files.push((path, meta.len()));
        }
    }
    Ok(files)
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
