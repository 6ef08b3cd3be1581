//! The station's stop as its WebSocket sessions (`/ws`, Foxglove) see it: each closes
//! with 1001, "going away", so that a console can tell a station that stopped from a
//! link that was lost, and the station waits a moment for those Close frames to go out.
//! Upgraded sockets are not the HTTP server's connections any more: its drain does not
//! reach them, and without this they were dropped (1006 at the client), or, in a
//! process that went on, left open.

use std::time::Duration;
use tokio::sync::watch;

/// The close code of a station that stops (RFC 6455 §7.4.1).
pub const CLOSE_GOING_AWAY: u16 = 1001;
pub const CLOSE_GOING_AWAY_REASON: &str = "the station is stopping";

/// How long a closing session's last frames (a Close among them) are given to go out:
/// a client that does not read is not waited for.
pub const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// How long the station waits for its sessions to have said so.
const SESSIONS_GRACE: Duration = Duration::from_secs(2);

/// Whether the station is stopping; each session holds a [`watch::Receiver`] of it.
#[derive(Debug)]
pub struct Closing(watch::Sender<bool>);

impl Default for Closing {
    fn default() -> Self {
        Closing(watch::Sender::new(false))
    }
}

impl Closing {
    /// For a session: held while it runs, it is how the station knows it has ended.
    pub fn watch(&self) -> watch::Receiver<bool> {
        self.0.subscribe()
    }

    /// The station stops: every session closes.
    pub fn begin(&self) {
        self.0.send_replace(true);
    }

    /// Until every session has ended (dropped its receiver), for at most a moment.
    pub async fn sessions_ended(&self) {
        let _ = tokio::time::timeout(SESSIONS_GRACE, self.0.closed()).await;
    }
}

/// Resolves once `stopping` says the station stops (or its sender is gone).
pub async fn stopped(stopping: &mut watch::Receiver<bool>) {
    let _ = stopping.wait_for(|stopping| *stopping).await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn sessions_see_the_stop_and_the_station_sees_them_end() {
        let closing = Closing::default();
        let mut session = closing.watch();
        let seen = tokio::spawn(async move {
            stopped(&mut session).await;
            // The session ends: its receiver goes with it.
        });
        closing.begin();
        tokio::time::timeout(Duration::from_secs(5), seen)
            .await
            .unwrap()
            .unwrap();
        tokio::time::timeout(Duration::from_secs(1), closing.sessions_ended())
            .await
            .unwrap();
        // A session that starts after the stop sees it at once.
        let mut late = closing.watch();
        tokio::time::timeout(Duration::from_secs(1), stopped(&mut late))
            .await
            .unwrap();
    }
}
