//! Whether a `--device` can be a motor board's line at all, told before it is opened:
//! a path that exists and is no character device (a regular file, a directory) is a
//! mistake in the configuration, which the agent refuses to start with. A path that
//! does not exist yet is a board unplugged, which the agent waits for.

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

/// A `--device` that is not a serial port.
#[derive(Debug, thiserror::Error)]
#[error("--device {}: not a serial port, but {what}", path.display())]
pub struct NotASerialPort {
    path: PathBuf,
    what: &'static str,
}

/// `Ok` for a character device, or a path that does not exist (yet) or cannot be
/// looked at: opening it says more, and is retried.
pub fn check_device(device: &Path) -> Result<(), NotASerialPort> {
    let Ok(metadata) = std::fs::metadata(device) else {
        return Ok(());
    };
    let file_type = metadata.file_type();
    if file_type.is_char_device() {
        return Ok(());
    }
    let what = if file_type.is_dir() {
        "a directory"
    } else if file_type.is_file() {
        "a regular file"
    } else {
        "no character device"
    };
    Err(NotASerialPort {
        path: device.to_owned(),
        what,
    })
}

/// The serial library's words for why `open` failed, told in a person's where the OS's
/// are obscure: a character device that is no terminal (`/dev/null`) answers
/// "Not a typewriter".
pub(super) fn open_failure(error: &serialport::Error) -> String {
    if error.description == nix::errno::Errno::ENOTTY.desc() {
        "not a serial port (a character device, but no terminal)".to_owned()
    } else {
        error.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_and_directories_are_refused_and_a_missing_device_is_waited_for() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("hostname");
        std::fs::write(&file, "robot\n").unwrap();
        for (path, what) in [
            (file.as_path(), "a regular file"),
            (dir.path(), "a directory"),
        ] {
            let error = check_device(path).unwrap_err().to_string();
            assert!(
                error.ends_with(&format!("not a serial port, but {what}")),
                "{error}"
            );
        }
        assert!(check_device(&dir.path().join("ttyUSB0")).is_ok());
        assert!(check_device(Path::new("/dev/null")).is_ok());
    }
}
