//! A writer that knows its own position. The MCAP writer asks for the stream position
//! before every record it writes outside a chunk (after each chunk, a message index per
//! channel: a thousand for a thousand robots). A `BufWriter<File>` answers by flushing
//! and asking the kernel: a write and a seek per record, 4,800 of each a second at
//! 50,000 states/s. This counts what it writes and answers from the count.

use std::io::{self, Seek, SeekFrom, Write};

#[derive(Debug)]
pub struct Positioned<W> {
    inner: W,
    position: u64,
}

impl<W: Seek> Positioned<W> {
    /// `inner` at its current position.
    pub fn new(mut inner: W) -> io::Result<Positioned<W>> {
        let position = inner.stream_position()?;
        Ok(Positioned { inner, position })
    }
}

impl<W: Write> Write for Positioned<W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let written = self.inner.write(buf)?;
        self.position += written as u64;
        Ok(written)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Positioned<W> {
    fn seek(&mut self, to: SeekFrom) -> io::Result<u64> {
        if to == SeekFrom::Current(0) {
            return Ok(self.position);
        }
        self.position = self.inner.seek(to)?;
        Ok(self.position)
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.position)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufWriter, Read};

    #[test]
    fn the_position_is_the_files_and_asking_for_it_writes_nothing() {
        let path = std::env::temp_dir().join(format!("vibrobot-positioned-{}", std::process::id()));
        let file = std::fs::File::create(&path).unwrap();
        let mut writer = Positioned::new(BufWriter::new(file)).unwrap();
        writer.write_all(b"hello, ").unwrap();
        assert_eq!(writer.stream_position().unwrap(), 7);
        // Still buffered: asking for the position did not flush.
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 0);
        writer.write_all(b"world").unwrap();
        // A real seek goes to the file (flushing first) and the count follows it.
        assert_eq!(writer.seek(SeekFrom::Start(0)).unwrap(), 0);
        writer.write_all(b"H").unwrap();
        assert_eq!(writer.stream_position().unwrap(), 1);
        assert_eq!(writer.seek(SeekFrom::End(0)).unwrap(), 12);
        writer.flush().unwrap();
        drop(writer);
        let mut text = String::new();
        std::fs::File::open(&path)
            .unwrap()
            .read_to_string(&mut text)
            .unwrap();
        assert_eq!(text, "Hello, world");
        let _ = std::fs::remove_file(&path);
    }
}
