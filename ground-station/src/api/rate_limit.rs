//! Token buckets for commands: one per connection (REST keep-alive or WebSocket) and one
//! per API token, on every command path. Source addresses are not identities: one
//! flooding client behind a NAT must not slow another. A stop is never limited.

use std::sync::Mutex;
use std::time::Instant;

/// Steady rate and burst of a bucket.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BucketConfig {
    pub per_second: f64,
    pub burst: f64,
}

impl BucketConfig {
    /// A bucket that starts full.
    pub fn full_bucket(&self) -> TokenBucket {
        TokenBucket {
            config: *self,
            tokens: self.burst,
            last: None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct TokenBucket {
    config: BucketConfig,
    tokens: f64,
    last: Option<Instant>,
}

impl TokenBucket {
    /// Takes one token at `now`; false when the bucket is empty.
    pub fn take(&mut self, now: Instant) -> bool {
        if let Some(last) = self.last {
            let refill = now.saturating_duration_since(last).as_secs_f64() * self.config.per_second;
            self.tokens = (self.tokens + refill).min(self.config.burst);
        }
        self.last = Some(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }

    /// Gives back a token taken when another limit then refused the command.
    fn give_back(&mut self) {
        self.tokens = (self.tokens + 1.0).min(self.config.burst);
    }
}

/// The station-wide part of the limits: the bucket of the station token. (The viewer
/// token cannot command at all.) Per-connection buckets live with the connections.
#[derive(Debug)]
pub struct RateLimiter {
    pub per_connection: BucketConfig,
    per_token: Mutex<TokenBucket>,
}

impl RateLimiter {
    pub fn new(per_connection: BucketConfig, per_token: BucketConfig) -> Self {
        RateLimiter {
            per_connection,
            per_token: Mutex::new(per_token.full_bucket()),
        }
    }

    /// Takes a token from the connection's bucket and from the token's; false (and
    /// neither spent) when either is empty.
    pub fn allow(&self, connection: &Mutex<TokenBucket>, now: Instant) -> bool {
        let mut connection = connection.lock().unwrap_or_else(|p| p.into_inner());
        if !connection.take(now) {
            return false;
        }
        let mut token = self.per_token.lock().unwrap_or_else(|p| p.into_inner());
        if token.take(now) {
            true
        } else {
            connection.give_back();
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    const CONNECTION: BucketConfig = BucketConfig {
        per_second: 10.0,
        burst: 5.0,
    };

    #[test]
    fn a_burst_then_the_steady_rate_per_connection() {
        let limiter = RateLimiter::new(
            CONNECTION,
            BucketConfig {
                per_second: 1000.0,
                burst: 1000.0,
            },
        );
        let (a, b) = (
            Mutex::new(CONNECTION.full_bucket()),
            Mutex::new(CONNECTION.full_bucket()),
        );
        let t = Instant::now();
        assert!((0..5).all(|_| limiter.allow(&a, t)));
        assert!(!limiter.allow(&a, t));
        assert!(limiter.allow(&b, t), "connections have their own buckets");
        assert!(limiter.allow(&a, t + Duration::from_millis(100)));
        assert!(!limiter.allow(&a, t + Duration::from_millis(100)));
    }

    #[test]
    fn the_token_bucket_bounds_all_connections_together() {
        let limiter = RateLimiter::new(
            CONNECTION,
            BucketConfig {
                per_second: 1.0,
                burst: 3.0,
            },
        );
        let t = Instant::now();
        let connections: Vec<_> = (0..5)
            .map(|_| Mutex::new(CONNECTION.full_bucket()))
            .collect();
        let allowed = connections.iter().filter(|c| limiter.allow(c, t)).count();
        assert_eq!(
            allowed, 3,
            "fresh connections do not escape the token's limit"
        );
        // A refusal by the token's bucket does not cost the connection a token.
        let limiter = RateLimiter::new(
            CONNECTION,
            BucketConfig {
                per_second: 1.0,
                burst: 1.0,
            },
        );
        let c = Mutex::new(
            BucketConfig {
                per_second: 0.0,
                burst: 2.0,
            }
            .full_bucket(),
        );
        assert!(limiter.allow(&c, t));
        assert!(!limiter.allow(&c, t));
        assert!(!limiter.allow(&c, t));
        assert!(limiter.allow(&c, t + Duration::from_secs(1)));
    }
}
