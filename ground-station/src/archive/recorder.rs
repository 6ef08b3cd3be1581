//! One mission file being written: a writer thread fed by a bounded channel, chunks of at
//! most 256 KiB (zstd), a chunk closed at least every second so that a crash loses at most
//! about a second, and a full index on `finish`.

use super::schema;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::warn;

pub const CHUNK_BYTES: u64 = 256 * 1024;
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// Messages buffered between the station and the writer thread.
pub const QUEUE: usize = 16_384;

/// Which of a robot's channels a message goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    State,
    Events,
    Commands,
}

impl Topic {
    fn name(self, robot_id: &str) -> String {
        match self {
            Topic::State => format!("/robots/{robot_id}/state"),
            Topic::Events => format!("/robots/{robot_id}/events"),
            Topic::Commands => format!("/robots/{robot_id}/commands"),
        }
    }
}

enum Job {
    Write {
        robot_id: String,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: Vec<u8>,
    },
    Finish(mpsc::Sender<Result<(), String>>),
}

impl Job {
    fn write(robot_id: &str, topic: Topic, log_time: u64, publish_time: u64, json: Vec<u8>) -> Job {
        Job::Write {
            robot_id: robot_id.to_owned(),
            topic,
            log_time,
            publish_time,
            json,
        }
    }
}

/// Counters anyone may read.
#[derive(Debug, Default)]
pub struct RecorderStats {
    pub written: AtomicU64,
    pub lost: AtomicU64,
}

/// A mission file being recorded.
#[derive(Debug)]
pub struct Recorder {
    pub path: PathBuf,
    pub started_unix_ns: u64,
    tx: SyncSender<Job>,
    stats: Arc<RecorderStats>,
    thread: Option<JoinHandle<()>>,
}

impl Recorder {
    pub fn create(path: &Path, started_unix_ns: u64) -> Result<Recorder, String> {
        let file =
            File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("vibrobot")
            .create(BufWriter::new(file))
            .map_err(|e| format!("cannot start {}: {e}", path.display()))?;
        let (tx, rx) = mpsc::sync_channel(QUEUE);
        let stats = Arc::new(RecorderStats::default());
        let (s, p) = (stats.clone(), path.to_owned());
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_loop(writer, rx, &s, &p))
            .map_err(|e| format!("cannot start the writer thread: {e}"))?;
        Ok(Recorder {
            path: path.to_owned(),
            started_unix_ns,
            tx,
            stats,
            thread: Some(thread),
        })
    }

    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    /// Queues one message; a full queue loses it (counted, and logged every 1000th).
    pub fn record(
        &self,
        robot_id: &str,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: Vec<u8>,
    ) {
        let job = Job::write(robot_id, topic, log_time, publish_time, json);
        match self.tx.try_send(job) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                let lost = self.stats.lost.fetch_add(1, Ordering::Relaxed) + 1;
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
        robot_id: &str,
        topic: Topic,
        log_time: u64,
        publish_time: u64,
        json: Vec<u8>,
    ) -> bool {
        let job = Job::write(robot_id, topic, log_time, publish_time, json);
        self.tx.send(job).is_ok()
    }

    /// Writes what is queued, the summary and the index, and closes the file.
    pub fn finish(mut self) -> Result<(), String> {
        let (done_tx, done_rx) = mpsc::channel();
        self.tx
            .send(Job::Finish(done_tx))
            .map_err(|_| "the writer thread is gone".to_owned())?;
        let result = done_rx
            .recv()
            .map_err(|_| "the writer thread is gone".to_owned())?;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        result
    }
}

fn write_loop(
    mut writer: mcap::Writer<BufWriter<File>>,
    rx: mpsc::Receiver<Job>,
    stats: &RecorderStats,
    path: &Path,
) {
    let mut channels: BTreeMap<String, [Option<u16>; 3]> = BTreeMap::new();
    let mut schemas: BTreeMap<Topic, u16> = BTreeMap::new();
    let mut sequence: u32 = 0;
    let mut last_flush = Instant::now();
    let mut failed = false;
    loop {
        let job = match rx.recv_timeout(FLUSH_EVERY.saturating_sub(last_flush.elapsed())) {
            Ok(job) => Some(job),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => return,
        };
        match job {
            Some(Job::Write {
                robot_id,
                topic,
                log_time,
                publish_time,
                json,
            }) => {
                if failed {
                    stats.lost.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
                let result =
                    channel_for(&mut writer, &mut channels, &mut schemas, &robot_id, topic)
                        .and_then(|channel_id| {
                            sequence = sequence.wrapping_add(1);
                            writer
                                .write_to_known_channel(
                                    &MessageHeader {
                                        channel_id,
                                        sequence,
                                        log_time,
                                        publish_time,
                                    },
                                    &json,
                                )
                                .map_err(|e| e.to_string())
                        });
                match result {
                    Ok(()) => {
                        stats.written.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        warn!(file = %path.display(), "archive write failed, recording stops: {e}");
                        stats.lost.fetch_add(1, Ordering::Relaxed);
                        failed = true;
                    }
                }
            }
            Some(Job::Finish(done)) => {
                let result = writer.finish().map(|_| ()).map_err(|e| e.to_string());
                let _ = done.send(result);
                return;
            }
            None => {}
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            last_flush = Instant::now();
            if !failed {
                if let Err(e) = writer.flush() {
                    warn!(file = %path.display(), "archive flush failed: {e}");
                }
            }
        }
    }
}

fn channel_for(
    writer: &mut mcap::Writer<BufWriter<File>>,
    channels: &mut BTreeMap<String, [Option<u16>; 3]>,
    schemas: &mut BTreeMap<Topic, u16>,
    robot_id: &str,
    topic: Topic,
) -> Result<u16, String> {
    // Looked up by &str: no allocation per message.
    if let Some(id) = channels.get(robot_id).and_then(|ids| ids[topic as usize]) {
        return Ok(id);
    }
    let schema_id = match schemas.get(&topic) {
        Some(&id) => id,
        None => {
            let (name, data) = match topic {
                Topic::State => ("vibrobot.State", schema::state_schema()),
                Topic::Events => ("foxglove.Log", schema::foxglove_log_schema()),
                Topic::Commands => ("vibrobot.CommandRecord", schema::command_schema()),
            };
            let id = writer
                .add_schema(name, "jsonschema", &data)
                .map_err(|e| e.to_string())?;
            schemas.insert(topic, id);
            id
        }
    };
    let mut metadata = BTreeMap::new();
    metadata.insert("robot_id".to_owned(), robot_id.to_owned());
    let id = writer
        .add_channel(schema_id, &topic.name(robot_id), "json", &metadata)
        .map_err(|e| e.to_string())?;
    channels.entry(robot_id.to_owned()).or_default()[topic as usize] = Some(id);
    Ok(id)
}
