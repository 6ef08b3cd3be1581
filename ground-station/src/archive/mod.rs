//! The mission archive (interfaces §5): one MCAP file per mission in the archive
//! directory, channels `/robots/{id}/state|events|commands` as `json` with `jsonschema`
//! schemas (events as `foxglove.Log`); `log_time` is the station's receive time and
//! `publish_time` the robot's, both in ns.

mod dir_lock;
mod error;
mod index_budget;
mod label;
mod mission_file;
mod position;
mod recorder;
pub mod recover;
pub mod replay;
pub mod replay_indexed;
pub mod replay_stream;
pub mod report;
pub mod retention;
pub mod schema;
pub mod stall;
mod summary;

pub use error::ArchiveError;
pub use label::{label_of, LabelError, MissionLabel, MAX_LABEL_CHARS};
pub use recorder::{Recorder, RecorderStats, Topic, CHUNK_BYTES, FLUSH_EVERY};
pub use schema::CommandRecord;

use bytes::Bytes;
use compact_str::CompactString;
use foldhash::{HashMap, HashSet};
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};
use tracing::{info, warn};

pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `2026-12-14T02:15:30Z` from Unix nanoseconds.
pub fn rfc3339(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// A mission as `GET /missions` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct MissionSummary {
    pub name: String,
    pub started: Option<String>,
    pub ended: Option<String>,
    pub size_bytes: u64,
    pub robots: Vec<String>,
    pub recording: bool,
    pub messages: u64,
    /// Messages the recorder had to drop (a full queue or a failed write).
    pub lost_messages: u64,
    /// What the operator called the mission when starting it (`POST /missions
    /// {"label"}`), read from its file name; `null` for one not labelled.
    pub label: Option<String>,
}

struct Current {
    name: String,
    recorder: Recorder,
    /// Looked up for every message: hashed, sorted only when listed.
    robots: HashSet<CompactString>,
    started: std::time::Instant,
    /// JSON bytes queued so far (the file is smaller: compressed).
    bytes: u64,
}

/// When to close a mission file and continue in a new one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Split {
    pub max_bytes: Option<u64>,
    pub max_duration: Option<std::time::Duration>,
}

/// A mission file is closed and the mission goes on in a new one once the MCAP
/// writer's in-memory index for it reaches this (`index_budget.rs`), whatever
/// `Split` says: about 4 minutes of a thousand robots, 36 of a hundred, 6 hours of one,
/// each file's summary then ~22 MB.
pub const INDEX_BUDGET_BYTES: u64 = 64 * 1024 * 1024;

/// The mission being recorded, if any: its file, and whether writing it stalled.
#[derive(Default)]
struct Recording {
    file: Option<Current>,
    /// The mission goes on but nothing is written: the file failed (a full disk), or no
    /// new one could be made. Messages are counted lost until a new file takes them.
    stalled: Option<stall::Stalled>,
    /// The mission's label, which every file it goes on in carries.
    label: Option<MissionLabel>,
}

/// The archive directory and the mission being recorded, if any.
pub struct Archive {
    dir: PathBuf,
    /// This archive's hold on `dir`: one archive a directory (`dir_lock.rs`).
    _lock: dir_lock::DirLock,
    current: Mutex<Recording>,
    split: Split,
    index_budget: u64,
    /// Files closed by a split, their summaries still being written: `finish` takes
    /// ~0.3 s for a thousand robots' file, which the ingest thread must not wait for.
    finishing: Mutex<Vec<std::thread::JoinHandle<()>>>,
    /// Written, lost and bytes over every file since the station started.
    totals: Arc<RecorderStats>,
    /// `--archive-max-gb`: the oldest complete missions go when a file starts.
    retention: Option<retention::Retention>,
    /// What each robot online said about itself, as JSON: written again at the start
    /// of every file, so that each file says which robots made it (at most
    /// `fleet::MAX_ROBOTS`).
    infos: Mutex<HashMap<CompactString, Bytes>>,
}

impl std::fmt::Debug for Archive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Archive")
            .field("dir", &self.dir)
            .finish_non_exhaustive()
    }
}

/// Where a start-up keeps the original of a mission it recovered: `NAME.mcap.truncated`.
fn original_of(mission: &Path) -> PathBuf {
    let mut original = mission.as_os_str().to_owned();
    original.push(ORIGINAL_SUFFIX);
    PathBuf::from(original)
}

/// What [`original_of`] adds to a mission's name.
const ORIGINAL_SUFFIX: &str = ".truncated";

fn valid_name(name: &str) -> bool {
    name.ends_with(".mcap")
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
}

impl Archive {
    /// Opens `dir` (created if missing) and makes any truncated mission whole (the
    /// original is kept as `NAME.mcap.truncated`); [`ArchiveError::InUse`] while another
    /// archive holds it.
    pub fn open(dir: &Path) -> Result<Archive, ArchiveError> {
        std::fs::create_dir_all(dir).map_err(|e| ArchiveError::io("create", dir, e))?;
        // Before anything is read: a mission another station is recording would look
        // truncated.
        let lock = dir_lock::lock(dir)?;
        let entries = std::fs::read_dir(dir).map_err(|e| ArchiveError::io("list", dir, e))?;
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "mcap")
                && !recover::is_complete(&path).unwrap_or(true)
            {
                Self::repair(&path);
            }
        }
        Ok(Archive {
            dir: dir.to_owned(),
            _lock: lock,
            current: Mutex::default(),
            split: Split::default(),
            index_budget: INDEX_BUDGET_BYTES,
            finishing: Mutex::default(),
            totals: Arc::default(),
            retention: None,
            infos: Mutex::default(),
        })
    }

    /// Closes a file once its writer's index reaches `bytes` (`INDEX_BUDGET_BYTES`).
    pub fn with_index_budget(mut self, bytes: u64) -> Archive {
        self.index_budget = bytes;
        self
    }

    /// Keeps the complete missions within `max_bytes`: each time a file starts, the
    /// oldest go until the rest fit (`retention.rs`).
    pub fn with_size_limit(mut self, max_bytes: u64) -> Archive {
        self.retention = Some(retention::Retention::new(max_bytes));
        self
    }

    /// Mission files deleted to keep the archive within its size, since start.
    pub fn missions_deleted(&self) -> u64 {
        self.retention
            .as_ref()
            .map_or(0, retention::Retention::deleted)
    }

    /// Splits missions into files of at most `split` (message bytes or duration).
    pub fn with_split(mut self, split: Split) -> Archive {
        self.split = split;
        self
    }

    fn repair(path: &Path) {
        let fixed = path.with_extension("recovering");
        match recover::recover(path, &fixed) {
            Ok(r) => {
                let kept = original_of(path);
                if std::fs::rename(path, &kept)
                    .and_then(|()| std::fs::rename(&fixed, path))
                    .is_ok()
                {
                    info!(file = %path.display(), messages = r.messages, "recovered a truncated mission");
                }
            }
            Err(e) => warn!(file = %path.display(), "cannot recover: {e}"),
        }
    }

    fn current(&self) -> std::sync::MutexGuard<'_, Recording> {
        self.current.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Starts a new mission file, finishing the current one; `label` names the new
    /// mission and each file it goes on in. Returns the file's name.
    pub fn start_mission(&self, label: Option<MissionLabel>) -> Result<String, ArchiveError> {
        let mut current = self.current();
        current.stalled = None;
        current.label = label;
        if let Some(old) = current.file.take() {
            finish_whole_or_failed(old)?;
        }
        let recording = &mut *current;
        self.rotate(&mut recording.file, recording.label.as_ref())
    }

    /// Closes the current file in the background (a split) and goes on in a new one.
    fn split_now(
        &self,
        current: &mut Option<Current>,
        label: Option<&MissionLabel>,
    ) -> Result<String, ArchiveError> {
        if let Some(old) = current.take() {
            let mut finishing = self.finishing();
            finishing.retain(|f| !f.is_finished());
            let name = old.name.clone();
            let finish = move || {
                if let Err(e) = finish_whole_or_failed(old) {
                    warn!(file = %name, "cannot finish the mission file: {e}");
                }
            };
            match std::thread::Builder::new()
                .name("mcap-finish".into())
                .spawn(finish)
            {
                Ok(thread) => finishing.push(thread),
                // The closure, and with it the recorder, is dropped: its Drop closes the
                // queue and the writer thread still writes the summary.
                Err(e) => warn!("cannot start a thread to finish the mission file: {e}"),
            }
        }
        self.rotate(current, label)
    }

    fn finishing(&self) -> std::sync::MutexGuard<'_, Vec<std::thread::JoinHandle<()>>> {
        self.finishing.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Starts a new file of the mission `label`; `current` must be empty.
    fn rotate(
        &self,
        current: &mut Option<Current>,
        label: Option<&MissionLabel>,
    ) -> Result<String, ArchiveError> {
        let started = unix_ns();
        let stamp = rfc3339(started).replace([':', '-'], "");
        // Milliseconds too, so that names sort by start even when a split follows fast.
        let millis = started / 1_000_000 % 1000;
        let mut name = label::file_name(&stamp, &format!("{millis:03}"), label);
        let mut n = 1;
        while self.dir.join(&name).exists() {
            n += 1;
            name = label::file_name(&stamp, &n.to_string(), label);
        }
        let recorder = Recorder::create(&self.dir.join(&name), started, self.totals.clone())?;
        info!(file = %self.dir.join(&name).display(), "recording a new mission");
        // Each file says which robots made it, as if they had just come online.
        let mut robots = HashSet::default();
        for (robot, json) in self.infos().iter() {
            recorder.record(
                Arc::from(robot.as_str()),
                Topic::Info,
                started,
                started,
                json.clone(),
            );
            robots.insert(robot.clone());
        }
        if let Some(retention) = &self.retention {
            retention.prune_in_background(&self.dir, &name);
        }
        *current = Some(Current {
            name: name.clone(),
            recorder,
            robots,
            started: std::time::Instant::now(),
            bytes: 0,
        });
        Ok(name)
    }

    /// Finishes the current mission (a fully indexed file). Returns its name.
    pub fn stop_mission(&self) -> Result<Option<String>, ArchiveError> {
        let file = {
            let mut current = self.current();
            current.stalled = None;
            current.label = None;
            current.file.take()
        };
        let stopped = match file {
            Some(old) => {
                let name = old.name.clone();
                finish_whole_or_failed(old)?;
                Ok(Some(name))
            }
            None => Ok(None),
        };
        // The files of earlier splits are whole too once the mission has stopped.
        for thread in std::mem::take(&mut *self.finishing()) {
            if thread.join().is_err() {
                warn!("a thread finishing a mission file panicked");
            }
        }
        stopped
    }

    /// Archives one message of `robot_id`, if a mission is being recorded.
    pub fn record<T: Serialize>(
        &self,
        robot_id: &str,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        message: &T,
    ) {
        match serde_json::to_vec(message) {
            Ok(json) => {
                self.record_json(robot_id, topic, log_time, publish_time, json, false);
            }
            Err(e) => warn!("cannot encode an archive message: {e}"),
        }
    }

    /// Archives a message already encoded as JSON (a state the fleet took), sharing its
    /// bytes and id rather than copying them.
    pub fn record_encoded(
        &self,
        robot_id: Arc<str>,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: Bytes,
    ) {
        self.record_json(robot_id, topic, log_time, publish_time, json, false);
    }

    /// Archives already-encoded JSON, waiting while the writer is behind (importers and
    /// benchmarks; the station itself never waits).
    pub fn record_json_waiting(
        &self,
        robot_id: &str,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: Vec<u8>,
    ) {
        self.record_json(robot_id, topic, log_time, publish_time, json, true);
    }

    /// Records what `robot_id` said about itself (`/robots/{id}/info`), and remembers it
    /// for each file that follows until [`Archive::forget_info`].
    pub fn record_info(&self, robot_id: &str, received_ns: u64, info: &proto::RobotInfo) {
        let json = match serde_json::to_vec(info) {
            Ok(json) => Bytes::from(json),
            Err(e) => return warn!("cannot encode a robot's info: {e}"),
        };
        {
            let mut infos = self.infos();
            if infos.len() < crate::fleet::MAX_ROBOTS || infos.contains_key(robot_id) {
                infos.insert(CompactString::from(robot_id), json.clone());
            }
        }
        self.record_json(robot_id, Topic::Info, received_ns, received_ns, json, false);
    }

    /// `robot_id` has gone: the files that follow do not say it made them.
    pub fn forget_info(&self, robot_id: &str) {
        self.infos().remove(robot_id);
    }

    fn infos(&self) -> std::sync::MutexGuard<'_, HashMap<CompactString, Bytes>> {
        self.infos.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Writes an operator's marker (a `foxglove.Log` on `/markers`, stamped now) into
    /// the mission being recorded: that mission's name and the time, or `None` when no
    /// mission is being recorded.
    pub fn mark(&self, label: &str) -> Option<(String, u64)> {
        let now = unix_ns();
        let log = schema::foxglove_log(now, 2, label, "marker");
        let json = serde_json::to_vec(&log).ok()?;
        self.record_json("", Topic::Markers, now, now, json, false)
            .map(|name| (name, now))
    }

    /// Queues one message into the current mission (then maybe splits); `None` if none
    /// is being recorded, else (for a marker) the name of the mission it went to.
    fn record_json(
        &self,
        robot_id: impl Into<Arc<str>>,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: impl Into<Bytes>,
        wait: bool,
    ) -> Option<String> {
        let (robot_id, json): (Arc<str>, Bytes) = (robot_id.into(), json.into());
        let mut guard = self.current();
        let recording = &mut *guard;
        self.unstall(recording);
        let Some(current) = recording.file.as_mut() else {
            if recording.stalled.is_some() {
                self.totals.lost.fetch_add(1, Ordering::Relaxed);
            }
            return None;
        };
        // Only a marker's caller wants the name: no allocation per state.
        let mission = if topic == Topic::Markers {
            current.name.clone()
        } else {
            String::new()
        };
        if topic != Topic::Markers && !current.robots.contains(&*robot_id) {
            current.robots.insert(CompactString::from(&*robot_id));
        }
        current.bytes += json.len() as u64;
        if wait {
            current
                .recorder
                .record_waiting(robot_id, topic, log_time, publish_time, json);
        } else {
            current
                .recorder
                .record(robot_id, topic, log_time, publish_time, json);
        }
        let indexed = current.recorder.stats().index_bytes.load(Ordering::Relaxed);
        let full = self.split.max_bytes.is_some_and(|max| current.bytes >= max)
            || self
                .split
                .max_duration
                .is_some_and(|max| current.started.elapsed() >= max);
        if indexed >= self.index_budget {
            info!(
                file = %current.name,
                index_bytes = indexed,
                "the mission file's index reached its budget: the mission goes on in a new file"
            );
        }
        if recording.stalled.is_some() {
            return Some(mission);
        }
        if let Some(reason) = current.recorder.failure() {
            warn!(
                file = %current.name,
                "the mission's file stopped: {reason}; what comes is counted lost until a new file takes it (tried every {} s once {} MiB are free)",
                stall::RETRY_EVERY.as_secs(),
                stall::MIN_FREE_BYTES / (1024 * 1024)
            );
            recording.stalled = Some(stall::Stalled::new(reason.to_owned(), Instant::now()));
        } else if full || indexed >= self.index_budget {
            if let Err(e) = self.split_now(&mut recording.file, recording.label.as_ref()) {
                warn!(
                    "cannot start the next mission file: {e}; tried again every {} s",
                    stall::RETRY_EVERY.as_secs()
                );
                recording.stalled = Some(stall::Stalled::new(e.to_string(), Instant::now()));
            }
        }
        Some(mission)
    }

    /// A stalled mission goes on in a new file once the folder has room (looked at
    /// every `RETRY_EVERY`; the failed file is finished in the background).
    fn unstall(&self, recording: &mut Recording) {
        let Some(stalled) = recording.stalled.as_mut() else {
            return;
        };
        if !stalled.time_to_retry(Instant::now()) {
            return;
        }
        if let Err(why) = stall::room_in(&self.dir) {
            stalled.still_in_the_way(why);
            return;
        }
        match self.split_now(&mut recording.file, recording.label.as_ref()) {
            Ok(name) => {
                info!(file = %name, "the archive writes again: the mission goes on in a new file");
                recording.stalled = None;
            }
            Err(e) => stalled.still_in_the_way(e.to_string()),
        }
    }

    /// Why the mission being recorded is not being written, if it is not.
    pub fn stalled(&self) -> Option<String> {
        self.current().stalled.as_ref().map(stall::Stalled::reason)
    }

    /// The file of mission `name`: a regular file in the archive directory itself. A
    /// symbolic link is never followed, so nothing outside the directory is served.
    pub fn path(&self, name: &str) -> Option<PathBuf> {
        if !valid_name(name) {
            return None;
        }
        let path = self.dir.join(name);
        let regular = std::fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_file());
        regular.then_some(path)
    }

    /// Every mission, newest first.
    pub fn list(&self) -> Vec<MissionSummary> {
        let mut names: Vec<String> = std::fs::read_dir(&self.dir)
            .map(|entries| {
                entries
                    .flatten()
                    .filter_map(|e| e.file_name().into_string().ok())
                    .filter(|n| valid_name(n))
                    .collect()
            })
            .unwrap_or_default();
        // Names carry their start time, so reverse order is newest first.
        names.sort_unstable_by(|a, b| b.cmp(a));
        names.iter().filter_map(|n| self.summary(n)).collect()
    }

    pub fn summary(&self, name: &str) -> Option<MissionSummary> {
        let path = self.path(name)?;
        let size_bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
        if let Some(current) = self.current().file.as_ref().filter(|c| c.name == name) {
            let stats = current.recorder.stats();
            return Some(MissionSummary {
                name: name.to_owned(),
                started: Some(rfc3339(current.recorder.started_unix_ns)),
                ended: None,
                size_bytes,
                robots: current
                    .robots
                    .iter()
                    .map(|id| id.to_string())
                    .collect::<BTreeSet<_>>()
                    .into_iter()
                    .collect(),
                recording: true,
                messages: stats.written.load(Ordering::Relaxed),
                lost_messages: stats.lost.load(Ordering::Relaxed),
                label: label_of(name).map(str::to_owned),
            });
        }
        let (stats, robots) = summary::read(&path).unwrap_or_default();
        let (started, ended, messages) = match stats {
            Some(stats) => (
                Some(rfc3339(stats.message_start_time)),
                Some(rfc3339(stats.message_end_time)),
                stats.message_count,
            ),
            None => (None, None, 0),
        };
        Some(MissionSummary {
            name: name.to_owned(),
            started,
            ended,
            size_bytes,
            robots: robots.into_iter().collect(),
            recording: false,
            messages,
            lost_messages: 0,
            label: label_of(name).map(str::to_owned),
        })
    }

    /// Whether a new mission file could be created now (the folder exists and takes a
    /// file: a full disk, a lost mount or a removed folder say no).
    pub fn can_create_files(&self) -> std::io::Result<()> {
        tempfile::tempfile_in(&self.dir).map(drop)
    }

    /// Messages written and lost, and their bytes, over every file since start.
    pub fn totals(&self) -> &RecorderStats {
        &self.totals
    }

    /// The size of the file being recorded now, as the file system sees it.
    pub fn current_file_size(&self) -> Option<u64> {
        let name = self.current_name()?;
        std::fs::metadata(self.dir.join(name)).ok().map(|m| m.len())
    }

    /// The estimate of the MCAP writer's index of the file being recorded.
    pub fn current_index_bytes(&self) -> Option<u64> {
        self.current()
            .file
            .as_ref()
            .map(|c| c.recorder.stats().index_bytes.load(Ordering::Relaxed))
    }

    /// The name of the mission being recorded.
    pub fn current_name(&self) -> Option<String> {
        self.current().file.as_ref().map(|c| c.name.clone())
    }
}

/// Finishes `old`; a file that had already failed cannot be finished whole, and that
/// was said when it failed (`Archive::open` repairs it at the next start).
fn finish_whole_or_failed(old: Current) -> Result<(), ArchiveError> {
    let failed = old.recorder.failure().is_some();
    let name = old.name;
    match old.recorder.finish() {
        Err(e) if failed => {
            warn!(file = %name, "the failed mission file is left as it is, without its index ({e}); the station's next start repairs it, as `ground-station recover` does");
            Ok(())
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second station on the same directory took the first one's mission, being
    /// recorded, for a truncated one: it renamed it `.truncated` (the first station
    /// went on writing into that) and put a stale "recovered" copy in its place. The
    /// directory is now held by one archive at a time.
    #[test]
    fn an_archive_directory_in_use_is_refused_and_its_mission_left_alone() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("missions");
        let first = Archive::open(&dir).unwrap();
        let name = first.start_mission(None).unwrap();
        let state = proto::State::default();
        for i in 0..500u64 {
            first.record("r1", Topic::State, i, i, &state);
        }
        let refused = Archive::open(&dir).unwrap_err();
        assert!(
            matches!(&refused, ArchiveError::InUse { dir: d, .. } if *d == dir),
            "{refused:?}"
        );
        let said = refused.to_string();
        assert!(said.contains("in use by another station"), "{said}");
        assert!(
            said.contains(&format!("process {}", std::process::id())),
            "{said}"
        );
        assert!(dir.join(&name).exists());
        assert!(
            !original_of(&dir.join(&name)).exists(),
            "taken for truncated"
        );
        first.stop_mission().unwrap();
        assert!(recover::is_complete(&dir.join(&name)).unwrap());
        drop(first);
        // Once let go, the directory opens again.
        let again = Archive::open(&dir).unwrap();
        assert_eq!(again.list().len(), 1);
    }

    /// An archive in `dir` that splits missions every 40 kB of messages.
    fn split_by_size(dir: &Path) -> Archive {
        let split = Split {
            max_bytes: Some(40_000),
            max_duration: None,
        };
        Archive::open(dir).unwrap().with_split(split)
    }

    /// Records 2000 states of r1: several files of [`split_by_size`].
    fn record_2000_states(archive: &Archive) {
        let state = proto::State::default();
        for i in 0..2000u64 {
            archive.record("r1", Topic::State, 1_000 + i, i, &state);
        }
    }

    #[test]
    fn missions_split_by_size_into_whole_files() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("missions");
        let archive = split_by_size(&dir);
        archive.start_mission(None).unwrap();
        record_2000_states(&archive);
        archive.stop_mission().unwrap();
        let missions = archive.list();
        assert!(missions.len() >= 3, "{} files", missions.len());
        let total: u64 = missions.iter().map(|m| m.messages).sum();
        assert_eq!(total, 2000);
        for m in &missions {
            assert!(
                recover::is_complete(&dir.join(&m.name)).unwrap(),
                "{} not indexed",
                m.name
            );
            assert!(m.name.starts_with("mission-"));
        }
    }

    /// A labelled mission split into files: each carries the label, the next mission
    /// (started without one) none, and a stop forgets it.
    #[test]
    fn every_file_of_a_labelled_mission_carries_its_label() {
        let scratch = tempfile::tempdir().unwrap();
        let archive = split_by_size(&scratch.path().join("missions"));
        let gravel = MissionLabel::parse("gravel-3").unwrap();
        let first = archive.start_mission(Some(gravel)).unwrap();
        assert!(first.ends_with("-gravel-3.mcap"), "{first}");
        record_2000_states(&archive);
        let current = archive.current_name().unwrap();
        assert_eq!(
            archive.summary(&current).unwrap().label.as_deref(),
            Some("gravel-3")
        );
        let unlabelled = archive.start_mission(None).unwrap();
        archive.record("r1", Topic::State, 5_000, 5_000, &proto::State::default());
        archive.stop_mission().unwrap();
        let missions = archive.list();
        assert!(missions.len() >= 4, "{} files", missions.len());
        for m in &missions {
            let expected = (m.name != unlabelled).then_some("gravel-3");
            assert_eq!(m.label.as_deref(), expected, "{}", m.name);
        }
        let labelled: u64 = missions
            .iter()
            .filter(|m| m.label.is_some())
            .map(|m| m.messages)
            .sum();
        assert_eq!(labelled, 2000);
        archive
            .start_mission(Some(MissionLabel::parse("tarmac").unwrap()))
            .unwrap();
        archive.stop_mission().unwrap();
        assert!(archive.stop_mission().unwrap().is_none());
        assert_eq!(archive.current().label, None, "a stop keeps the label");
    }

    #[test]
    fn the_oldest_complete_missions_go_to_keep_the_archive_within_its_size() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("missions");
        let unlimited = Archive::open(&dir).unwrap();
        let state = proto::State::default();
        for _ in 0..4 {
            unlimited.start_mission(None).unwrap();
            for i in 0..200u64 {
                unlimited.record("r1", Topic::State, i, i, &state);
            }
            // Names sort by their start, to the millisecond.
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        unlimited.stop_mission().unwrap();
        let before = unlimited.list();
        assert_eq!(before.len(), 4);
        drop(unlimited);
        let mut by_age: Vec<(String, u64)> = before
            .iter()
            .map(|m| (m.name.clone(), m.size_bytes))
            .collect();
        by_age.sort();
        // Room for the newest two.
        let limit = by_age[2].1 + by_age[3].1;
        let archive = Archive::open(&dir).unwrap().with_size_limit(limit);
        let recording = archive.start_mission(None).unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while archive.missions_deleted() < 2 {
            assert!(std::time::Instant::now() < deadline, "nothing deleted");
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let mut left: Vec<String> = archive.list().into_iter().map(|m| m.name).collect();
        left.sort();
        let mut expected = vec![by_age[2].0.clone(), by_age[3].0.clone(), recording];
        expected.sort();
        assert_eq!(left, expected);
        // A limit below the newest mission alone leaves only the one being recorded.
        archive.stop_mission().unwrap();
        drop(archive);
        let small = Archive::open(&dir).unwrap().with_size_limit(1);
        let last = small.start_mission(None).unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while small.missions_deleted() < 3 {
            assert!(
                std::time::Instant::now() < deadline,
                "{} deleted",
                small.missions_deleted()
            );
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let left: Vec<String> = small.list().into_iter().map(|m| m.name).collect();
        assert_eq!(left, [last]);
    }

    #[test]
    fn a_file_whose_index_reaches_its_budget_is_closed_and_the_mission_goes_on() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("missions");
        // 50 robots a chunk: ~1 kB of index each, so the fourth chunk starts a new file.
        let archive = Archive::open(&dir).unwrap().with_index_budget(3_000);
        archive.start_mission(None).unwrap();
        let state = proto::State::default();
        for round in 0..6u64 {
            for robot in 0..50 {
                archive.record(&format!("r{robot}"), Topic::State, round, round, &state);
            }
            std::thread::sleep(FLUSH_EVERY + FLUSH_EVERY / 2);
        }
        archive.stop_mission().unwrap();
        let missions = archive.list();
        assert!(missions.len() >= 2, "{} file(s)", missions.len());
        let total: u64 = missions.iter().map(|m| m.messages).sum();
        assert_eq!(total, 300, "nothing lost at the split");
        let mut robots = BTreeSet::new();
        for m in &missions {
            assert!(
                recover::is_complete(&dir.join(&m.name)).unwrap(),
                "{}",
                m.name
            );
            assert!(m.messages > 0, "{} is empty", m.name);
            robots.extend(m.robots.iter().cloned());
        }
        assert_eq!(robots.len(), 50);
    }

    #[test]
    fn dates_are_rfc3339_utc() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(1_765_678_530_000_000_000), "2025-12-14T02:15:30Z");
        assert_eq!(rfc3339(951_782_400_000_000_000), "2000-02-29T00:00:00Z");
    }
}
