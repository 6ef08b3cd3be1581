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
    #[error(
        "{}: {source} (cut short, or still being recorded: ground-station recover writes a \
         complete copy of what it holds)",
        path.display()
    )]
    Damaged {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{} is not an MCAP file", .0.display())]
    NotMcap(PathBuf),
    #[error("{} is not a regular file", .0.display())]
    NotAFile(PathBuf),
    /// A state message that is not a state.
    #[error("{topic}: unreadable state: {source}")]
    UnreadableState {
        topic: String,
        source: serde_json::Error,
    },
    /// Nothing to replay (of `robot`, when one was asked for).
    #[error("{} holds no states or events{}", path.display(), of_robot(robot.as_deref()))]
    Empty {
        path: PathBuf,
        robot: Option<String>,
    },
    /// More states and events than one replay may hold in memory.
    #[error(
        "{} holds more than {limit} states and events{}: too many to replay at once{}",
        path.display(),
        of_robot(robot.as_deref()),
        if robot.is_none() { " (replay one robot)" } else { "" }
    )]
    TooLarge {
        path: PathBuf,
        limit: usize,
        robot: Option<String>,
    },
    /// Another archive holds the directory (`dir_lock.rs`).
    #[error(
        "the archive directory {} is in use by another station ({holder}); give each station its own --archive-dir",
        dir.display()
    )]
    InUse { dir: PathBuf, holder: String },
    /// A recovery's output names the file it would read (itself, or through a link):
    /// writing it would destroy the mission before it was read.
    #[error(
        "{} is the mission it reads; write the repaired copy elsewhere (-o OTHER.mcap)",
        .0.display()
    )]
    OutputIsInput(PathBuf),
    /// The thread that writes a mission file ended without saying how.
    #[error("the archive writer thread {0}")]
    WriterThread(&'static str),
    #[error("cannot start the archive writer thread: {0}")]
    Spawn(std::io::Error),
    #[error(transparent)]
    Plot(#[from] sim_backend::plot::PlotError),
}

/// " of robot ID", or nothing.
fn of_robot(robot: Option<&str>) -> String {
    robot.map(|r| format!(" of robot {r}")).unwrap_or_default()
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

    pub(crate) fn damaged(path: &Path, source: mcap::McapError) -> Self {
        ArchiveError::Damaged {
            path: path.to_owned(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{recover, replay, report, Recorder, Topic};
    use super::*;
    use std::sync::Arc;

    /// A mission of r1 whose states are not states.
    fn mission(dir: &Path) -> PathBuf {
        let path = dir.join("m.mcap");
        let recorder = Recorder::create(&path, 0, Arc::default()).unwrap();
        for t in 0..50u64 {
            assert!(recorder.record_waiting("r1", Topic::State, t, t, "{}"));
        }
        recorder.finish().unwrap();
        path
    }

    /// `e` is the variant `kind` says and its message ends with `words`.
    fn ends_saying(e: &ArchiveError, kind: bool, words: &str) {
        assert!(kind, "{e:?}");
        assert!(e.to_string().ends_with(words), "{e}");
    }

    #[test]
    fn the_readers_say_which_file_and_what_is_wrong_with_it() {
        let scratch = tempfile::tempdir().unwrap();
        let path = mission(scratch.path());

        let gone = replay::load(
            &scratch.path().join("gone.mcap"),
            None,
            usize::MAX,
            replay::Ending::Complete,
        )
        .unwrap_err();
        let read = matches!(gone, ArchiveError::Io { action: "read", .. });
        assert!(read, "{gone:?}");
        assert!(gone.to_string().starts_with("cannot read "), "{gone}");
        assert!(gone.to_string().contains("gone.mcap"), "{gone}");

        let empty =
            replay::load(&path, Some("r1"), usize::MAX, replay::Ending::Complete).unwrap_err();
        let kind = matches!(empty, ArchiveError::Empty { .. });
        ends_saying(&empty, kind, "holds no states or events of robot r1");
        let nothing = scratch.path().join("nothing.mcap");
        Recorder::create(&nothing, 0, Arc::default())
            .unwrap()
            .finish()
            .unwrap();
        let empty = replay::load(&nothing, None, usize::MAX, replay::Ending::Complete).unwrap_err();
        let kind = matches!(empty, ArchiveError::Empty { robot: None, .. });
        ends_saying(&empty, kind, "nothing.mcap holds no states or events");

        let ten = scratch.path().join("ten.mcap");
        let recorder = Recorder::create(&ten, 0, Arc::default()).unwrap();
        let state = serde_json::to_vec(&proto::State::default()).unwrap();
        for t in 0..10u64 {
            assert!(recorder.record_waiting("r1", Topic::State, t, t, state.clone()));
        }
        recorder.finish().unwrap();
        assert_eq!(
            replay::load(&ten, None, 10, replay::Ending::Complete)
                .unwrap()
                .len(),
            10
        );
        let large = replay::load(&ten, None, 9, replay::Ending::Complete).unwrap_err();
        assert!(
            large.to_string().ends_with("at once (replay one robot)"),
            "{large}"
        );
        let large = replay::load(&ten, Some("r1"), 9, replay::Ending::Complete).unwrap_err();
        let kind = matches!(large, ArchiveError::TooLarge { limit: 9, .. });
        ends_saying(
            &large,
            kind,
            "holds more than 9 states and events of robot r1: too many to replay at once",
        );

        let unreadable = report::report(&path, &report::SeriesOf::Nobody).unwrap_err();
        let kind = matches!(unreadable, ArchiveError::UnreadableState { .. });
        assert!(kind, "{unreadable:?}");
        let words = unreadable.to_string();
        assert!(
            words.starts_with("/robots/r1/state: unreadable state"),
            "{words}"
        );

        let bytes = std::fs::read(&path).unwrap();
        let cut = scratch.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let damaged = replay::load(&cut, None, usize::MAX, replay::Ending::Complete).unwrap_err();
        let kind = matches!(damaged, ArchiveError::Damaged { .. });
        ends_saying(
            &damaged,
            kind,
            "(cut short, or still being recorded: ground-station recover writes a complete copy of what it holds)",
        );

        let text = scratch.path().join("notes.mcap");
        std::fs::write(&text, "not a mission").unwrap();
        let not_mcap = recover::recover(&text, &scratch.path().join("out.mcap")).unwrap_err();
        let kind = matches!(not_mcap, ArchiveError::NotMcap(_));
        ends_saying(&not_mcap, kind, "notes.mcap is not an MCAP file");
    }
}
