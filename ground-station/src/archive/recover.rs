//! Making a truncated mission file whole: every complete message re-written with its
//! schema and channel into a fresh, fully indexed file.

use super::ArchiveError;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

/// The 8 bytes that start and end every complete MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// What recovery found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Recovered {
    pub messages: u64,
    /// The input ended in a partial record (some data lost), rather than cleanly.
    pub truncated: bool,
}

/// The bytes of mission file `path`, which must be a regular file (a device or a pipe
/// could be read for ever) starting like MCAP.
pub(crate) fn read_mission(path: &Path) -> Result<Vec<u8>, ArchiveError> {
    let metadata = std::fs::metadata(path).map_err(|e| ArchiveError::io("read", path, e))?;
    if !metadata.is_file() {
        return Err(ArchiveError::NotAFile(path.to_owned()));
    }
    let bytes = std::fs::read(path).map_err(|e| ArchiveError::io("read", path, e))?;
    if !bytes.starts_with(MAGIC) {
        return Err(ArchiveError::NotMcap(path.to_owned()));
    }
    Ok(bytes)
}

/// Whether `path` ends like a complete MCAP file.
pub fn is_complete(path: &Path) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    let mut file = std::fs::File::open(path)?;
    let len = file.metadata()?.len();
    if len < 16 {
        return Ok(false);
    }
    file.seek(SeekFrom::End(-8))?;
    let mut tail = [0u8; 8];
    file.read_exact(&mut tail)?;
    Ok(&tail == MAGIC)
}

/// Whether `bytes` end like a complete MCAP file (a file still being written, or cut
/// short by a crash, has no end magic yet).
pub(crate) fn ends_whole(bytes: &[u8]) -> bool {
    bytes.len() >= 2 * MAGIC.len() && bytes.ends_with(MAGIC)
}

/// The messages of an MCAP file up to the first that cannot be read: a file still being
/// recorded, or cut short by a crash, yields what comes before. Every reader that takes
/// such a file (recover, report, the replay of a mission being recorded) reads it so.
pub(crate) struct Readable<'a> {
    stream: mcap::MessageStream<'a>,
    cut_short: bool,
}

impl<'a> Readable<'a> {
    /// `bytes` are the file at `path`; an error only when they are no MCAP at all.
    pub(crate) fn new(bytes: &'a [u8], path: &Path) -> Result<Self, ArchiveError> {
        let stream = mcap::MessageStream::new_with_options(
            bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .map_err(|e| ArchiveError::mcap(path, e))?;
        Ok(Readable {
            stream,
            cut_short: false,
        })
    }

    /// The reading stopped at a record it could not read (some data lost), rather than
    /// at the end.
    pub(crate) fn cut_short(&self) -> bool {
        self.cut_short
    }
}

impl<'a> Iterator for Readable<'a> {
    type Item = mcap::Message<'a>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.cut_short {
            return None;
        }
        match self.stream.next()? {
            Ok(message) => Some(message),
            Err(_) => {
                self.cut_short = true;
                None
            }
        }
    }
}

/// Copies every readable message of `input` into a new indexed `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, ArchiveError> {
    let buf = read_mission(input)?;
    let mut messages = Readable::new(&buf, input)?;
    let file = std::fs::File::create(output).map_err(|e| ArchiveError::io("create", output, e))?;
    let written = |e| ArchiveError::mcap(output, e);
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(super::recorder::CHUNK_BYTES))
        .profile("vibrobot")
        .create(BufWriter::new(file))
        .map_err(written)?;
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut recovered = Recovered {
        messages: 0,
        truncated: false,
    };
    for message in &mut messages {
        let channel = &message.channel;
        let channel_id = match channels.get(&channel.id) {
            Some(&id) => id,
            None => {
                let schema_id = match &channel.schema {
                    None => 0,
                    Some(schema) => match schemas.get(&schema.id) {
                        Some(&id) => id,
                        None => {
                            let id = writer
                                .add_schema(&schema.name, &schema.encoding, &schema.data)
                                .map_err(written)?;
                            schemas.insert(schema.id, id);
                            id
                        }
                    },
                };
                let id = writer
                    .add_channel(
                        schema_id,
                        &channel.topic,
                        &channel.message_encoding,
                        &channel.metadata,
                    )
                    .map_err(written)?;
                channels.insert(channel.id, id);
                id
            }
        };
        writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id,
                    sequence: message.sequence,
                    log_time: message.log_time,
                    publish_time: message.publish_time,
                },
                &message.data,
            )
            .map_err(written)?;
        recovered.messages += 1;
    }
    recovered.truncated = messages.cut_short();
    writer.finish().map_err(written)?;
    Ok(recovered)
}
