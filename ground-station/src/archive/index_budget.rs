//! How much of a mission file's index the MCAP writer holds in memory: the estimate
//! the archive splits files by.

use super::recorder::CHUNK_BYTES;

/// The MCAP writer keeps every chunk's index (a `ChunkIndex` with a map entry per
/// channel in the chunk) in memory until the file closes, to write the summary. A chunk
/// closes every `FLUSH_EVERY` (`recorder.rs`), so a thousand robots add ~0.2 MB a second and an
/// unsplit mission would grow without bound: the archive starts the next file once this
/// estimate reaches its budget. Measured with the mcap crate's writer alone
/// (docs/benchmarks.md): 27 bytes a channel's entry, 288 bytes a chunk of one channel.
/// The summary that `finish` writes from it is about a third of that on disk.
const CHUNK_INDEX_BYTES: u64 = 288;
const CHUNK_INDEX_ENTRY_BYTES: u64 = 28;

/// What a message record adds to a chunk beside its data (opcode, length, channel,
/// sequence, two times), which the writer counts against `CHUNK_BYTES`.
const MESSAGE_RECORD_BYTES: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// Counts the channels of the open chunk, to estimate the index it will leave behind.
#[derive(Debug, Default)]
pub(super) struct ChunkIndexBudget {
    /// Per channel id, the chunk it last had a message in (chunks counted from 1).
    last_chunk: Vec<u32>,
    chunk: u32,
    channels_in_chunk: u64,
    bytes_in_chunk: u64,
    /// The estimate: every closed chunk's index.
    pub(super) kept_bytes: u64,
}

impl ChunkIndexBudget {
    pub(super) fn new() -> ChunkIndexBudget {
        ChunkIndexBudget {
            chunk: 1,
            ..ChunkIndexBudget::default()
        }
    }

    /// A message of `len` bytes on `channel_id`, in the open chunk.
    pub(super) fn message(&mut self, channel_id: u16, len: usize) {
        let slot = usize::from(channel_id);
        if self.last_chunk.len() <= slot {
            self.last_chunk.resize(slot + 1, 0);
        }
        if self.last_chunk[slot] != self.chunk {
            self.last_chunk[slot] = self.chunk;
            self.channels_in_chunk += 1;
        }
        self.bytes_in_chunk += len as u64 + MESSAGE_RECORD_BYTES;
        // The writer closes a chunk by itself once it holds `CHUNK_BYTES`.
        if self.bytes_in_chunk >= CHUNK_BYTES {
            self.chunk_closed();
        }
    }

    /// The open chunk was written out (a flush); its index stays until `finish`.
    pub(super) fn chunk_closed(&mut self) {
        if self.channels_in_chunk > 0 {
            self.kept_bytes += Self::bytes_of_chunk(self.channels_in_chunk);
            self.chunk = self.chunk.wrapping_add(1).max(1);
        }
        self.channels_in_chunk = 0;
        self.bytes_in_chunk = 0;
    }

    /// The index a chunk of `channels` channels leaves in memory.
    pub(super) fn bytes_of_chunk(channels: u64) -> u64 {
        CHUNK_INDEX_BYTES + CHUNK_INDEX_ENTRY_BYTES * channels
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chunk_counts_each_channel_once_and_a_full_one_closes_by_itself() {
        let mut index = ChunkIndexBudget::new();
        for _ in 0..3 {
            for channel in [1, 7, 7, 300] {
                index.message(channel, 10);
            }
        }
        index.chunk_closed();
        assert_eq!(index.kept_bytes, ChunkIndexBudget::bytes_of_chunk(3));
        // An empty chunk leaves nothing.
        index.chunk_closed();
        assert_eq!(index.kept_bytes, ChunkIndexBudget::bytes_of_chunk(3));
        // 4 MiB on one channel: the writer closed a chunk in between.
        let len = 64 * 1024;
        for _ in 0..(CHUNK_BYTES / len as u64 + 1) {
            index.message(2, len);
        }
        index.chunk_closed();
        assert_eq!(
            index.kept_bytes,
            ChunkIndexBudget::bytes_of_chunk(3) + 2 * ChunkIndexBudget::bytes_of_chunk(1)
        );
    }
}
