//! One mission file being written: a writer thread fed by a bounded batch queue, chunks
//! of at most 4 MiB (zstd), a chunk closed and written out at least every 100 ms so
//! that a crash (SIGKILL, power cut after the OS wrote it) loses at most about 0.1 s,
//! and a full index on `finish`.

use super::error::ArchiveError;
use super::index_budget::ChunkIndexBudget;
use super::position::Positioned;
use super::schema;
use crate::batch_queue::{BatchQueue, PushError};
use bytes::Bytes;
use foldhash::HashMap;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::warn;

/// At most this much message data per chunk. Chunks close every [`FLUSH_EVERY`] anyway;
/// a large bound keeps a busy fleet's chunks whole between flushes, and every chunk
/// writes one message index per channel in it (a thousand robots: a thousand indexes).
pub const CHUNK_BYTES: u64 = 4 * 1024 * 1024;
pub const FLUSH_EVERY: Duration = Duration::from_millis(100);
/// Messages buffered between the station and the writer thread: 1.3 s of a 1000-robot
/// fleet, as much as the ingest queue before it.
pub const QUEUE: usize = 65_536;
/// Places beyond [`QUEUE`] for events, command records and markers: a writer behind on
/// states must not lose what happened to a robot or what it was told (bounded too).
pub const RESERVE: usize = 8192;
/// How long the writer lets the queue fill after a batch: at 50,000 messages a second
/// 500 of them, far from `QUEUE`.
const GATHER: Duration = Duration::from_millis(10);

/// The file as the MCAP writer sees it: buffered, and knowing its position without
/// asking the kernel (`position.rs`).
type ArchiveFile = Positioned<BufWriter<File>>;

/// Which of a robot's channels a message goes to, or the mission's own markers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    State,
    Events,
    Commands,
    /// `/markers`: the operators' marks in the mission, of no robot (its id is "").
    Markers,
    /// `/robots/{id}/info`: what the robot said about itself (`RobotInfo`) when it came
    /// online, and again at the start of each file while it stays.
    Info,
}

/// How many topics there are: a robot's channel ids, one place each.
const TOPICS: usize = 5;

/// The markers' channel.
pub const MARKERS_TOPIC: &str = "/markers";

impl Topic {
    /// The channel's topic: `/robots/{id}/state|events|commands`, or `/markers`
    /// (interfaces §5).
    pub fn name(self, robot_id: &str) -> String {
        match self {
            Topic::Markers => MARKERS_TOPIC.to_owned(),
            _ => format!("/robots/{robot_id}/{}", self.suffix()),
        }
    }

    fn suffix(self) -> &'static str {
        match self {
            Topic::State => "state",
            Topic::Events => "events",
            Topic::Commands => "commands",
            Topic::Markers => "markers",
            Topic::Info => "info",
        }
    }

    /// The robot and channel of a topic `name` made (`""` for the markers); `None` for
    /// any other topic.
    pub fn parse(topic: &str) -> Option<(&str, Topic)> {
        if topic == MARKERS_TOPIC {
            return Some(("", Topic::Markers));
        }
        let (robot, suffix) = topic.strip_prefix("/robots/")?.split_once('/')?;
        let kind = [Topic::State, Topic::Events, Topic::Commands, Topic::Info]
            .into_iter()
            .find(|t| t.suffix() == suffix)?;
        Some((robot, kind))
    }
}

#[derive(Debug)]
struct Job {
    /// Shared with the fleet's frames: no copy per message.
    robot_id: Arc<str>,
    topic: Topic,
    log_time: u64,
    publish_time: u64,
    json: Bytes,
}

impl Job {
    fn new(
        robot_id: impl Into<Arc<str>>,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: impl Into<Bytes>,
    ) -> Job {
        Job {
            robot_id: robot_id.into(),
            topic,
            log_time,
            publish_time,
            json: json.into(),
        }
    }
}

/// Queues `job` without waiting: states while the queue has room, the rarer topics
/// into [`RESERVE`] places more.
fn enqueue(queue: &BatchQueue<Job>, job: Job) -> Result<(), PushError<Job>> {
    match job.topic {
        Topic::State => queue.push(job, false),
        Topic::Events | Topic::Commands | Topic::Markers | Topic::Info => {
            queue.push_beyond(job, RESERVE)
        }
    }
}

/// Counters anyone may read: of one file, or of every file of a station (its totals).
#[derive(Debug, Default)]
pub struct RecorderStats {
    pub written: AtomicU64,
    pub lost: AtomicU64,
    /// Message bytes written (before compression).
    pub bytes: AtomicU64,
    /// What the MCAP writer holds in memory for this file's summary until it closes
    /// (`ChunkIndexBudget`); the file's own counter only.
    pub index_bytes: AtomicU64,
    /// Why the file stopped being written (a full disk, say), with the system's cause;
    /// the file's own only. Once set, the writer writes nothing more.
    pub failure: std::sync::OnceLock<String>,
}

impl RecorderStats {
    fn count_written(&self, bytes: usize) {
        self.written.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes as u64, Ordering::Relaxed);
    }

    fn count_lost(&self) -> u64 {
        self.lost.fetch_add(1, Ordering::Relaxed) + 1
    }
}

/// A file's counters and the station's totals, counted together.
#[derive(Debug, Clone)]
struct Counters {
    file: Arc<RecorderStats>,
    totals: Arc<RecorderStats>,
}

impl Counters {
    fn written(&self, bytes: usize) {
        self.file.count_written(bytes);
        self.totals.count_written(bytes);
    }

    fn lost(&self) -> u64 {
        self.totals.count_lost();
        self.file.count_lost()
    }
}

/// A mission file being recorded.
#[derive(Debug)]
pub struct Recorder {
    pub path: PathBuf,
    pub started_unix_ns: u64,
    queue: Arc<BatchQueue<Job>>,
    counters: Counters,
    thread: Option<JoinHandle<Result<(), ArchiveError>>>,
}

impl Recorder {
    /// Starts `path`; `totals` also counts what this file writes and loses.
    pub fn create(
        path: &Path,
        started_unix_ns: u64,
        totals: Arc<RecorderStats>,
    ) -> Result<Recorder, ArchiveError> {
        let file = File::create(path).map_err(|e| ArchiveError::io("create", path, e))?;
        let file = Positioned::new(BufWriter::new(file))
            .map_err(|e| ArchiveError::io("start", path, e))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1 on this thread: telemetry JSON compresses about as well as at the
            // default level 3 for half the CPU, and zstd's helper threads would compete
            // with ingest for the station's cores (measured in docs/benchmarks.md).
            .compression_level(1)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("vibrobot")
            .create(file)
            .map_err(|e| ArchiveError::mcap(path, e))?;
        let queue = Arc::new(BatchQueue::new(QUEUE));
        let counters = Counters {
            file: Arc::default(),
            totals,
        };
        let (q, c, p) = (queue.clone(), counters.clone(), path.to_owned());
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_loop(writer, &q, &c, &p))
            .map_err(ArchiveError::Spawn)?;
        Ok(Recorder {
            path: path.to_owned(),
            started_unix_ns,
            queue,
            counters,
            thread: Some(thread),
        })
    }

    /// This file's counters.
    pub fn stats(&self) -> &RecorderStats {
        &self.counters.file
    }

    /// Why this file stopped being written, if it did.
    pub fn failure(&self) -> Option<&str> {
        self.counters.file.failure.get().map(String::as_str)
    }

    /// Queues one message; a full queue loses it (counted, and logged every 1000th).
    pub fn record(
        &self,
        robot_id: impl Into<Arc<str>>,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: impl Into<Bytes>,
    ) {
        let job = Job::new(robot_id, topic, log_time, publish_time, json);
        match enqueue(&self.queue, job) {
            Ok(()) => {}
            Err(PushError::Full(_)) | Err(PushError::Closed(_)) => {
                let lost = self.counters.lost();
                if lost == 1 || lost % 1000 == 0 {
                    warn!(file = %self.path.display(), "archive cannot keep up: {lost} message(s) lost");
                }
            }
        }
    }

    /// Queues one message, waiting while the queue is full (for tools that must not
    /// lose anything and may be slowed down, such as importers and benchmarks).
    pub fn record_waiting(
        &self,
        robot_id: impl Into<Arc<str>>,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: impl Into<Bytes>,
    ) -> bool {
        let job = Job::new(robot_id, topic, log_time, publish_time, json);
        self.queue.push(job, true).is_ok()
    }

    /// Writes what is queued, the summary and the index, and closes the file.
    pub fn finish(mut self) -> Result<(), ArchiveError> {
        self.queue.close();
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(ArchiveError::WriterThread("panicked")),
            None => Err(ArchiveError::WriterThread("is gone")),
        }
    }
}

impl Drop for Recorder {
    /// A recorder dropped without `finish` still ends its thread, which writes what was
    /// queued and the index.
    fn drop(&mut self) {
        self.queue.close();
    }
}

fn write_loop(
    mut writer: mcap::Writer<ArchiveFile>,
    queue: &BatchQueue<Job>,
    counters: &Counters,
    path: &Path,
) -> Result<(), ArchiveError> {
    let mut channels: HashMap<Arc<str>, [Option<u16>; TOPICS]> = HashMap::default();
    let mut schemas: BTreeMap<&'static str, u16> = BTreeMap::new();
    let mut sequence: u32 = 0;
    let mut index = ChunkIndexBudget::new();
    let mut last_flush = Instant::now();
    let mut failed = false;
    let mut batch = Vec::new();
    while queue.take(&mut batch, FLUSH_EVERY.saturating_sub(last_flush.elapsed())) {
        let busy = !batch.is_empty();
        for job in batch.drain(..) {
            if failed {
                counters.lost();
                continue;
            }
            let result = channel_for(&mut writer, &mut channels, &mut schemas, &job).and_then(
                |channel_id| {
                    sequence = sequence.wrapping_add(1);
                    writer
                        .write_to_known_channel(
                            &MessageHeader {
                                channel_id,
                                sequence,
                                log_time: job.log_time,
                                publish_time: job.publish_time,
                            },
                            &job.json,
                        )
                        .map(|()| channel_id)
                },
            );
            match result {
                Ok(channel_id) => {
                    index.message(channel_id, job.json.len());
                    counters.written(job.json.len());
                }
                Err(e) => {
                    fail(counters, path, "write", &e);
                    counters.lost();
                    failed = true;
                }
            }
        }
        if busy {
            // Let the next batch gather: a writer woken for every message costs the
            // ingest thread a wake-up each (50,000 a second for a thousand robots).
            std::thread::sleep(GATHER);
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            last_flush = Instant::now();
            if !failed {
                if let Err(e) = writer.flush() {
                    // The writer takes nothing more after a failed write.
                    fail(counters, path, "flush", &e);
                    failed = true;
                }
                index.chunk_closed();
                counters
                    .file
                    .index_bytes
                    .store(index.kept_bytes, Ordering::Relaxed);
            }
        }
    }
    // The open chunk is closed by `finish`, and its index written with the others.
    index.chunk_closed();
    counters
        .file
        .index_bytes
        .store(index.kept_bytes, Ordering::Relaxed);
    writer
        .finish()
        .map(|_| ())
        .map_err(|e| ArchiveError::mcap(path, e))
}

/// Records why the file stopped (said once: the archive tries a new file later).
fn fail(counters: &Counters, path: &Path, doing: &str, error: &mcap::McapError) {
    let reason = with_causes(error);
    warn!(file = %path.display(), "archive {doing} failed, this file takes nothing more: {reason}");
    let _ = counters.file.failure.set(reason);
}

/// `error` and what caused it: the MCAP writer's "I/O error from writing" alone does not
/// say "No space left on device".
fn with_causes(error: &dyn std::error::Error) -> String {
    let mut said = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        said.push_str(": ");
        said.push_str(&e.to_string());
        cause = e.source();
    }
    said
}

fn channel_for(
    writer: &mut mcap::Writer<ArchiveFile>,
    channels: &mut HashMap<Arc<str>, [Option<u16>; TOPICS]>,
    schemas: &mut BTreeMap<&'static str, u16>,
    job: &Job,
) -> Result<u16, mcap::McapError> {
    let (robot_id, topic) = (&*job.robot_id, job.topic);
    // Looked up by &str: no allocation per message.
    if let Some(id) = channels.get(robot_id).and_then(|ids| ids[topic as usize]) {
        return Ok(id);
    }
    let (name, data): (&'static str, fn() -> Vec<u8>) = match topic {
        Topic::State => ("vibrobot.State", schema::state_schema),
        Topic::Events | Topic::Markers => ("foxglove.Log", schema::foxglove_log_schema),
        Topic::Commands => ("vibrobot.CommandRecord", schema::command_schema),
        Topic::Info => ("vibrobot.RobotInfo", schema::robot_info_schema),
    };
    // One schema record per schema, whichever channels share it.
    let schema_id = match schemas.get(name) {
        Some(&id) => id,
        None => {
            let id = writer.add_schema(name, "jsonschema", &data())?;
            schemas.insert(name, id);
            id
        }
    };
    let mut metadata = BTreeMap::new();
    if topic != Topic::Markers {
        metadata.insert("robot_id".to_owned(), robot_id.to_owned());
    }
    let id = writer.add_channel(schema_id, &topic.name(robot_id), "json", &metadata)?;
    channels.entry(job.robot_id.clone()).or_default()[topic as usize] = Some(id);
    Ok(id)
}

#[cfg(test)]
mod topic_tests {
    use super::Topic;

    #[test]
    fn topic_names_parse_back() {
        for topic in [Topic::State, Topic::Events, Topic::Commands, Topic::Info] {
            assert_eq!(Topic::parse(&topic.name("r1")), Some(("r1", topic)));
        }
        assert_eq!(
            Topic::parse(&Topic::Markers.name("")),
            Some(("", Topic::Markers))
        );
        assert_eq!(Topic::parse("/robots/r1/other"), None);
        assert_eq!(Topic::parse("/elsewhere/r1/state"), None);
    }
}

#[cfg(test)]
mod index_tests {
    use super::*;

    #[test]
    fn a_writer_behind_on_states_still_takes_events_commands_and_markers() {
        let queue = BatchQueue::new(2);
        let job = |topic| Job::new("r1", topic, 1, 1, "{}");
        for _ in 0..2 {
            enqueue(&queue, job(Topic::State)).unwrap();
        }
        assert!(matches!(
            enqueue(&queue, job(Topic::State)),
            Err(PushError::Full(_))
        ));
        for topic in [Topic::Events, Topic::Commands, Topic::Markers] {
            enqueue(&queue, job(topic)).unwrap();
        }
        for _ in 3..RESERVE {
            enqueue(&queue, job(Topic::Events)).unwrap();
        }
        assert!(
            matches!(enqueue(&queue, job(Topic::Events)), Err(PushError::Full(_))),
            "the reserve is bounded"
        );
    }

    #[test]
    fn the_index_estimate_is_what_the_writer_kept_for_the_summary() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("m.mcap");
        let recorder = Recorder::create(&path, 0, Arc::default()).unwrap();
        let stats = recorder.counters.file.clone();
        let robots: Vec<Arc<str>> = (0..40).map(|i| format!("r{i}").into()).collect();
        // Rounds a flush apart: one chunk each, a few robots' events in some.
        for round in 0..4u64 {
            for (i, robot) in robots.iter().enumerate() {
                recorder.record(robot.clone(), Topic::State, round, round, "{}");
                if i % 7 == round as usize {
                    recorder.record(robot.clone(), Topic::Events, round, round, "{}");
                }
            }
            std::thread::sleep(FLUSH_EVERY + FLUSH_EVERY / 2);
        }
        recorder.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() >= 4,
            "{}",
            summary.chunk_indexes.len()
        );
        let kept: u64 = summary
            .chunk_indexes
            .iter()
            .map(|c| ChunkIndexBudget::bytes_of_chunk(c.message_index_offsets.len() as u64))
            .sum();
        assert_eq!(stats.index_bytes.load(Ordering::Relaxed), kept);
    }
}
