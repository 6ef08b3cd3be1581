//! A mission replayed straight from its file (the `replay` command's and the station's
//! replays), not held in memory: a file may hold millions of messages, and a replay
//! plays as soon as it has read the first. A seek back reads the file again from its
//! start (the file it opened, even if deleted since), so a timeline is played on a
//! thread that may wait for the disk.
//!
//! A mission file is written in the order its messages arrived; the few that arrived
//! out of time order (a command archived after the states beside it) are put back in
//! order within [`REORDER_WINDOW_NS`] of the file read ahead.

use super::mission_file::MissionFile;
use super::replay::{Decoder, Ending, ReplayMessage, Source, Timeline};
use super::ArchiveError;
use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::fs::File;
use std::path::{Path, PathBuf};

/// How much mission time is read ahead of the message played, to put messages that
/// arrived out of order back in time order.
pub const REORDER_WINDOW_NS: u64 = 1_000_000_000;

/// At most this many messages are read ahead, whatever their times: a fleet's second
/// of states is 50,000.
pub const MAX_AHEAD: usize = 200_000;

/// A mission file's states and events (of one robot, if asked) read as they are played.
pub struct Streamed {
    path: PathBuf,
    /// The file opened, read again from its start by a seek back: its name may be gone.
    opened: File,
    robot: Option<String>,
    source: Source,
    decoder: Decoder,
    ends_whole: bool,
    /// Read and not yet played, earliest first.
    ahead: BinaryHeap<Reverse<Ahead>>,
    /// The latest time read, and how many have been read (to keep arrival order among
    /// equal times).
    read_to_ns: u64,
    read: u64,
    source_ended: bool,
    current: Option<ReplayMessage>,
    /// At most this many read ahead.
    max_ahead: usize,
    /// While seeking: messages before this offset are passed over undecoded (decoding
    /// a state's JSON is most of the cost of reading past it).
    skip_below_ns: u64,
    /// The offset the cursor was last sought to (the file's start once opened), until
    /// it moves on: the same seek again is then nothing to do.
    sought: Option<u64>,
    error: Option<ArchiveError>,
}

impl std::fmt::Debug for Streamed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Streamed")
            .field("path", &self.path)
            .field("robot", &self.robot)
            .field("ahead", &self.ahead.len())
            .finish_non_exhaustive()
    }
}

/// A message read ahead, ordered by time, then by when it was read.
struct Ahead {
    offset_ns: u64,
    read: u64,
    message: ReplayMessage,
}

impl PartialEq for Ahead {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Ahead {}

impl PartialOrd for Ahead {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ahead {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.offset_ns, self.read).cmp(&(other.offset_ns, other.read))
    }
}

impl Streamed {
    /// Opens `path` and reads up to its first message: a file that is no mission, holds
    /// nothing to replay or is damaged before its first is an error now, not once
    /// playing.
    pub fn open(path: &Path, robot: Option<&str>) -> Result<Streamed, ArchiveError> {
        Streamed::open_reading_ahead(path, robot, MAX_AHEAD)
    }

    /// [`Streamed::open`], reading at most `max_ahead` messages ahead (the station's
    /// replays take less than the command: sixteen may run at once).
    pub fn open_reading_ahead(
        path: &Path,
        robot: Option<&str>,
        max_ahead: usize,
    ) -> Result<Streamed, ArchiveError> {
        let (source, ends_whole, opened) = open_source(path, None)?;
        let mut streamed = Streamed {
            path: path.to_owned(),
            opened,
            robot: robot.map(str::to_owned),
            source,
            decoder: Decoder::new(robot),
            ends_whole,
            ahead: BinaryHeap::new(),
            read_to_ns: 0,
            read: 0,
            source_ended: false,
            current: None,
            max_ahead: max_ahead.max(1),
            skip_below_ns: 0,
            sought: Some(0),
            error: None,
        };
        if streamed.current().is_none() {
            return Err(streamed
                .error
                .take()
                .unwrap_or_else(|| ArchiveError::Empty {
                    path: path.to_owned(),
                    robot: robot.map(str::to_owned),
                }));
        }
        Ok(streamed)
    }

    /// Whether the file ended like a complete one when opened (one being recorded, or
    /// cut short by a crash, does not: it plays what it holds).
    pub fn ends_whole(&self) -> bool {
        self.ends_whole
    }

    /// The mission's length as its summary gives it (a file being recorded has none yet):
    /// from its first message to its last, whatever their topics.
    pub fn summarised_span(&self) -> Option<std::time::Duration> {
        let (statistics, _) = super::summary::read(&self.path)?;
        let statistics = statistics?;
        Some(std::time::Duration::from_nanos(
            statistics
                .message_end_time
                .saturating_sub(statistics.message_start_time),
        ))
    }

    /// The latest time read so far: after a seek past the end, how long the mission is.
    pub fn read_to(&self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.read_to_ns)
    }

    /// What ended the replay early, if the file could not be read on.
    pub fn take_error(&mut self) -> Option<ArchiveError> {
        self.error.take()
    }

    /// Reads on until the earliest message read ahead is a window older than the
    /// latest, or the file ends.
    fn read_ahead(&mut self) {
        while !self.source_ended && self.ahead.len() < self.max_ahead {
            if let Some(Reverse(earliest)) = self.ahead.peek() {
                if self.read_to_ns.saturating_sub(earliest.offset_ns) >= REORDER_WINDOW_NS {
                    return;
                }
            }
            match self.source.next(&self.path) {
                None => self.source_ended = true,
                Some(Err(e)) => {
                    self.error = Some(e);
                    self.source_ended = true;
                }
                Some(Ok(message)) => {
                    if let Some(offset) = self.decoder.offset_once_started(&message) {
                        if offset < self.skip_below_ns {
                            self.read_to_ns = self.read_to_ns.max(offset);
                            continue;
                        }
                    }
                    if let Some(message) = self.decoder.decode(&message) {
                        self.read_to_ns = self.read_to_ns.max(message.offset_ns);
                        self.read += 1;
                        self.ahead.push(Reverse(Ahead {
                            offset_ns: message.offset_ns,
                            read: self.read,
                            message,
                        }));
                    }
                }
            }
        }
    }
}

impl Streamed {
    /// The cursor on from here to the first message at or after `offset_ns`.
    fn skip_to(&mut self, offset_ns: u64) {
        self.skip_below_ns = offset_ns;
        while self.current().is_some_and(|m| m.offset_ns < offset_ns) {
            self.advance();
        }
        self.skip_below_ns = 0;
        self.sought = Some(offset_ns);
    }
}

/// The file to read, and a handle to it to read it again from.
fn open_source(path: &Path, opened: Option<&File>) -> Result<(Source, bool, File), ArchiveError> {
    let file = match opened {
        Some(opened) => MissionFile::reopen(opened, path)?,
        None => MissionFile::open(path)?,
    };
    let handle = file
        .file()
        .try_clone()
        .map_err(|e| ArchiveError::io("read", path, e))?;
    let ends_whole = file.ends_whole();
    let ending = if ends_whole {
        Ending::Complete
    } else {
        Ending::Recording
    };
    Ok((Source::new(file, ending), ends_whole, handle))
}

impl Timeline for Streamed {
    fn current(&mut self) -> Option<&ReplayMessage> {
        if self.current.is_none() {
            self.read_ahead();
            self.current = self.ahead.pop().map(|Reverse(ahead)| ahead.message);
        }
        self.current.as_ref()
    }

    fn advance(&mut self) {
        self.current = None;
        self.sought = None;
    }

    /// On from here when `offset_ns` is ahead of the cursor; else from the file's start
    /// again (the file opened, whatever has become of its name; its end, if it can no
    /// longer be read), then on to `offset_ns`.
    fn seek(&mut self, offset_ns: u64) {
        if self.sought == Some(offset_ns) {
            return;
        }
        if self.current().is_some_and(|m| m.offset_ns <= offset_ns) {
            self.skip_to(offset_ns);
            return;
        }
        if self.error.is_some() {
            // It could not be read on: what follows would end there again.
            self.current = None;
            self.ahead.clear();
            return;
        }
        match open_source(&self.path, Some(&self.opened)) {
            Ok((source, ends_whole, opened)) => {
                self.source = source;
                self.ends_whole = ends_whole;
                self.opened = opened;
                self.source_ended = false;
            }
            Err(e) => {
                self.error = Some(e);
                self.source_ended = true;
            }
        }
        self.decoder = Decoder::new(self.robot.as_deref());
        self.ahead.clear();
        self.read_to_ns = 0;
        self.current = None;
        self.skip_to(offset_ns);
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::replay::{load, Loaded};
    use super::super::{Recorder, Topic};
    use super::*;
    use std::sync::Arc;

    /// The (robot, offset ms) of everything `timeline` plays from where it is.
    pub(in crate::archive) fn played(timeline: &mut impl Timeline) -> Vec<(String, u64)> {
        let mut out = Vec::new();
        while let Some(m) = timeline.current() {
            out.push((m.robot_id.to_string(), m.offset_ns / 1_000_000));
            timeline.advance();
        }
        out
    }

    /// A small mission whose states arrived a little out of time order.
    pub(in crate::archive) fn mission(dir: &Path) -> PathBuf {
        let path = dir.join("m.mcap");
        let recorder = Recorder::create(&path, 0, Arc::default()).unwrap();
        let state = serde_json::to_vec(&proto::State::default()).unwrap();
        // Receive times in ms, a few out of order, as the archive takes them in.
        let arrivals = [
            ("r1", 0),
            ("r2", 10),
            ("r1", 20),
            ("r2", 5),
            ("r1", 40),
            ("r2", 30),
            ("r1", 60),
        ];
        for (robot, ms) in arrivals {
            let ns = ms * 1_000_000;
            assert!(recorder.record_waiting(robot, Topic::State, ns, ns, state.clone()));
        }
        recorder
            .record_waiting("r1", Topic::Commands, 1, 1, b"{}".to_vec())
            .then_some(())
            .unwrap();
        recorder.finish().unwrap();
        path
    }

    #[test]
    fn a_streamed_mission_plays_what_a_loaded_one_does_in_the_same_order() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        for robot in [None, Some("r2")] {
            let loaded = load(&path, robot, usize::MAX, Ending::Complete).unwrap();
            let mut streamed = Streamed::open(&path, robot).unwrap();
            assert!(streamed.ends_whole());
            let want = played(&mut Loaded::new(&loaded));
            assert_eq!(played(&mut streamed), want, "{robot:?}");
            assert!(streamed.take_error().is_none());
            // A seek goes back to the start and on to the offset; the same again, with
            // the cursor not moved, is where it is.
            streamed.seek(25_000_000);
            streamed.seek(25_000_000);
            let from_25: Vec<_> = want.iter().filter(|(_, ms)| *ms >= 25).cloned().collect();
            assert_eq!(played(&mut streamed), from_25, "{robot:?}");
            // Ahead of the cursor it reads on; behind it, from the start again.
            let mut forth = Streamed::open(&path, robot).unwrap();
            forth.seek(15_000_000);
            forth.seek(35_000_000);
            let from_35: Vec<_> = want.iter().filter(|(_, ms)| *ms >= 35).cloned().collect();
            assert_eq!(played(&mut forth), from_35, "{robot:?}");
            forth.seek(15_000_000);
            let from_15: Vec<_> = want.iter().filter(|(_, ms)| *ms >= 15).cloned().collect();
            assert_eq!(played(&mut forth), from_15, "{robot:?}");
        }
        // Back to the start once played: all again.
        let mut again = Streamed::open(&path, None).unwrap();
        let once = played(&mut again);
        again.seek(0);
        assert_eq!(played(&mut again), once);
        let times: Vec<u64> = played(&mut Streamed::open(&path, None).unwrap())
            .into_iter()
            .map(|(_, ms)| ms)
            .collect();
        assert_eq!(times, [0, 5, 10, 20, 30, 40, 60]);
    }

    #[test]
    fn a_seek_back_plays_a_file_deleted_while_it_played() {
        // `--archive-max-gb` (or anyone) may delete a mission a replay is playing: the
        // replay keeps its file, and a seek back reads it from its start again.
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        let mut streamed = Streamed::open(&path, None).unwrap();
        let all = played(&mut streamed);
        std::fs::remove_file(&path).unwrap();
        streamed.seek(0);
        assert_eq!(played(&mut streamed), all);
        assert!(streamed.take_error().is_none());
    }

    #[test]
    fn nothing_to_replay_is_an_error_when_opened() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        let error = Streamed::open(&path, Some("r9")).unwrap_err();
        assert!(matches!(error, ArchiveError::Empty { .. }), "{error:?}");
        let not_mcap = scratch.path().join("not.mcap");
        std::fs::write(&not_mcap, b"hello").unwrap();
        let error = Streamed::open(&not_mcap, None).unwrap_err();
        assert!(matches!(error, ArchiveError::NotMcap(_)), "{error:?}");
    }
}
