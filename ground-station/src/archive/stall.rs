//! A mission whose file stopped being written (a full disk, a file size limit, a lost
//! mount): the station goes on, counts what it cannot archive as lost, says so in
//! `/ready`, and goes on in a new file once the folder has room again.

use std::path::Path;
use std::time::{Duration, Instant};

/// How often a stalled mission looks for room for a new file.
pub const RETRY_EVERY: Duration = Duration::from_secs(5);

/// Free space a new file needs before the mission goes on in it: a few seconds of a
/// thousand robots, so that a disk on its last megabytes does not get a new broken file
/// every few seconds.
pub const MIN_FREE_BYTES: u64 = 32 * 1024 * 1024;

/// Why the mission's file stopped, and when it last looked for room.
#[derive(Debug)]
pub struct Stalled {
    /// What stopped the file: the system's own words (`No space left on device`).
    cause: String,
    /// Why the last look found no room for a new file, if it did not.
    in_the_way: Option<String>,
    last_try: Instant,
}

impl Stalled {
    pub fn new(cause: String, now: Instant) -> Stalled {
        Stalled {
            cause,
            in_the_way: None,
            last_try: now,
        }
    }

    /// Why the mission is not being written, in words.
    pub fn reason(&self) -> String {
        match &self.in_the_way {
            Some(in_the_way) => format!("{}; {in_the_way}", self.cause),
            None => self.cause.clone(),
        }
    }

    /// What the last look for room found in the way.
    pub fn still_in_the_way(&mut self, why: String) {
        self.in_the_way = Some(why);
    }

    /// Whether to look for room now (at most every [`RETRY_EVERY`]); looking counts.
    pub fn time_to_retry(&mut self, now: Instant) -> bool {
        if now.duration_since(self.last_try) < RETRY_EVERY {
            return false;
        }
        self.last_try = now;
        true
    }
}

/// Whether `dir` has room for a new mission file; why not, in words.
pub fn room_in(dir: &Path) -> Result<(), String> {
    let stats = nix::sys::statvfs::statvfs(dir)
        .map_err(|e| format!("cannot see the free space of {}: {e}", dir.display()))?;
    // The block count is a u32 on some targets.
    #[allow(clippy::useless_conversion)]
    let free = u64::from(stats.blocks_available()).saturating_mul(stats.fragment_size());
    if free >= MIN_FREE_BYTES {
        Ok(())
    } else {
        Err(format!(
            "{} has {} MiB free; a new mission file waits for {} MiB",
            dir.display(),
            free / (1024 * 1024),
            MIN_FREE_BYTES / (1024 * 1024)
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_looks_for_room_at_most_every_retry_period() {
        let start = Instant::now();
        let mut stalled = Stalled::new("full".into(), start);
        assert!(!stalled.time_to_retry(start + RETRY_EVERY / 2));
        assert!(stalled.time_to_retry(start + RETRY_EVERY));
        assert!(!stalled.time_to_retry(start + RETRY_EVERY + RETRY_EVERY / 2));
        assert!(stalled.time_to_retry(start + 2 * RETRY_EVERY));
    }

    #[test]
    fn the_reason_keeps_the_cause_and_adds_what_is_still_in_the_way() {
        let mut stalled = Stalled::new("No space left on device".into(), Instant::now());
        assert_eq!(stalled.reason(), "No space left on device");
        stalled.still_in_the_way("1 MiB free".into());
        stalled.still_in_the_way("2 MiB free".into());
        assert_eq!(stalled.reason(), "No space left on device; 2 MiB free");
    }

    #[test]
    fn the_room_of_a_folder_is_its_free_space() {
        let dir = tempfile::tempdir().unwrap();
        // The test machine's temporary folder has more than 32 MiB free.
        assert_eq!(room_in(dir.path()), Ok(()));
        let missing = dir.path().join("gone");
        assert!(room_in(&missing).unwrap_err().contains("cannot see"));
    }
}
