//! What can go wrong with a mission file, said so that a person knows which file and why.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    /// A file or directory could not be created, listed, read or written.
    #[error("cannot {action} {}: {source}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    /// The MCAP library refused a record (writing) or the file's structure (reading).
    #[error("{}: {source}", path.display())]
    Mcap {
        path: PathBuf,
        source: mcap::McapError,
    },
    /// A message could not be read: the file ends mid-record or is damaged.
    #[error("{}: {source} (try ground-station recover)", path.display())]
    Damaged {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{} is not an MCAP file", .0.display())]
    NotMcap(PathBuf),
    /// A state message that is not a state.
    #[error("{topic}: unreadable state: {source}")]
    UnreadableState {
        topic: String,
        source: serde_json::Error,
    },
    /// Nothing to replay: `robot` is " of robot ID" when one was asked for.
    #[error("{} holds no states or events{robot}", path.display())]
    Empty { path: PathBuf, robot: String },
    /// The thread that writes a mission file ended without saying how.
    #[error("the archive writer thread {0}")]
    WriterThread(&'static str),
    #[error("cannot start the archive writer thread: {0}")]
    Spawn(std::io::Error),
    #[error(transparent)]
    Plot(#[from] sim_backend::plot::PlotError),
}

impl ArchiveError {
    pub(crate) fn io(action: &'static str, path: &Path, source: std::io::Error) -> Self {
        ArchiveError::Io {
            action,
            path: path.to_owned(),
            source,
        }
    }

    pub(crate) fn mcap(path: &Path, source: mcap::McapError) -> Self {
        ArchiveError::Mcap {
            path: path.to_owned(),
            source,
        }
    }
}
