//! A complete mission replayed through its chunk index: a seek, back or ahead, reads
//! only the chunks at and after the offset instead of the file from its start. The
//! index puts the messages in time order itself. A file without its summary (being
//! recorded, or cut short) plays streamed ([`super::replay_stream`]).

use super::replay::{Decoder, ReplayMessage, Timeline};
use super::replay_stream::Streamed;
use super::{ArchiveError, Topic};
use mcap::sans_io::indexed_reader::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder,
};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use std::borrow::Cow;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use tracing::info;

/// The largest summary section a replay reads (its chunk indexes are held while it
/// plays): twice the index a station writes into one file at most
/// (`INDEX_BUDGET_BYTES`); a larger one, another writer's, plays streamed.
pub const MAX_SUMMARY_BYTES: u64 = 2 * super::INDEX_BUDGET_BYTES;

/// A complete mission's states and events (of one robot, if asked), read chunk by chunk
/// through the file's index.
pub struct Indexed {
    path: PathBuf,
    file: File,
    file_len: u64,
    summary: mcap::Summary,
    robot: Option<String>,
    /// The log time of the first message replayed: offsets count from it.
    first_log_time: u64,
    /// The last message's offset: how long the mission is.
    span_ns: u64,
    reader: IndexedReader,
    decoder: Decoder,
    chunk: Vec<u8>,
    current: Option<ReplayMessage>,
    error: Option<ArchiveError>,
}

impl std::fmt::Debug for Indexed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Indexed")
            .field("path", &self.path)
            .field("robot", &self.robot)
            .finish_non_exhaustive()
    }
}

impl Indexed {
    /// `path` through its index; `Ok(None)` when it has none to go by (no summary, or
    /// no chunk index), for it to be streamed instead.
    pub fn open(path: &Path, robot: Option<&str>) -> Result<Option<Indexed>, ArchiveError> {
        Indexed::open_within(path, robot, MAX_SUMMARY_BYTES)
    }

    /// [`Indexed::open`], streamed instead when the summary is over `max_summary_bytes`.
    fn open_within(
        path: &Path,
        robot: Option<&str>,
        max_summary_bytes: u64,
    ) -> Result<Option<Indexed>, ArchiveError> {
        let mut file = File::open(path).map_err(|e| ArchiveError::io("read", path, e))?;
        let read_error = |e| ArchiveError::io("read", path, e);
        let file_len = file.metadata().map_err(read_error)?.len();
        match summary_bytes(&mut file, file_len).map_err(read_error)? {
            Some(bytes) if bytes <= max_summary_bytes => {}
            Some(bytes) => {
                info!(
                    file = %path.display(),
                    summary_bytes = bytes,
                    "replayed streamed: its index is larger than a replay may hold ({max_summary_bytes} bytes)"
                );
                return Ok(None);
            }
            None => return Ok(None),
        }
        let Some(mut summary) = read_summary(&mut file, path)? else {
            return Ok(None);
        };
        keep_only_the_channels_asked_for(&mut summary, robot);
        let (Some(stats), false) = (&summary.stats, summary.chunk_indexes.is_empty()) else {
            return Ok(None);
        };
        let end_time = stats.message_end_time;
        // In the file's order first, as the streamed and loaded timelines count their
        // offsets from the first message in the file.
        let reader = new_reader(&summary, robot, 0, ReadOrder::File, path)?;
        let mut indexed = Indexed {
            path: path.to_owned(),
            file,
            file_len,
            summary,
            robot: robot.map(str::to_owned),
            first_log_time: 0,
            span_ns: 0,
            reader,
            decoder: Decoder::new(robot),
            chunk: Vec::new(),
            current: None,
            error: None,
        };
        // The first message replayed sets where offsets count from.
        let found = indexed.current().is_some();
        match indexed.decoder.start().filter(|_| found) {
            Some(first) => {
                indexed.first_log_time = first;
                indexed.span_ns = end_time.saturating_sub(first);
                // And from there in time order.
                indexed.seek(0);
                Ok(Some(indexed))
            }
            _ => Err(indexed.error.take().unwrap_or_else(|| ArchiveError::Empty {
                path: path.to_owned(),
                robot: robot.map(str::to_owned),
            })),
        }
    }

    /// How long the mission is, to its last message of any topic.
    pub fn span(&self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.span_ns)
    }

    /// What ended the replay early, if the file could not be read on.
    pub fn take_error(&mut self) -> Option<ArchiveError> {
        self.error.take()
    }

    /// The next message replayed, reading chunks as the index asks for them.
    fn next_message(&mut self) -> Option<ReplayMessage> {
        loop {
            let event = match self.reader.next_event()? {
                Ok(event) => event,
                Err(e) => {
                    self.error = Some(ArchiveError::mcap(&self.path, e));
                    return None;
                }
            };
            match event {
                IndexedReadEvent::ReadChunkRequest { offset, length } => {
                    // Checked before the buffer is made: a summary may claim anything.
                    if offset.saturating_add(length as u64) > self.file_len {
                        let past_the_end = mcap::McapError::BadChunkStartOffset(offset);
                        self.error = Some(ArchiveError::mcap(&self.path, past_the_end));
                        return None;
                    }
                    self.chunk.resize(length, 0);
                    let read = self
                        .file
                        .seek(SeekFrom::Start(offset))
                        .and_then(|_| self.file.read_exact(&mut self.chunk));
                    if let Err(e) = read {
                        self.error = Some(ArchiveError::io("read", &self.path, e));
                        return None;
                    }
                    if let Err(e) = self.reader.insert_chunk_record_data(offset, &self.chunk) {
                        self.error = Some(ArchiveError::mcap(&self.path, e));
                        return None;
                    }
                }
                IndexedReadEvent::Message { header, data } => {
                    let Some(channel) = self.summary.channels.get(&header.channel_id) else {
                        continue;
                    };
                    let message = mcap::Message {
                        channel: channel.clone(),
                        sequence: header.sequence,
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: Cow::Borrowed(data),
                    };
                    if let Some(replayed) = self.decoder.decode(&message) {
                        return Some(replayed);
                    }
                }
            }
        }
    }
}

impl Timeline for Indexed {
    fn current(&mut self) -> Option<&ReplayMessage> {
        if self.current.is_none() {
            self.current = self.next_message();
        }
        self.current.as_ref()
    }

    fn advance(&mut self) {
        self.current = None;
    }

    /// A new reader over the chunks at and after `offset_ns`.
    fn seek(&mut self, offset_ns: u64) {
        // From the start, those that arrived before the first in the file come too (at
        // offset 0), as in the other timelines.
        let start = match offset_ns {
            0 => 0,
            _ => self.first_log_time.saturating_add(offset_ns),
        };
        let reader = new_reader(
            &self.summary,
            self.robot.as_deref(),
            start,
            ReadOrder::LogTime,
            &self.path,
        );
        match reader {
            Ok(reader) => self.reader = reader,
            Err(e) => self.error = Some(e),
        }
        self.decoder = Decoder::starting_at(self.robot.as_deref(), self.first_log_time);
        self.current = None;
    }
}

/// A mission as a station replays it: through its index when it has one, else
/// streamed (a mission being recorded, or cut short).
#[derive(Debug)]
pub enum Seekable {
    Indexed(Indexed),
    Streamed(Streamed),
}

impl Seekable {
    /// `path` (of `robot` only, if given); streamed, at most `max_ahead` messages read
    /// ahead, when it has no index.
    pub fn open(
        path: &Path,
        robot: Option<&str>,
        max_ahead: usize,
    ) -> Result<Seekable, ArchiveError> {
        Ok(match Indexed::open(path, robot)? {
            Some(indexed) => Seekable::Indexed(indexed),
            None => Seekable::Streamed(Streamed::open_reading_ahead(path, robot, max_ahead)?),
        })
    }

    /// What ended the replay early, if the file could not be read on.
    pub fn take_error(&mut self) -> Option<ArchiveError> {
        match self {
            Seekable::Indexed(indexed) => indexed.take_error(),
            Seekable::Streamed(streamed) => streamed.take_error(),
        }
    }

    /// How long the mission is, as far as it is known (after a seek past its end, all
    /// of it).
    pub fn known_span(&self) -> std::time::Duration {
        match self {
            Seekable::Indexed(indexed) => indexed.span(),
            Seekable::Streamed(streamed) => streamed.read_to(),
        }
    }
}

impl Timeline for Seekable {
    fn current(&mut self) -> Option<&ReplayMessage> {
        match self {
            Seekable::Indexed(indexed) => indexed.current(),
            Seekable::Streamed(streamed) => streamed.current(),
        }
    }

    fn advance(&mut self) {
        match self {
            Seekable::Indexed(indexed) => indexed.advance(),
            Seekable::Streamed(streamed) => streamed.advance(),
        }
    }

    fn seek(&mut self, offset_ns: u64) {
        match self {
            Seekable::Indexed(indexed) => indexed.seek(offset_ns),
            Seekable::Streamed(streamed) => streamed.seek(offset_ns),
        }
    }
}

fn new_reader(
    summary: &mcap::Summary,
    robot: Option<&str>,
    start_log_time: u64,
    order: ReadOrder,
    path: &Path,
) -> Result<IndexedReader, ArchiveError> {
    let mut options = IndexedReaderOptions::new()
        .starting_at(start_log_time)
        .with_order(order)
        .with_record_length_limit(super::mission_file::MAX_RECORD_BYTES);
    if let Some(robot) = robot {
        options = options.include_topics([Topic::State.name(robot), Topic::Events.name(robot)]);
    }
    IndexedReader::new_with_options(summary, options).map_err(|e| ArchiveError::mcap(path, e))
}

/// Each chunk index names every channel in its chunk (a thousand robots' states, events
/// and commands), and each reader, one a seek, copies them: tens of MB for a long
/// mission. Only whether a chunk holds the robot asked for matters, so only that is kept:
/// its channels, or one other that says the chunk is not its (an empty list would say
/// "unknown", and the chunk would be read); none when every robot is replayed.
fn keep_only_the_channels_asked_for(summary: &mut mcap::Summary, robot: Option<&str>) {
    let wanted: Vec<u16> = match robot {
        Some(robot) => {
            let topics = [Topic::State.name(robot), Topic::Events.name(robot)];
            summary
                .channels
                .iter()
                .filter(|(_, channel)| topics.contains(&channel.topic))
                .map(|(id, _)| *id)
                .collect()
        }
        None => Vec::new(),
    };
    for chunk in &mut summary.chunk_indexes {
        let other = chunk
            .message_index_offsets
            .iter()
            .next()
            .map(|(id, at)| (*id, *at));
        chunk
            .message_index_offsets
            .retain(|id, _| wanted.contains(id));
        if let (Some(_), true, Some((id, at))) =
            (robot, chunk.message_index_offsets.is_empty(), other)
        {
            chunk.message_index_offsets.insert(id, at);
        }
    }
}

/// How many bytes the file's summary section takes (from its footer), if it has one.
fn summary_bytes(file: &mut File, file_len: u64) -> std::io::Result<Option<u64>> {
    // The footer record (opcode 0x02, length 20: summary_start, summary_offset_start,
    // crc) and the closing magic.
    const FOOTER: u64 = 1 + 8 + 20 + 8;
    let Some(footer_at) = file_len.checked_sub(FOOTER) else {
        return Ok(None);
    };
    let mut footer = [0u8; FOOTER as usize];
    file.seek(SeekFrom::Start(footer_at))?;
    file.read_exact(&mut footer)?;
    let (opcode, start) = (footer[0], &footer[9..17]);
    let summary_start = u64::from_le_bytes(start.try_into().unwrap_or_default());
    Ok(match (opcode, summary_start) {
        (0x02, 1..) if summary_start <= footer_at => Some(footer_at - summary_start),
        _ => None,
    })
}

/// The file's summary, if it has one.
fn read_summary(file: &mut File, path: &Path) -> Result<Option<mcap::Summary>, ArchiveError> {
    // A file can come from anywhere: a record claiming a terabyte is an error, not an
    // allocation.
    let options = SummaryReaderOptions::default()
        .with_record_length_limit(super::mission_file::MAX_RECORD_BYTES);
    let mut reader = SummaryReader::new_with_options(options);
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(need)) => {
                let read = file
                    .read(reader.insert(need))
                    .map_err(|e| ArchiveError::io("read", path, e))?;
                reader.notify_read(read);
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let at = file
                    .seek(to)
                    .map_err(|e| ArchiveError::io("read", path, e))?;
                reader.notify_seeked(at);
            }
            // No summary to go by (a file cut short): streamed instead.
            Err(_) => return Ok(None),
        }
    }
    Ok(reader.finish())
}

#[cfg(test)]
mod tests {
    use super::super::replay::{load, Ending, Loaded};
    use super::super::replay_stream::tests::{mission, played};
    use super::*;

    #[test]
    fn an_indexed_mission_plays_what_a_loaded_one_does_and_seeks_both_ways() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        for robot in [None, Some("r2")] {
            let loaded = load(&path, robot, usize::MAX, Ending::Complete).unwrap();
            let want = played(&mut Loaded::new(&loaded));
            let mut indexed = Indexed::open(&path, robot).unwrap().unwrap();
            assert_eq!(played(&mut indexed), want, "{robot:?}");
            assert!(indexed.take_error().is_none());
            let from = |ms: u64| -> Vec<(String, u64)> {
                want.iter().filter(|(_, at)| *at >= ms).cloned().collect()
            };
            for ms in [35, 15, 0, 60, 25] {
                indexed.seek(ms * 1_000_000);
                assert_eq!(played(&mut indexed), from(ms), "{robot:?} from {ms} ms");
            }
            indexed.seek(61_000_000);
            assert!(indexed.current().is_none());
        }
        let indexed = Indexed::open(&path, None).unwrap().unwrap();
        assert_eq!(indexed.span(), std::time::Duration::from_millis(60));
        let nobody = Indexed::open(&path, Some("r9")).unwrap_err();
        assert!(matches!(nobody, ArchiveError::Empty { .. }), "{nobody:?}");
    }

    #[test]
    fn a_file_without_its_summary_is_left_to_be_streamed() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        let bytes = std::fs::read(&path).unwrap();
        let cut = scratch.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(Indexed::open(&cut, None).unwrap().is_none());
    }

    /// `path`'s first chunk index made to claim `compressed_size` bytes: a file from
    /// anywhere may say anything in its summary.
    fn claim_chunk_size(path: &Path, compressed_size: u64) {
        let mut bytes = std::fs::read(path).unwrap();
        let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
        let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
        // The footer: opcode, length, summary_start, summary_offset_start, crc; magic.
        let footer = bytes.len() - 8 - (1 + 8 + 20);
        let mut at = u64_at(&bytes, footer + 9) as usize;
        while bytes[at] != 0x08 {
            at += 9 + u64_at(&bytes, at + 1) as usize;
        }
        // Past the times, the chunk's offset and length, then its message index offsets.
        let offsets = at + 9 + 32;
        let compression = offsets + 4 + u32_at(&bytes, offsets) as usize + 8;
        let size = compression + 4 + u32_at(&bytes, compression) as usize;
        bytes[size..size + 8].copy_from_slice(&compressed_size.to_le_bytes());
        std::fs::write(path, bytes).unwrap();
    }

    #[test]
    fn a_chunk_claimed_past_the_files_end_ends_the_replay_before_any_allocation() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        // Under the record limit, far over the file.
        claim_chunk_size(&path, 200 * 1024 * 1024);
        // The first chunk is read when opened, to find where the mission starts.
        let error = match Indexed::open(&path, None) {
            Err(error) => error,
            Ok(Some(mut indexed)) => {
                assert!(indexed.current().is_none());
                indexed.take_error().unwrap()
            }
            Ok(None) => panic!("the index was not read"),
        };
        let said = error.to_string();
        assert!(
            matches!(
                error,
                ArchiveError::Mcap {
                    source: mcap::McapError::BadChunkStartOffset(_),
                    ..
                }
            ),
            "{said}"
        );
        assert!(said.contains("out of file range"), "{said}");
    }

    #[test]
    fn a_chunk_claiming_more_than_a_record_may_hold_is_refused_when_opened() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        claim_chunk_size(&path, 1 << 40);
        let error = Indexed::open(&path, None).unwrap_err();
        assert!(
            matches!(
                error,
                ArchiveError::Mcap {
                    source: mcap::McapError::ChunkTooLarge(_),
                    ..
                }
            ),
            "{error}"
        );
    }

    /// Where `path`'s footer is, and the summary start it gives (read here on their
    /// own, not by the code under test).
    fn footer_of(path: &Path) -> (usize, u64) {
        let bytes = std::fs::read(path).unwrap();
        let footer = bytes.len() - 8 - (1 + 8 + 20);
        assert_eq!(bytes[footer], 0x02, "not a footer");
        let start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
        (footer, start)
    }

    #[test]
    fn a_summary_over_the_limit_is_left_to_be_streamed() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        let indexed = Indexed::open_within(&path, None, 16).unwrap();
        assert!(indexed.is_none());
        assert!(Indexed::open_within(&path, None, MAX_SUMMARY_BYTES)
            .unwrap()
            .is_some());
        // The summary section runs from its start to the footer: just within, and not.
        let (footer, start) = footer_of(&path);
        let summary = footer as u64 - start;
        assert!(Indexed::open_within(&path, None, summary)
            .unwrap()
            .is_some());
        assert!(Indexed::open_within(&path, None, summary - 1)
            .unwrap()
            .is_none());
    }

    #[test]
    fn a_footer_placing_its_summary_past_itself_is_left_to_be_streamed() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());
        let (footer, _) = footer_of(&path);
        let mut bytes = std::fs::read(&path).unwrap();
        let past = (footer as u64 + 1).to_le_bytes();
        bytes[footer + 9..footer + 17].copy_from_slice(&past);
        std::fs::write(&path, bytes).unwrap();
        assert!(Indexed::open(&path, None).unwrap().is_none());
    }
}
