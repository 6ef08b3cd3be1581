//! The smallest HTTP/1.1 server that Prometheus scrapes: `GET /metrics` (and `HEAD`)
//! and nothing else, one request per connection. The agent needs no web framework for it (an agent
//! build stays small), and every limit is explicit: the request head is at most 8 KiB and
//! must arrive within 5 s, the answer must be taken within 10 s (a fleet's is megabytes:
//! a scraper that stops reading would otherwise hold its place for ever), and at most 8
//! scrapes run at once (more are closed at once).
//! Scrapes run on the async runtime, never on the control thread.

use super::{AgentMetrics, CONTENT_TYPE};
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tracing::debug;

const MAX_HEAD: usize = 8 * 1024;
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);
/// Prometheus's own default scrape timeout.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);
const MAX_SCRAPES: usize = 8;

/// Serves `metrics` on `listener` until `shutdown` resolves.
pub async fn run(
    listener: TcpListener,
    metrics: Arc<AgentMetrics>,
    shutdown: impl Future<Output = ()>,
) {
    let slots = Arc::new(Semaphore::new(MAX_SCRAPES));
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            () = &mut shutdown => return,
            accepted = listener.accept() => accepted,
        };
        let Ok((stream, peer)) = accepted else {
            // Out of descriptors and the like: wait, rather than spin.
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        let Ok(slot) = slots.clone().try_acquire_owned() else {
            debug!(%peer, "too many scrapes at once: closing");
            continue;
        };
        let metrics = metrics.clone();
        tokio::spawn(async move {
            let _slot = slot;
            if let Err(e) = answer(stream, &metrics, ANSWER_TIMEOUT).await {
                debug!(%peer, "metrics connection: {e}");
            }
        });
    }
}

/// Reads the request head; `None` if it is too long, cut short or too slow.
async fn read_head(stream: &mut (impl AsyncRead + Unpin)) -> Option<Vec<u8>> {
    let mut head = Vec::with_capacity(512);
    let mut buf = [0u8; 1024];
    let read = async {
        while !head.windows(4).any(|w| w == b"\r\n\r\n") {
            let n = stream.read(&mut buf).await.ok()?;
            if n == 0 || head.len() + n > MAX_HEAD {
                return None;
            }
            head.extend_from_slice(&buf[..n]);
        }
        Some(())
    };
    tokio::time::timeout(HEAD_TIMEOUT, read).await.ok()??;
    Some(head)
}

/// What the request line asks: the status line and body to answer.
fn route(head: &[u8], metrics: &AgentMetrics) -> (&'static str, &'static str, String) {
    let line = head.split(|&b| b == b'\r').next().unwrap_or_default();
    let line = String::from_utf8_lossy(line);
    let mut words = line.split(' ');
    let (method, target) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    let path = target.split('?').next().unwrap_or("");
    let text = "text/plain; charset=utf-8";
    match (method, path) {
        ("GET" | "HEAD", "/metrics") => match metrics.encode() {
            Ok(body) => ("200 OK", CONTENT_TYPE, body),
            Err(e) => (
                "500 Internal Server Error",
                text,
                format!("cannot encode the metrics: {e}\n"),
            ),
        },
        (_, "/metrics") => (
            "405 Method Not Allowed",
            text,
            "only GET (or HEAD) /metrics\n".to_owned(),
        ),
        _ => (
            "404 Not Found",
            text,
            "the agent serves only GET /metrics\n".to_owned(),
        ),
    }
}

async fn answer(
    mut stream: impl AsyncRead + AsyncWrite + Unpin,
    metrics: &AgentMetrics,
    within: Duration,
) -> std::io::Result<()> {
    let Some(head) = read_head(&mut stream).await else {
        let refusal = "HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\nconnection: close\r\n\r\n";
        return stream.write_all(refusal.as_bytes()).await;
    };
    let (status, content_type, body) = route(&head, metrics);
    // A 405 names the methods there are, as HTTP asks of it.
    let allow = if status.starts_with("405") {
        "allow: GET, HEAD\r\n"
    } else {
        ""
    };
    // HEAD has the GET's head, its length included, and no body.
    let length = body.len();
    let body = if head.starts_with(b"HEAD ") {
        ""
    } else {
        &body
    };
    let response = format!(
        "HTTP/1.1 {status}\r\ncontent-type: {content_type}\r\ncontent-length: {length}\r\n{allow}connection: close\r\n\r\n{body}"
    );
    let sent = async {
        stream.write_all(response.as_bytes()).await?;
        stream.shutdown().await
    };
    tokio::time::timeout(within, sent).await.map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            format!("the scraper took less than the answer in {within:?}: closed"),
        )
    })?
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 100-robot fleet's metrics, and a scrape of them asked for over a pipe of 1 KiB
    /// (the answer is some 100 KiB): the scraper's end and the agent's.
    async fn scraping_a_fleet() -> (
        AgentMetrics,
        tokio::io::DuplexStream,
        tokio::io::DuplexStream,
    ) {
        let ids: Vec<String> = (1..=100).map(|i| format!("r{i}")).collect();
        let (mut scraper, agent) = tokio::io::duplex(1024);
        scraper
            .write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
            .await
            .unwrap();
        (AgentMetrics::fleet(&ids), scraper, agent)
    }

    #[tokio::test]
    async fn a_scraper_that_stops_reading_is_closed_after_the_answer_timeout() {
        // The scraper never reads.
        let (metrics, scraper, agent) = scraping_a_fleet().await;
        let started = std::time::Instant::now();
        let within = Duration::from_millis(200);
        let outcome =
            tokio::time::timeout(Duration::from_secs(20), answer(agent, &metrics, within))
                .await
                .expect("the answer gave up on its own");
        let error = outcome.unwrap_err();
        assert_eq!(error.kind(), std::io::ErrorKind::TimedOut, "{error}");
        assert!(started.elapsed() >= within);
        drop(scraper);
    }

    #[tokio::test]
    async fn a_fleet_scrape_that_is_read_arrives_whole() {
        let (metrics, mut scraper, agent) = scraping_a_fleet().await;
        let server =
            tokio::spawn(async move { answer(agent, &metrics, Duration::from_secs(10)).await });
        let mut response = String::new();
        scraper.read_to_string(&mut response).await.unwrap();
        server.await.unwrap().unwrap();
        assert!(
            response.starts_with("HTTP/1.1 200 OK\r\n"),
            "{response:.200}"
        );
        assert!(response.contains("vibrobot_agent_odometry_meters{robot=\"r100\"} 0.0\n"));
        assert!(response.ends_with("# EOF\n"));
    }

    /// What the agent answers `request` with, whole.
    async fn answered(request: &[u8]) -> String {
        let metrics = AgentMetrics::new("r1");
        let (mut client, agent) = tokio::io::duplex(64 * 1024);
        client.write_all(request).await.unwrap();
        answer(agent, &metrics, Duration::from_secs(10))
            .await
            .unwrap();
        let mut response = String::new();
        client.read_to_string(&mut response).await.unwrap();
        response
    }

    /// HEAD is answered as GET is, without the body (HTTP asks it of every GET route;
    /// `curl -I` and uptime checkers send it), and a 405 names the methods there are in
    /// `Allow`, as HTTP asks. Until 2026-12-25 HEAD was a 405, and no 405 said `Allow`.
    #[tokio::test]
    async fn head_is_answered_as_get_without_the_body_and_a_405_says_allow() {
        let get = answered(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n").await;
        let (get_head, body) = get.split_once("\r\n\r\n").unwrap();
        let head = answered(b"HEAD /metrics HTTP/1.1\r\nHost: x\r\n\r\n").await;
        assert!(head.starts_with("HTTP/1.1 200 OK\r\n"), "{head}");
        assert!(head.ends_with("\r\n\r\n"), "a body after the head: {head}");
        let length = |head: &str| {
            head.lines()
                .find_map(|l| l.strip_prefix("content-length: "))
                .map(|n| n.trim().parse::<usize>().unwrap())
        };
        assert_eq!(length(get_head), Some(body.len()));
        // The same length as the GET's body (the metrics are the same but for nothing).
        assert_eq!(length(&head), Some(body.len()), "{head}");
        let post = answered(b"POST /metrics HTTP/1.1\r\nHost: x\r\n\r\n").await;
        assert!(post.starts_with("HTTP/1.1 405 "), "{post}");
        assert!(post.contains("\r\nallow: GET, HEAD\r\n"), "{post}");
    }

    #[test]
    fn only_get_metrics_is_served() {
        let metrics = AgentMetrics::new("r1");
        let (status, content_type, body) =
            route(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n", &metrics);
        assert_eq!(status, "200 OK");
        assert_eq!(content_type, CONTENT_TYPE);
        assert!(
            body.contains("vibrobot_agent_build_info{version=\"0.1.0\",robot=\"r1\"} 1"),
            "{body}"
        );
        assert!(body.ends_with("# EOF\n"), "{body}");
        assert_eq!(
            route(b"POST /metrics HTTP/1.1\r\n\r\n", &metrics).0,
            "405 Method Not Allowed"
        );
        assert_eq!(
            route(b"GET / HTTP/1.1\r\n\r\n", &metrics).0,
            "404 Not Found"
        );
        assert_eq!(route(b"\xff\xfe\r\n\r\n", &metrics).0, "404 Not Found");
    }
}
