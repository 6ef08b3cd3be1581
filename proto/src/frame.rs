//! Serial framing: `COBS(postcard(message) ‖ CRC-16/XMODEM little-endian)` then `0x00`.
//! Senders also put a `0x00` before each frame, so that a corrupted delimiter costs one
//! frame, not two (receivers ignore empty frames). No allocation: a firmware can use
//! this module with fixed buffers.

use serde::{de::DeserializeOwned, Serialize};

/// Largest postcard message a frame may carry.
pub const MAX_MESSAGE: usize = 96;
/// Largest encoded frame: COBS adds one byte per 254 plus one, and the two delimiters.
pub const MAX_FRAME: usize = MAX_MESSAGE + 2 + (MAX_MESSAGE + 2) / 254 + 3;

/// CRC-16/XMODEM: polynomial 0x1021, initial value 0, no reflection, no final XOR.
pub fn crc16_xmodem(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &byte in data {
        crc ^= u16::from(byte) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// A message that cannot be framed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("message does not fit in {MAX_MESSAGE} bytes")]
    TooLong,
}

/// COBS-encodes `data` into `out` (no delimiter); returns the length written.
fn cobs_encode(data: &[u8], out: &mut [u8]) -> usize {
    let mut code_at = 0;
    let mut write = 1;
    let mut code: u8 = 1;
    for &byte in data {
        if byte == 0 {
            out[code_at] = code;
            code_at = write;
            write += 1;
            code = 1;
        } else {
            out[write] = byte;
            write += 1;
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code_at = write;
                write += 1;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    write
}

/// Decodes COBS in place; returns the decoded length, or `None` if malformed.
fn cobs_decode_in_place(buf: &mut [u8]) -> Option<usize> {
    let (mut read, mut write) = (0, 0);
    while read < buf.len() {
        let code = buf[read] as usize;
        if code == 0 || read + code > buf.len() {
            return None;
        }
        read += 1;
        for _ in 1..code {
            buf[write] = buf[read];
            write += 1;
            read += 1;
        }
        if code < 0xFF && read < buf.len() {
            buf[write] = 0;
            write += 1;
        }
    }
    Some(write)
}

/// Encodes `message` as one frame into `out`; returns the frame, both delimiters
/// included.
pub fn encode_frame<'a, T: Serialize>(
    message: &T,
    out: &'a mut [u8; MAX_FRAME],
) -> Result<&'a [u8], FrameError> {
    let mut raw = [0u8; MAX_MESSAGE + 2];
    let used = postcard::to_slice(message, &mut raw[..MAX_MESSAGE])
        .map_err(|_| FrameError::TooLong)?
        .len();
    let crc = crc16_xmodem(&raw[..used]);
    raw[used..used + 2].copy_from_slice(&crc.to_le_bytes());
    out[0] = 0;
    let n = 1 + cobs_encode(&raw[..used + 2], &mut out[1..]);
    out[n] = 0;
    Ok(&out[..=n])
}

/// What a decoder has seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Frames that passed the CRC and decoded as a message.
    pub frames: u64,
    pub crc_errors: u64,
    /// Frames that were not valid COBS, too long, or not a message of the expected type.
    pub malformed: u64,
    /// Times bytes were thrown away to find the next delimiter.
    pub resyncs: u64,
}

/// A streaming decoder with a bounded buffer: feed it bytes as they arrive.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflowed: bool,
    stats: DecoderStats,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        FrameDecoder {
            buf: [0; MAX_FRAME],
            len: 0,
            overflowed: false,
            stats: DecoderStats::default(),
        }
    }
}

impl FrameDecoder {
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Consumes `bytes`, calling `on_message` for every valid frame; invalid frames are
    /// counted and skipped up to the next delimiter.
    pub fn feed<T: DeserializeOwned>(&mut self, bytes: &[u8], mut on_message: impl FnMut(T)) {
        for &byte in bytes {
            if byte != 0 {
                if self.len < MAX_FRAME {
                    self.buf[self.len] = byte;
                    self.len += 1;
                } else {
                    self.overflowed = true;
                }
                continue;
            }
            let frame_len = core::mem::take(&mut self.len);
            if core::mem::take(&mut self.overflowed) {
                self.stats.malformed += 1;
                self.stats.resyncs += 1;
                continue;
            }
            if frame_len == 0 {
                continue;
            }
            match self.decode(frame_len) {
                Ok(message) => {
                    self.stats.frames += 1;
                    on_message(message);
                }
                Err(Bad::Crc) => {
                    self.stats.crc_errors += 1;
                    self.stats.resyncs += 1;
                }
                Err(Bad::Malformed) => {
                    self.stats.malformed += 1;
                    self.stats.resyncs += 1;
                }
            }
        }
    }

    fn decode<T: DeserializeOwned>(&mut self, frame_len: usize) -> Result<T, Bad> {
        let n = cobs_decode_in_place(&mut self.buf[..frame_len]).ok_or(Bad::Malformed)?;
        if n < 3 {
            return Err(Bad::Malformed);
        }
        let (payload, crc) = self.buf[..n].split_at(n - 2);
        if crc16_xmodem(payload) != u16::from_le_bytes([crc[0], crc[1]]) {
            return Err(Bad::Crc);
        }
        match postcard::take_from_bytes::<T>(payload) {
            Ok((message, [])) => Ok(message),
            _ => Err(Bad::Malformed),
        }
    }
}

enum Bad {
    Crc,
    Malformed,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_matches_the_xmodem_check_value() {
        assert_eq!(crc16_xmodem(b"123456789"), 0x31C3);
    }

    #[test]
    fn cobs_round_trips_zeros_and_long_runs() {
        let cases: [&[u8]; 5] = [&[], &[0], &[0, 0], &[1, 2, 0, 3], &[7; 300]];
        for data in cases {
            let mut out = [0u8; 400];
            let n = cobs_encode(data, &mut out);
            assert!(!out[..n].contains(&0), "{data:?}");
            let decoded = cobs_decode_in_place(&mut out[..n]).unwrap();
            assert_eq!(&out[..decoded], data);
        }
    }
}
