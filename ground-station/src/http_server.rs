//! The API's own accept loop, so that the operator's stop always gets through.
//!
//! `axum::serve` accepts without limit and never times a connection out: 240 silent
//! sockets under a 256-descriptor limit locked the operator out while a robot drove.
//! Here every connection is registered; headers must arrive within
//! `header_read_timeout`; a connection with no bytes either way for `idle_timeout` is
//! closed; and at `max_connections` (or when accept fails for want of descriptors) the
//! connection quiet for longest is closed to make room, so a new client, the operator
//! with a stop, is served rather than queued behind sockets that say nothing.

use axum::extract::ConnectInfo;
use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::HashMap;
use std::future::Future;
use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{watch, Notify};
use tower::Service;
use tracing::{debug, warn};

/// How the accept loop bounds its clients.
#[derive(Debug, Clone, Copy)]
pub struct HttpLimits {
    pub max_connections: usize,
    pub header_read_timeout: Duration,
    pub idle_timeout: Duration,
    /// TLS handshakes must finish within this.
    pub handshake_timeout: Duration,
}

impl Default for HttpLimits {
    fn default() -> Self {
        HttpLimits {
            max_connections: 512,
            header_read_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(60),
            handshake_timeout: crate::tls::HANDSHAKE_TIMEOUT,
        }
    }
}

impl HttpLimits {
    /// The connection cap for a process allowed `fd_limit` descriptors: a quarter and at
    /// least 64 are kept for Zenoh, the archive and the logs, and at least 8 clients.
    pub fn max_connections_for_fd_limit(fd_limit: u64) -> usize {
        let reserve = (fd_limit / 4).max(64);
        let usable = fd_limit.saturating_sub(reserve).max(8);
        usize::try_from(usable).unwrap_or(usize::MAX).min(4096)
    }
}

/// One client connection as handlers see it (a request extension): its own command
/// bucket lives here, so a flooding client slows only itself.
#[derive(Debug)]
pub struct Connection {
    pub id: u64,
    pub peer: SocketAddr,
    last_activity_ms: AtomicU64,
    close: Notify,
    pub commands: Mutex<crate::api::TokenBucket>,
}

impl Connection {
    fn touch(&self, clock: &Clock) {
        self.last_activity_ms
            .store(clock.now_ms(), Ordering::Relaxed);
    }
}

/// Milliseconds since the server started, cheap enough to read on every read/write.
#[derive(Debug, Clone, Copy)]
struct Clock(Instant);

impl Clock {
    fn now_ms(&self) -> u64 {
        u64::try_from(self.0.elapsed().as_millis()).unwrap_or(u64::MAX)
    }
}

#[derive(Debug)]
struct Registry {
    clock: Clock,
    next_id: AtomicU64,
    open: Mutex<HashMap<u64, Arc<Connection>>>,
    evicted: AtomicU64,
    bucket: crate::api::BucketConfig,
}

impl Registry {
    fn open(&self) -> std::sync::MutexGuard<'_, HashMap<u64, Arc<Connection>>> {
        self.open.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Closes the connection that has been quiet longest; false when there is none.
    fn evict_quietest(&self) -> bool {
        let open = self.open();
        let quietest = open
            .values()
            .min_by_key(|c| c.last_activity_ms.load(Ordering::Relaxed));
        match quietest {
            Some(connection) => {
                connection.close.notify_one();
                self.evicted.fetch_add(1, Ordering::Relaxed);
                debug!(peer = %connection.peer, "closing the quietest connection to make room");
                true
            }
            None => false,
        }
    }

    fn register(&self, peer: SocketAddr, max: usize) -> Arc<Connection> {
        if self.open().len() >= max {
            self.evict_quietest();
        }
        let connection = Arc::new(Connection {
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            peer,
            last_activity_ms: AtomicU64::new(self.clock.now_ms()),
            close: Notify::new(),
            commands: Mutex::new(self.bucket.full_bucket()),
        });
        self.open().insert(connection.id, connection.clone());
        connection
    }

    fn remove(&self, id: u64) {
        self.open().remove(&id);
    }
}

/// What the server answers with: the API once it is up, a stand-in while the station
/// starts (so that probes learn it is starting rather than find the port closed).
#[derive(Debug, Clone)]
pub struct Routes {
    starting: Router,
    live: Arc<std::sync::OnceLock<Router>>,
}

impl Routes {
    /// `starting` until the returned cell is set, then what it holds.
    pub fn staged(starting: Router) -> (Routes, Arc<std::sync::OnceLock<Router>>) {
        let live = Arc::new(std::sync::OnceLock::new());
        (
            Routes {
                starting,
                live: live.clone(),
            },
            live,
        )
    }

    fn current(&self) -> Router {
        self.live.get().unwrap_or(&self.starting).clone()
    }
}

/// Serves `router` on `listener` (TLS when `tls` is given) until `shutdown` resolves;
/// then stops accepting, lets requests in flight finish for up to 5 s, and returns.
pub async fn serve(
    listener: TcpListener,
    tls: Option<Arc<rustls::ServerConfig>>,
    router: Routes,
    limits: HttpLimits,
    bucket: crate::api::BucketConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> io::Result<()> {
    let registry = Arc::new(Registry {
        clock: Clock(Instant::now()),
        next_id: AtomicU64::new(1),
        open: Mutex::new(HashMap::new()),
        evicted: AtomicU64::new(0),
        bucket,
    });
    let acceptor = tls.map(tokio_rustls::TlsAcceptor::from);
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = tokio::task::JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            () = &mut shutdown => break,
            accepted = listener.accept() => accepted,
        };
        let (stream, peer) = match accepted {
            Ok(accepted) => accepted,
            Err(e) => {
                // Out of descriptors: free one by closing the quietest client, rather
                // than leave every new client (the stop among them) in the backlog.
                warn!("accept failed: {e}; closing the quietest connection");
                registry.evict_quietest();
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        };
        // Reap finished connection tasks so the set does not grow.
        while tasks.try_join_next().is_some() {}
        if let Err(e) = stream.set_nodelay(true) {
            debug!("cannot set TCP_NODELAY: {e}");
        }
        let connection = registry.register(peer, limits.max_connections);
        let (registry, router, acceptor, stop) = (
            registry.clone(),
            router.clone(),
            acceptor.clone(),
            stop_rx.clone(),
        );
        tasks.spawn(async move {
            serve_connection(
                stream,
                acceptor,
                router,
                limits,
                &registry,
                &connection,
                stop,
            )
            .await;
            registry.remove(connection.id);
        });
    }
    let _ = stop_tx.send(true);
    drop(listener);
    let drained = tokio::time::timeout(Duration::from_secs(5), async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    if drained.is_err() {
        debug!("connections still open after 5 s; closing them");
        tasks.abort_all();
    }
    Ok(())
}

async fn serve_connection(
    stream: TcpStream,
    acceptor: Option<tokio_rustls::TlsAcceptor>,
    router: Routes,
    limits: HttpLimits,
    registry: &Registry,
    connection: &Arc<Connection>,
    stop: watch::Receiver<bool>,
) {
    let peer = connection.peer;
    match acceptor {
        None => serve_http(stream, router, limits, registry, connection, stop).await,
        Some(acceptor) => {
            let handshake = tokio::select! {
                handshake = tokio::time::timeout(limits.handshake_timeout, acceptor.accept(stream)) => handshake,
                () = connection.close.notified() => return,
            };
            match handshake {
                Ok(Ok(tls)) => serve_http(tls, router, limits, registry, connection, stop).await,
                Ok(Err(e)) => debug!(%peer, "TLS handshake failed: {e}"),
                Err(_) => debug!(%peer, "TLS handshake timed out"),
            }
        }
    }
}

async fn serve_http<T>(
    io: T,
    router: Routes,
    limits: HttpLimits,
    registry: &Registry,
    connection: &Arc<Connection>,
    mut stop: watch::Receiver<bool>,
) where
    T: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let io = Tracked {
        inner: io,
        connection: connection.clone(),
        clock: registry.clock,
    };
    let (peer, handle) = (connection.peer, connection.clone());
    let service =
        hyper::service::service_fn(move |mut request: hyper::Request<hyper::body::Incoming>| {
            request.extensions_mut().insert(ConnectInfo(peer));
            request.extensions_mut().insert(handle.clone());
            let mut router = router.current();
            async move { router.call(request.map(axum::body::Body::new)).await }
        });
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout)
        // Large enough that our own checks answer 414/431 in the API's JSON format
        // before hyper's parser refuses with a bare status.
        .max_buf_size(128 * 1024)
        .max_headers(200);
    let conn = builder
        .serve_connection(TokioIo::new(io), service)
        .with_upgrades();
    tokio::pin!(conn);
    let mut idle_check = tokio::time::interval(limits.idle_timeout / 4);
    idle_check.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let idle_ms = u64::try_from(limits.idle_timeout.as_millis()).unwrap_or(u64::MAX);
    let mut stopping = false;
    loop {
        tokio::select! {
            result = conn.as_mut() => {
                if let Err(e) = result {
                    debug!(peer = %connection.peer, "connection ended: {e}");
                }
                return;
            }
            () = connection.close.notified() => return,
            changed = stop.changed(), if !stopping => {
                stopping = true;
                if changed.is_ok() {
                    conn.as_mut().graceful_shutdown();
                }
            }
            _ = idle_check.tick() => {
                let quiet = registry
                    .clock
                    .now_ms()
                    .saturating_sub(connection.last_activity_ms.load(Ordering::Relaxed));
                if quiet >= idle_ms {
                    debug!(peer = %connection.peer, "closing a connection idle for {quiet} ms");
                    return;
                }
            }
        }
    }
}

/// The connection's I/O, noting when bytes last moved either way.
struct Tracked<T> {
    inner: T,
    connection: Arc<Connection>,
    clock: Clock,
}

impl<T: AsyncRead + Unpin> AsyncRead for Tracked<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let before = buf.filled().len();
        let result = Pin::new(&mut self.inner).poll_read(cx, buf);
        if matches!(result, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            self.connection.touch(&self.clock);
        }
        result
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Tracked<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let result = Pin::new(&mut self.inner).poll_write(cx, buf);
        if matches!(result, Poll::Ready(Ok(n)) if n > 0) {
            self.connection.touch(&self.clock);
        }
        result
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let result = Pin::new(&mut self.inner).poll_write_vectored(cx, bufs);
        if matches!(result, Poll::Ready(Ok(n)) if n > 0) {
            self.connection.touch(&self.clock);
        }
        result
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

/// Raises this process's soft limit on open files to its hard limit, where allowed;
/// returns the soft limit now in force (for the connection cap).
pub fn raise_fd_limit() -> Option<u64> {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    let (soft, hard) = getrlimit(Resource::RLIMIT_NOFILE).ok()?;
    if soft < hard && setrlimit(Resource::RLIMIT_NOFILE, hard, hard).is_ok() {
        return Some(hard);
    }
    Some(soft)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_connection_cap_leaves_descriptors_for_the_rest() {
        assert_eq!(HttpLimits::max_connections_for_fd_limit(256), 192);
        assert_eq!(HttpLimits::max_connections_for_fd_limit(100), 36);
        assert_eq!(HttpLimits::max_connections_for_fd_limit(10), 8);
        assert_eq!(HttpLimits::max_connections_for_fd_limit(1 << 20), 4096);
    }
}
