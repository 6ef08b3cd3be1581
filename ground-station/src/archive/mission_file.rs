//! Opening a mission file and reading it message by message. Every reader of mission
//! files (replay, report, recover) goes through here, so a file is checked the same way
//! everywhere and read without holding it in memory: a replay's memory is what it keeps,
//! not the size of the file (which may hold a whole fleet, or be anyone's MCAP file).

use super::recover::MAGIC;
use super::ArchiveError;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

/// The longest record a mission file may hold. The station's chunks are 4 MiB
/// (`CHUNK_BYTES`), other writers' a few MiB; a length field of a damaged or hostile
/// file could otherwise ask for any amount of memory.
pub const MAX_RECORD_BYTES: usize = 256 * 1024 * 1024;

/// A mission file opened for reading: it is a regular file (a device or a pipe could be
/// read for ever) that starts like MCAP.
pub(crate) struct MissionFile {
    messages: mcap::io::MessageReader<BufReader<File>>,
    /// The same file as `messages` reads (a second handle to it).
    file: File,
    ends_whole: bool,
}

impl MissionFile {
    pub(crate) fn open(path: &Path) -> Result<MissionFile, ArchiveError> {
        let read_error = |e| ArchiveError::io("read", path, e);
        let metadata = std::fs::metadata(path).map_err(read_error)?;
        if !metadata.is_file() {
            return Err(ArchiveError::NotAFile(path.to_owned()));
        }
        MissionFile::over(File::open(path).map_err(read_error)?, path)
    }

    /// The mission file `opened` (named `path`) read again from its start, whether or
    /// not it still has that name: a replay that seeks back goes on with the file it
    /// opened, even if it was deleted (by `--archive-max-gb`) or replaced meanwhile.
    pub(crate) fn reopen(opened: &File, path: &Path) -> Result<MissionFile, ArchiveError> {
        let file = opened
            .try_clone()
            .map_err(|e| ArchiveError::io("read", path, e))?;
        MissionFile::over(file, path)
    }

    /// The file read, for [`MissionFile::reopen`].
    pub(crate) fn file(&self) -> &File {
        &self.file
    }

    fn over(mut file: File, path: &Path) -> Result<MissionFile, ArchiveError> {
        let read_error = |e| ArchiveError::io("read", path, e);
        let metadata = file.metadata().map_err(read_error)?;
        file.seek(SeekFrom::Start(0)).map_err(read_error)?;
        let mut start = [0u8; MAGIC.len()];
        if !read_fully(&mut file, &mut start).map_err(read_error)? || &start != MAGIC {
            return Err(ArchiveError::NotMcap(path.to_owned()));
        }
        let ends_whole = ends_with_magic(&mut file, metadata.len()).map_err(read_error)?;
        file.seek(SeekFrom::Start(0)).map_err(read_error)?;
        let options = mcap::sans_io::LinearReaderOptions::default()
            .with_record_length_limit(MAX_RECORD_BYTES);
        Ok(MissionFile {
            file: file.try_clone().map_err(read_error)?,
            messages: mcap::io::MessageReader::new_with_options(BufReader::new(file), options),
            ends_whole,
        })
    }

    /// Whether the file ended like a complete MCAP file when it was opened (one still
    /// being written, or cut short by a crash, has no end magic yet).
    pub(crate) fn ends_whole(&self) -> bool {
        self.ends_whole
    }
}

impl Iterator for MissionFile {
    type Item = Result<mcap::Message<'static>, mcap::McapError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.messages.next()
    }
}

/// Fills `buf`, or says the file was shorter.
fn read_fully(file: &mut File, buf: &mut [u8]) -> std::io::Result<bool> {
    match file.read_exact(buf) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(false),
        Err(e) => Err(e),
    }
}

/// Whether the `len` bytes of `file` end in the magic that closes a complete MCAP file.
pub(super) fn ends_with_magic(file: &mut File, len: u64) -> std::io::Result<bool> {
    let magic_len = MAGIC.len() as u64;
    if len < 2 * magic_len {
        return Ok(false);
    }
    file.seek(SeekFrom::Start(len - magic_len))?;
    let mut tail = [0u8; MAGIC.len()];
    Ok(read_fully(file, &mut tail)? && &tail == MAGIC)
}

/// The messages of a mission file up to the first that cannot be read: a file still
/// being recorded, or cut short by a crash, yields what comes before. Every reader that
/// takes such a file (recover, report, the replay of a mission being recorded) reads it
/// so.
pub(crate) struct Readable {
    file: MissionFile,
    cut_short: bool,
}

impl Readable {
    pub(crate) fn new(file: MissionFile) -> Readable {
        Readable {
            file,
            cut_short: false,
        }
    }

    /// The reading stopped at a record it could not read (some data lost), rather than
    /// at the end.
    pub(crate) fn cut_short(&self) -> bool {
        self.cut_short
    }

    /// Read to its end and whole: no record cut short, and the file ended complete.
    pub(crate) fn read_whole(&self) -> bool {
        !self.cut_short && self.file.ends_whole()
    }
}

impl Iterator for Readable {
    type Item = mcap::Message<'static>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.cut_short {
            return None;
        }
        match self.file.next()? {
            Ok(message) => Some(message),
            Err(_) => {
                self.cut_short = true;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_claiming_a_terabyte_is_an_error_not_an_allocation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hostile.mcap");
        let mut bytes = MAGIC.to_vec();
        bytes.push(0x01); // a header record
        bytes.extend_from_slice(&(1_u64 << 40).to_le_bytes());
        bytes.extend_from_slice(&[0; 64]);
        std::fs::write(&path, bytes).unwrap();
        let mut file = MissionFile::open(&path).unwrap();
        assert!(!file.ends_whole());
        assert!(file.next().unwrap().is_err());
        assert!(file.next().is_none());
    }

    #[test]
    fn only_regular_files_that_start_like_mcap_are_opened() {
        let dir = tempfile::tempdir().unwrap();
        let short = dir.path().join("short.mcap");
        std::fs::write(&short, &MAGIC[..4]).unwrap();
        for (path, expected) in [
            (dir.path().to_owned(), "is not a regular file"),
            (short, "is not an MCAP file"),
        ] {
            let error = MissionFile::open(&path).err().unwrap().to_string();
            assert!(error.ends_with(expected), "{error}");
        }
    }
}
