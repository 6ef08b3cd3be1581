//! How fast operators' actions on the archive are taken: markers and mission starts,
//! each a station-wide token bucket (one mission file, one limit), 429 `rate_limited`
//! past it. Commands have their own limits (`rate_limit.rs`), per connection and token.

use super::error::ApiError;
use super::{BucketConfig, TokenBucket};
use axum::http::StatusCode;
use std::sync::Mutex;
use std::time::Instant;

/// Markers a station takes: a steady 10 a second, 50 at once. An operator marks a
/// handful a minute; a script posting in a loop would otherwise fill the archive
/// writer's queue, where states are dropped first.
pub const MARKER_RATE: BucketConfig = BucketConfig {
    per_second: 10.0,
    burst: 50.0,
};

/// Missions a station starts on request: one a second, 10 at once. Each closes a file
/// and opens another; a script starting them in a loop made 200 files in 4 s, each a
/// mission `GET /missions` lists for ever after.
pub const MISSION_START_RATE: BucketConfig = BucketConfig {
    per_second: 1.0,
    burst: 10.0,
};

/// A station-wide bucket for an operator's action on the archive (one mission file, one
/// limit): markers, mission starts.
#[derive(Debug)]
pub struct ArchiveActionLimit {
    bucket: Mutex<TokenBucket>,
    rate: BucketConfig,
    /// What is limited, for the refusal ("markers").
    what: &'static str,
}

impl ArchiveActionLimit {
    pub fn new(rate: BucketConfig, what: &'static str) -> Self {
        ArchiveActionLimit {
            bucket: Mutex::new(rate.full_bucket()),
            rate,
            what,
        }
    }

    /// Takes one action's place now, or says why not (429 `rate_limited`).
    pub(super) fn take(&self) -> Result<(), ApiError> {
        let mut bucket = self.bucket.lock().unwrap_or_else(|p| p.into_inner());
        if bucket.take(Instant::now()) {
            return Ok(());
        }
        Err(ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            crate::api::error::RATE_LIMITED,
            format!(
                "too many {}: a station takes {} a second ({} at once); slow down",
                self.what, self.rate.per_second, self.rate.burst
            ),
        ))
    }
}

/// The station's limits on operators' archive actions.
#[derive(Debug)]
pub struct ArchiveLimits {
    pub markers: ArchiveActionLimit,
    pub mission_starts: ArchiveActionLimit,
}

impl Default for ArchiveLimits {
    fn default() -> Self {
        ArchiveLimits {
            markers: ArchiveActionLimit::new(MARKER_RATE, "markers"),
            mission_starts: ArchiveActionLimit::new(MISSION_START_RATE, "missions started"),
        }
    }
}
