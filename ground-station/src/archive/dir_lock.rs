//! One archive per directory. A second station started on the same `--archive-dir`
//! would take the first one's mission, being recorded and so without its end yet, for
//! a truncated one and "repair" it under it; and the two would prune each other's
//! missions. An advisory lock (`flock`) on `DIR/.lock`, held while the archive is
//! open, keeps the second out; the file names the holder's process for the message.
//! The kernel lets go of the lock when the process ends, however it ends.

use super::ArchiveError;
use nix::errno::Errno;
use nix::fcntl::{Flock, FlockArg};
use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::Path;
use tracing::warn;

/// The lock's file in the archive directory (a dot file: never listed as a mission).
pub const LOCK_FILE: &str = ".lock";

/// The directory's lock, held until dropped.
pub struct DirLock {
    held: Option<Flock<File>>,
}

impl std::fmt::Debug for DirLock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DirLock")
            .field("held", &self.held.is_some())
            .finish()
    }
}

/// Takes `dir`'s lock, or says who holds it ([`ArchiveError::InUse`]). A file system
/// without locks (some network mounts) is warned of and used without one.
pub fn lock(dir: &Path) -> Result<DirLock, ArchiveError> {
    let path = dir.join(LOCK_FILE);
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|e| ArchiveError::io("open", &path, e))?;
    match Flock::lock(file, FlockArg::LockExclusiveNonblock) {
        Ok(mut held) => {
            // Who holds it, for the next one to say; the lock holds without it.
            let _ = held
                .set_len(0)
                .and_then(|()| held.rewind())
                .and_then(|()| writeln!(held, "{}", std::process::id()));
            Ok(DirLock { held: Some(held) })
        }
        Err((mut file, Errno::EWOULDBLOCK)) => {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let holder = match text.trim().parse::<u32>() {
                Ok(pid) => format!("process {pid}"),
                Err(_) => "a process that did not say which".to_owned(),
            };
            Err(ArchiveError::InUse {
                dir: dir.to_owned(),
                holder,
            })
        }
        Err((_, errno @ (Errno::ENOLCK | Errno::EOPNOTSUPP))) => {
            warn!(
                dir = %dir.display(),
                "the archive directory cannot be locked ({errno}): nothing keeps a second station off it"
            );
            Ok(DirLock { held: None })
        }
        Err((_, errno)) => Err(ArchiveError::io("lock", &path, errno.into())),
    }
}
