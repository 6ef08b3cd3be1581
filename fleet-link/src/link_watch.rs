//! Says in the log when a session's Zenoh links come and go.
//!
//! Zenoh retries a `--connect` endpoint quietly in peer mode: a mistyped router address,
//! or a name that does not resolve, left a robot "up" and alone with nothing in its log.
//! [`watch`] polls the session's routers and peers, logs the first link and every loss
//! of the last one, and while connect endpoints are set but nothing answers warns after
//! a few seconds (then less and less often), naming the endpoints and any that does not
//! resolve. A session that only listens waits for others without warnings: a robot
//! waiting for its station is normal.

use std::time::Duration;
use tracing::{info, warn};

/// How often the watch looks at the session's links.
const POLL: Duration = Duration::from_millis(500);
/// The first warning without a link, then each one twice as late, up to `LAST_INTERVAL`.
const FIRST_WARNING: Duration = Duration::from_secs(5);
const LAST_INTERVAL: Duration = Duration::from_secs(300);
/// How long a name lookup may take before the warning goes out without its answer.
const LOOKUP_TIMEOUT: Duration = Duration::from_secs(2);

/// What the log should say after one look at the links.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkNote {
    /// The first link since start or since the last one was lost.
    Linked { routers: usize, peers: usize },
    /// The last link went away.
    Lost,
    /// Still no link, `for_s` seconds after start or after the loss.
    StillUnlinked { for_s: u64 },
}

/// The watch's memory: synchronous, fed with the time since start.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkLog {
    linked: bool,
    unlinked_since: Duration,
    next_warning: Duration,
    interval: Duration,
}

impl Default for LinkLog {
    fn default() -> Self {
        LinkLog {
            linked: false,
            unlinked_since: Duration::ZERO,
            next_warning: FIRST_WARNING,
            interval: FIRST_WARNING,
        }
    }
}

impl LinkLog {
    /// One look at `now` (since start): the session has `routers` and `peers`.
    pub fn observe(&mut self, now: Duration, routers: usize, peers: usize) -> Option<LinkNote> {
        let linked = routers + peers > 0;
        match (self.linked, linked) {
            (false, true) => {
                self.linked = true;
                Some(LinkNote::Linked { routers, peers })
            }
            (true, false) => {
                self.linked = false;
                self.unlinked_since = now;
                self.interval = FIRST_WARNING;
                self.next_warning = now + FIRST_WARNING;
                Some(LinkNote::Lost)
            }
            (false, false) if now >= self.next_warning => {
                self.interval = (self.interval * 2).min(LAST_INTERVAL);
                self.next_warning = now + self.interval;
                Some(LinkNote::StillUnlinked {
                    for_s: (now - self.unlinked_since).as_secs(),
                })
            }
            _ => None,
        }
    }
}

/// The connect endpoints of `config` for its mode (Zenoh's defaults are per mode).
pub fn connect_endpoints(config: &zenoh::Config) -> Vec<String> {
    let mode = config
        .get_json("mode")
        .ok()
        .and_then(|m| serde_json::from_str::<Option<String>>(&m).ok().flatten())
        .unwrap_or_else(|| "peer".to_owned());
    let Ok(json) = config.get_json("connect/endpoints") else {
        return Vec::new();
    };
    let value = match serde_json::from_str::<serde_json::Value>(&json) {
        Ok(serde_json::Value::Object(mut by_mode)) => by_mode.remove(&mode),
        Ok(value) => Some(value),
        Err(_) => None,
    };
    match value {
        Some(serde_json::Value::Array(list)) => list
            .into_iter()
            .filter_map(|e| e.as_str().map(str::to_owned))
            .collect(),
        _ => Vec::new(),
    }
}

/// The host and port an IP endpoint (`tcp/HOST:PORT`, `tls/[::1]:7447#…`) names; `None`
/// for other locators (a Unix socket, a serial line) and for a literal address, which
/// needs no lookup.
pub fn host_to_resolve(endpoint: &str) -> Option<(String, u16)> {
    let (protocol, rest) = endpoint.split_once('/')?;
    if !matches!(protocol, "tcp" | "tls" | "udp" | "quic" | "ws") {
        return None;
    }
    let address = rest.split(['?', '#']).next()?;
    let (host, port) = address.rsplit_once(':')?;
    let port = port.parse().ok()?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() || host.parse::<std::net::IpAddr>().is_ok() {
        return None;
    }
    Some((host.to_owned(), port))
}

/// Why the hosts among `endpoints` that do not resolve do not: "cannot resolve
/// no-such-host.invalid (…)", one per host, for the warning.
async fn lookup_failures(endpoints: &[String]) -> Vec<String> {
    let mut failures = Vec::new();
    for (host, port) in endpoints.iter().filter_map(|e| host_to_resolve(e)) {
        let looked_up = tokio::time::timeout(
            LOOKUP_TIMEOUT,
            tokio::net::lookup_host((host.as_str(), port)),
        )
        .await;
        match looked_up {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => failures.push(format!("cannot resolve {host} ({e})")),
            Err(_) => failures.push(format!(
                "cannot resolve {host} (no answer within {} s)",
                LOOKUP_TIMEOUT.as_secs()
            )),
        }
    }
    failures
}

/// How many routers and peers the session is linked to now.
pub async fn link_counts(session: &zenoh::Session) -> (usize, usize) {
    let info = session.info();
    (
        info.routers_zid().await.count(),
        info.peers_zid().await.count(),
    )
}

/// Opens a session on `config` with its [`watch`] running (on the current tokio
/// runtime; it ends with the session); `observe` is told the links at every look.
pub async fn open_watched(
    config: zenoh::Config,
    observe: impl FnMut(usize, usize) + Send + 'static,
) -> zenoh::Result<zenoh::Session> {
    let connect = connect_endpoints(&config);
    let session = zenoh::open(config).await?;
    tokio::spawn(watch(session.clone(), connect, observe));
    Ok(session)
}

/// Logs the session's links as they come and go, until the session closes (or for
/// ever: spawn it and let it end with the program). `connect` is what the session
/// tries to reach ([`connect_endpoints`]); `observe(routers, peers)` is called at every
/// look (for a metric), and must not block.
pub async fn watch(
    session: zenoh::Session,
    connect: Vec<String>,
    mut observe: impl FnMut(usize, usize) + Send + 'static,
) {
    let start = tokio::time::Instant::now();
    let mut log = LinkLog::default();
    let mut poll = tokio::time::interval(POLL);
    poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    while !session.is_closed() {
        poll.tick().await;
        let (routers, peers) = link_counts(&session).await;
        observe(routers, peers);
        let Some(note) = log.observe(start.elapsed(), routers, peers) else {
            continue;
        };
        match note {
            LinkNote::Linked { routers, peers } => {
                info!("linked to the Zenoh network: {routers} router(s), {peers} peer(s)");
            }
            LinkNote::Lost if connect.is_empty() => {
                info!("no Zenoh link now: waiting for a router or peer to connect");
            }
            LinkNote::Lost => warn!("lost every Zenoh link; trying {} again", connect.join(", ")),
            LinkNote::StillUnlinked { .. } if connect.is_empty() => {}
            LinkNote::StillUnlinked { for_s } => {
                let failures = lookup_failures(&connect).await;
                let why = if failures.is_empty() {
                    String::new()
                } else {
                    format!(": {}", failures.join("; "))
                };
                warn!(
                    "no Zenoh link for {for_s} s; still trying {}{why}",
                    connect.join(", ")
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(seconds: f64) -> Duration {
        Duration::from_secs_f64(seconds)
    }

    #[test]
    fn warns_after_five_seconds_alone_then_less_and_less_often() {
        let mut log = LinkLog::default();
        let mut warnings = Vec::new();
        for tenth in 0..=1000 {
            let now = s(f64::from(tenth) / 10.0);
            if let Some(note) = log.observe(now, 0, 0) {
                warnings.push((now.as_secs(), note));
            }
        }
        let at: Vec<u64> = warnings.iter().map(|(t, _)| *t).collect();
        assert_eq!(at, [5, 15, 35, 75], "{warnings:?}");
        assert_eq!(warnings[1].1, LinkNote::StillUnlinked { for_s: 15 });
    }

    #[test]
    fn says_when_linked_and_when_the_last_link_goes() {
        let mut log = LinkLog::default();
        assert_eq!(log.observe(s(0.5), 0, 0), None);
        assert_eq!(
            log.observe(s(1.0), 1, 2),
            Some(LinkNote::Linked {
                routers: 1,
                peers: 2
            })
        );
        // More or fewer peers while linked: nothing to say.
        assert_eq!(log.observe(s(1.5), 0, 1), None);
        assert_eq!(log.observe(s(60.0), 0, 0), Some(LinkNote::Lost));
        // Alone again: the first warning five seconds after the loss, not after start.
        assert_eq!(log.observe(s(64.5), 0, 0), None);
        assert_eq!(
            log.observe(s(65.0), 0, 0),
            Some(LinkNote::StillUnlinked { for_s: 5 })
        );
        assert_eq!(
            log.observe(s(66.0), 1, 0),
            Some(LinkNote::Linked {
                routers: 1,
                peers: 0
            })
        );
    }

    #[test]
    fn only_host_names_are_looked_up() {
        assert_eq!(
            host_to_resolve("tcp/router.site:7447"),
            Some(("router.site".to_owned(), 7447))
        );
        assert_eq!(
            host_to_resolve("tls/router.site:7447#root_ca_certificate=ca.pem"),
            Some(("router.site".to_owned(), 7447))
        );
        assert_eq!(host_to_resolve("tcp/10.0.0.1:7447"), None);
        assert_eq!(host_to_resolve("tcp/[::1]:7447"), None);
        assert_eq!(host_to_resolve("unixsock-stream//tmp/zenoh.sock"), None);
        assert_eq!(host_to_resolve("tcp/router.site"), None);
        // Not an address: a name, and one that cannot resolve.
        assert_eq!(
            host_to_resolve("tcp/999.1.1.1:7447"),
            Some(("999.1.1.1".to_owned(), 7447))
        );
    }

    #[test]
    fn connect_endpoints_are_the_modes_own() {
        let args = crate::ZenohArgs {
            connect: vec!["tcp/10.0.0.1:7447".into(), "tcp/router.site:7447".into()],
            ..crate::ZenohArgs::default()
        };
        assert_eq!(
            connect_endpoints(&args.to_config().unwrap()),
            ["tcp/10.0.0.1:7447", "tcp/router.site:7447"]
        );
        let listening = crate::ZenohArgs {
            listen: vec!["tcp/127.0.0.1:0".into()],
            ..crate::ZenohArgs::default()
        };
        assert!(connect_endpoints(&listening.to_config().unwrap()).is_empty());
    }
}
