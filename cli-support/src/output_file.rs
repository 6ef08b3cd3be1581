//! A file a program is told to write (`--plot OUT.png`, `--csv OUT.csv`, `-o OUT`), checked
//! before any work: a sweep or a mission's report can take minutes, and a name that
//! cannot be written is the user's input, said as such (exit 2), not found after.

use std::path::{Path, PathBuf};

/// Why a file cannot be written under the name given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum OutputFileError {
    #[error("cannot write {}: no directory {}", path.display(), dir.display())]
    NoDirectory { path: PathBuf, dir: PathBuf },
    #[error("cannot write {}: it is a directory", .0.display())]
    IsADirectory(PathBuf),
    /// The name does not end in the extension the file is written as.
    #[error("cannot write {}: {what}; name it …{extension}", path.display())]
    WrongExtension {
        path: PathBuf,
        what: &'static str,
        extension: &'static str,
    },
}

/// What an output file must be: `what` says it for the message ("a plot is a PNG
/// image"), `extension` (with its dot, e.g. `.png`) is the only one taken, in any case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kind {
    pub what: &'static str,
    pub extension: &'static str,
}

/// A plot (`--plot`), as the programs draw them.
pub const PNG_PLOT: Kind = Kind {
    what: "a plot is a PNG image",
    extension: ".png",
};

/// Checks that `path` names a file that can be made in a directory that exists (or
/// replaced: not a directory), of `kind`'s extension when one is given. An existing file
/// of another kind (a mission named as the plot) is so never written over.
pub fn check(path: &Path, kind: Option<Kind>) -> Result<(), OutputFileError> {
    if path.is_dir() {
        return Err(OutputFileError::IsADirectory(path.to_owned()));
    }
    if let Some(kind) = kind {
        let wanted = kind.extension.trim_start_matches('.');
        let matches = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case(wanted));
        if !matches {
            return Err(OutputFileError::WrongExtension {
                path: path.to_owned(),
                what: kind.what,
                extension: kind.extension,
            });
        }
    }
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(OutputFileError::NoDirectory {
            path: path.to_owned(),
            dir: dir.to_owned(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const PNG: Kind = PNG_PLOT;

    #[test]
    fn a_file_in_a_directory_that_exists_may_be_written() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(check(&dir.path().join("speed.png"), Some(PNG)), Ok(()));
        assert_eq!(check(&dir.path().join("speed.PNG"), Some(PNG)), Ok(()));
        assert_eq!(check(&dir.path().join("table.csv"), None), Ok(()));
        // A bare name is in the working directory.
        assert_eq!(check(Path::new("speed.png"), Some(PNG)), Ok(()));
    }

    #[test]
    fn a_missing_directory_a_directory_and_another_extension_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let nowhere = dir.path().join("nowhere").join("speed.png");
        assert_eq!(
            check(&nowhere, Some(PNG)),
            Err(OutputFileError::NoDirectory {
                path: nowhere.clone(),
                dir: dir.path().join("nowhere"),
            })
        );
        assert_eq!(
            check(dir.path(), None),
            Err(OutputFileError::IsADirectory(dir.path().to_owned()))
        );
        for name in ["mission.mcap", "speed", "speed.png.bak"] {
            let path = dir.path().join(name);
            let refused = check(&path, Some(PNG)).unwrap_err();
            assert_eq!(
                refused.to_string(),
                format!(
                    "cannot write {}: a plot is a PNG image; name it ….png",
                    path.display()
                )
            );
        }
    }
}
