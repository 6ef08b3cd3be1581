//! Making a truncated mission file whole: every complete message re-written with its
//! schema and channel into a fresh, fully indexed file.

use super::mission_file::{MissionFile, Readable};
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

/// Whether `a` and `b` name one file (the same device and inode: a symlink or a hard
/// link to it, or another spelling of its path). A `b` that does not exist is not `a`.
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => (a.dev(), a.ino()) == (b.dev(), b.ino()),
        _ => false,
    }
}

/// Whether `path` ends like a complete MCAP file.
pub fn is_complete(path: &Path) -> std::io::Result<bool> {
    let mut file = std::fs::File::open(path)?;
    let len = file.metadata()?.len();
    super::mission_file::ends_with_magic(&mut file, len)
}

/// Copies every readable message of `input` into a new indexed `output`, which must
/// not be `input` ([`ArchiveError::OutputIsInput`]).
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, ArchiveError> {
    let mut messages = Readable::new(MissionFile::open(input)?);
    if same_file(input, output) {
        return Err(ArchiveError::OutputIsInput(output.to_owned()));
    }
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
