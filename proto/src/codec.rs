use alloc::vec::Vec;
use serde::{de::DeserializeOwned, Serialize};

/// A message could not be serialised.
#[derive(Debug, thiserror::Error)]
#[error("cannot encode message: {0}")]
pub struct EncodeError(#[from] postcard::Error);

/// Bytes that are not exactly one message of the expected type.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DecodeError {
    #[error("malformed message: {0}")]
    Malformed(postcard::Error),
    #[error("message followed by {0} unexpected trailing byte(s)")]
    TrailingBytes(usize),
}

/// Serialises a message to its postcard wire form.
pub fn encode<T: Serialize>(message: &T) -> Result<Vec<u8>, EncodeError> {
    Ok(postcard::to_allocvec(message)?)
}

/// Parses exactly one message; trailing bytes are an error, because they mean the sender
/// and receiver disagree about the layout.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (message, rest) = postcard::take_from_bytes(bytes).map_err(DecodeError::Malformed)?;
    if rest.is_empty() {
        Ok(message)
    } else {
        Err(DecodeError::TrailingBytes(rest.len()))
    }
}
