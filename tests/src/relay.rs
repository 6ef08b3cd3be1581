//! A fault-injecting TCP relay for link tests: put it between two Zenoh sessions and
//! stall, delay or cut what crosses it, as a flaky radio link would.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// What the relay does to the traffic, changeable while it runs.
#[derive(Debug, Default)]
pub struct Faults {
    /// Hold every byte (both ways) until cleared; connections stay open.
    stalled: AtomicBool,
    /// Extra delay per forwarded chunk, in milliseconds.
    delay_ms: AtomicU64,
    /// Bumped to close every open connection (a cut); new ones may follow.
    generation: AtomicU64,
    /// Connections accepted so far.
    pub accepted: AtomicU64,
}

/// A relay on a free loopback port forwarding to `upstream`.
#[derive(Debug)]
pub struct Relay {
    pub addr: SocketAddr,
    pub faults: Arc<Faults>,
    task: tokio::task::JoinHandle<()>,
}

impl Relay {
    pub async fn start(upstream: SocketAddr) -> std::io::Result<Relay> {
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let faults = Arc::new(Faults::default());
        let f = faults.clone();
        let task = tokio::spawn(async move {
            while let Ok((downstream, _)) = listener.accept().await {
                f.accepted.fetch_add(1, Ordering::Relaxed);
                let f = f.clone();
                tokio::spawn(async move {
                    if let Ok(upstream) = TcpStream::connect(upstream).await {
                        carry(downstream, upstream, &f).await;
                    }
                });
            }
        });
        Ok(Relay { addr, faults, task })
    }

    /// The endpoint Zenoh connects to.
    pub fn endpoint(&self) -> String {
        format!("tcp/{}", self.addr)
    }

    pub fn stall(&self, on: bool) {
        self.faults.stalled.store(on, Ordering::SeqCst);
    }

    pub fn delay(&self, delay: Duration) {
        let ms = u64::try_from(delay.as_millis()).unwrap_or(u64::MAX);
        self.faults.delay_ms.store(ms, Ordering::SeqCst);
    }

    /// Closes every connection now open.
    pub fn cut(&self) {
        self.faults.generation.fetch_add(1, Ordering::SeqCst);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.task.abort();
        self.cut();
    }
}

/// Both directions of one connection until either side closes or the link is cut.
async fn carry(downstream: TcpStream, upstream: TcpStream, faults: &Faults) {
    let _ = downstream.set_nodelay(true);
    let _ = upstream.set_nodelay(true);
    let generation = faults.generation.load(Ordering::SeqCst);
    let (down_read, down_write) = downstream.into_split();
    let (up_read, up_write) = upstream.into_split();
    tokio::select! {
        () = pump(down_read, up_write, faults, generation) => {}
        () = pump(up_read, down_write, faults, generation) => {}
    }
}

async fn pump(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    faults: &Faults,
    generation: u64,
) {
    let cut = || faults.generation.load(Ordering::SeqCst) != generation;
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        let read = tokio::select! {
            read = from.read(&mut buf) => read,
            () = wait_for(&cut) => return,
        };
        let n = match read {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        while faults.stalled.load(Ordering::SeqCst) {
            if cut() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let delay = faults.delay_ms.load(Ordering::SeqCst);
        if delay > 0 {
            tokio::time::sleep(Duration::from_millis(delay)).await;
        }
        if cut() || to.write_all(&buf[..n]).await.is_err() {
            return;
        }
    }
}

/// Resolves once `condition` holds (checked every millisecond).
async fn wait_for(condition: &impl Fn() -> bool) {
    while !condition() {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}
