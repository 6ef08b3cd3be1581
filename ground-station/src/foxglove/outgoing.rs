//! What a Foxglove session sends goes through a queue to a writer task of its own, so
//! the session never waits on the client's socket. A client that stops reading (a
//! frozen panel, a laptop lid closed) fills its socket; its session still reads its
//! messages (a stop), runs its `cmd_vel` deadman and keeps its channels current.
//!
//! One FIFO queue keeps the order the protocol needs (an advertise before the data of
//! its channels, data before the unadvertise that ends it). Message Data may take only
//! the first [`DATA_ROOM`] places: the session takes no more from the client's feed
//! until there is room (so a slow client's states are thinned in its feed's lane, as
//! for `/ws`), and data offered beyond them is refused. The last [`CONTROL_RESERVE`]
//! places are for what must not be dropped: advertisements, statuses, pings, a close.
//! A client that fills those as well is so far behind that its session ends.

use crate::api::ws::{message_bytes, written, WRITE_BATCH};
use axum::extract::ws::Message;
use futures_util::{Sink, SinkExt};
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::sync::mpsc::{self, error::TrySendError};
use tokio::sync::Notify;
use tokio_util::task::AbortOnDropHandle;

/// Message Data waiting for the socket before the session takes no more from the feed.
pub const DATA_ROOM: usize = 256;
/// Places kept for messages that are never dropped.
pub const CONTROL_RESERVE: usize = 1024;

/// Why nothing more can be sent to this client.
#[derive(Debug, thiserror::Error)]
pub enum Gone {
    #[error("the connection to the client has ended")]
    Closed,
    #[error("the client has not read its last {CONTROL_RESERVE} control messages")]
    Behind,
}

/// The session's end of the queue.
pub struct Outgoing {
    queue: mpsc::Sender<Message>,
    /// Told by the writer whenever it has taken messages from the queue.
    room: Arc<Notify>,
}

/// The writer task; dropping it stops the writer.
pub type Writer = AbortOnDropHandle<()>;

impl Outgoing {
    /// Starts the writer on `sink`. It ends when the sink fails or when the `Outgoing`
    /// is dropped and everything queued is written.
    pub fn start<S>(sink: S, client: SocketAddr) -> (Outgoing, Writer)
    where
        S: Sink<Message> + Unpin + Send + 'static,
    {
        let (queue, waiting) = mpsc::channel(DATA_ROOM + CONTROL_RESERVE);
        let room = Arc::new(Notify::new());
        let writer =
            AbortOnDropHandle::new(tokio::spawn(write(sink, waiting, room.clone(), client)));
        (Outgoing { queue, room }, writer)
    }

    /// Queues a message that must not be dropped.
    pub fn send(&self, message: Message) -> Result<(), Gone> {
        self.queue.try_send(message).map_err(|e| match e {
            TrySendError::Full(_) => Gone::Behind,
            TrySendError::Closed(_) => Gone::Closed,
        })
    }

    /// Whether Message Data may be queued now.
    pub fn has_data_room(&self) -> bool {
        self.queue.capacity() > CONTROL_RESERVE
    }

    /// Resolves when Message Data may be queued.
    pub async fn data_room(&self) {
        // A wake-up given before `notified` was called is kept, so none is lost.
        while !self.has_data_room() {
            self.room.notified().await;
        }
    }

    /// Queues Message Data if there is room for it: false when it was refused.
    pub fn offer(&self, message: Message) -> Result<bool, Gone> {
        if self.queue.is_closed() {
            return Err(Gone::Closed);
        }
        if !self.has_data_room() {
            return Ok(false);
        }
        match self.queue.try_send(message) {
            Ok(()) => Ok(true),
            Err(TrySendError::Full(_)) => Ok(false),
            Err(TrySendError::Closed(_)) => Err(Gone::Closed),
        }
    }

    /// Resolves when the writer has ended (the socket failed).
    pub async fn closed(&self) {
        self.queue.closed().await
    }
}

async fn write<S>(
    mut sink: S,
    mut waiting: mpsc::Receiver<Message>,
    room: Arc<Notify>,
    client: SocketAddr,
) where
    S: Sink<Message> + Unpin,
{
    let mut batch = Vec::with_capacity(WRITE_BATCH);
    while waiting.recv_many(&mut batch, WRITE_BATCH).await > 0 {
        room.notify_one();
        let mut batch_bytes = 0;
        for message in batch.drain(..) {
            let bytes = message_bytes(&message);
            batch_bytes += bytes;
            if !written(client, bytes, sink.feed(message)).await {
                return;
            }
        }
        if !written(client, batch_bytes, sink.flush()).await {
            return;
        }
    }
    let _ = sink.close().await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures_util::StreamExt;
    use std::pin::Pin;
    use std::task::{Context, Poll};

    const CLIENT: SocketAddr =
        SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST), 9);

    fn text(n: usize) -> Message {
        Message::Text(n.to_string().into())
    }

    /// A socket whose client never reads: nothing is ever written.
    struct Deaf;

    impl Sink<Message> for Deaf {
        type Error = std::io::Error;
        fn poll_ready(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Pending
        }
        fn start_send(self: Pin<&mut Self>, _: Message) -> Result<(), Self::Error> {
            Ok(())
        }
        fn poll_flush(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Pending
        }
        fn poll_close(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Pending
        }
    }

    #[tokio::test]
    async fn everything_arrives_in_the_order_it_was_queued() {
        let (sink, mut written) = futures_channel_like();
        let (outgoing, writer) = Outgoing::start(sink, CLIENT);
        for n in 0..300 {
            if n % 3 == 0 {
                outgoing.send(text(n)).unwrap();
            } else {
                assert!(outgoing.offer(text(n)).unwrap());
            }
            // Written as it comes: the data room never fills.
            tokio::task::yield_now().await;
        }
        drop(outgoing);
        writer.await.unwrap();
        let mut seen = Vec::new();
        while let Some(message) = written.next().await {
            seen.push(message);
        }
        assert_eq!(seen, (0..300).map(text).collect::<Vec<_>>());
    }

    #[tokio::test]
    async fn a_deaf_clients_data_is_refused_and_its_control_kept_until_the_reserve_is_full() {
        let (outgoing, _writer) = Outgoing::start(Deaf, CLIENT);
        let offered = (0..DATA_ROOM + 500)
            .filter(|n| outgoing.offer(text(*n)).unwrap())
            .count();
        // The writer holds one batch it cannot write, which frees its places.
        assert!(
            (DATA_ROOM..=DATA_ROOM + WRITE_BATCH).contains(&offered),
            "{offered}"
        );
        tokio::task::yield_now().await;
        for n in 0..CONTROL_RESERVE {
            outgoing.send(text(n)).unwrap();
        }
        assert!(!outgoing.offer(text(0)).unwrap());
        let mut sent = 0;
        let behind = loop {
            match outgoing.send(text(sent)) {
                Ok(()) => sent += 1,
                Err(e) => break e,
            }
            assert!(sent <= DATA_ROOM + WRITE_BATCH, "never behind");
        };
        assert!(matches!(behind, Gone::Behind), "{behind}");
    }

    #[tokio::test]
    async fn a_full_data_room_is_told_when_the_writer_makes_room() {
        let (sink, mut written) = futures_channel_like();
        let (outgoing, _writer) = Outgoing::start(sink, CLIENT);
        while outgoing.offer(text(0)).unwrap() {}
        assert!(!outgoing.has_data_room());
        let timeout = std::time::Duration::from_secs(5);
        tokio::time::timeout(timeout, outgoing.data_room())
            .await
            .expect("no room was made");
        assert!(outgoing.offer(text(1)).unwrap());
        assert_eq!(written.next().await, Some(text(0)));
    }

    #[tokio::test]
    async fn a_failed_socket_ends_the_writer_and_the_session_hears_of_it() {
        let (sink, written) = futures_channel_like();
        drop(written);
        let (outgoing, _writer) = Outgoing::start(sink, CLIENT);
        outgoing.send(text(1)).unwrap();
        tokio::time::timeout(std::time::Duration::from_secs(5), outgoing.closed())
            .await
            .expect("the session was not told");
        assert!(matches!(outgoing.send(text(2)), Err(Gone::Closed)));
        assert!(matches!(outgoing.offer(text(3)), Err(Gone::Closed)));
    }

    /// A deaf client is let go after a write has waited `WRITE_STALL`, and not before:
    /// the session hears that its writer has ended and ends too. It had waited until its
    /// control reserve filled, at a ping each 15 s four hours and more.
    #[tokio::test(start_paused = true)]
    async fn a_client_that_takes_nothing_for_the_write_stall_is_let_go() {
        let (outgoing, _writer) = Outgoing::start(Deaf, CLIENT);
        outgoing.send(text(1)).unwrap();
        let before = crate::api::WRITE_STALL - std::time::Duration::from_millis(100);
        let limit = crate::api::ws::write_limit(1);
        let waited = tokio::time::timeout(before, outgoing.closed()).await;
        assert!(waited.is_err(), "let go before the write stall");
        tokio::time::timeout(
            limit - before + std::time::Duration::from_secs(1),
            outgoing.closed(),
        )
        .await
        .expect("a deaf client is still written to");
        assert!(matches!(outgoing.send(text(2)), Err(Gone::Closed)));
    }

    /// A client on a slow link that takes `bytes_per_s`: each flush takes what was fed
    /// at that rate.
    struct Slow {
        bytes_per_s: f64,
        fed: usize,
        taking: Option<Pin<Box<tokio::time::Sleep>>>,
        flushed: Arc<std::sync::atomic::AtomicUsize>,
    }

    impl Sink<Message> for Slow {
        type Error = std::io::Error;
        fn poll_ready(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
        fn start_send(mut self: Pin<&mut Self>, message: Message) -> Result<(), Self::Error> {
            self.fed += message.into_data().len();
            Ok(())
        }
        fn poll_flush(
            mut self: Pin<&mut Self>,
            cx: &mut Context<'_>,
        ) -> Poll<Result<(), Self::Error>> {
            if self.fed == 0 {
                return Poll::Ready(Ok(()));
            }
            let seconds = self.fed as f64 / self.bytes_per_s;
            let taking = self.taking.get_or_insert_with(|| {
                Box::pin(tokio::time::sleep(std::time::Duration::from_secs_f64(
                    seconds,
                )))
            });
            std::task::ready!(std::future::Future::poll(taking.as_mut(), cx));
            self.taking = None;
            let fed = std::mem::take(&mut self.fed);
            self.flushed
                .fetch_add(fed, std::sync::atomic::Ordering::Relaxed);
            Poll::Ready(Ok(()))
        }
        fn poll_close(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            self.poll_flush(cx)
        }
    }

    /// A large message (a fleet's advertisement is megabytes) to a client on a slow link
    /// that takes it, if slowly, is written, not cut at the write stall: until
    /// 2026-12-25, for an hour, 2 MB at 100 kB/s (20 s) ended the session at 10 s.
    #[tokio::test(start_paused = true)]
    async fn a_large_message_to_a_slow_client_is_written_not_cut() {
        let flushed = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let slow = Slow {
            bytes_per_s: 100_000.0,
            fed: 0,
            taking: None,
            flushed: flushed.clone(),
        };
        let (outgoing, _writer) = Outgoing::start(slow, CLIENT);
        let large = "x".repeat(2_000_000);
        outgoing.send(Message::Text(large.into())).unwrap();
        outgoing.send(text(1)).unwrap();
        let waited =
            tokio::time::timeout(std::time::Duration::from_secs(60), outgoing.closed()).await;
        assert!(
            waited.is_err(),
            "a slow client taking a large message was cut"
        );
        assert_eq!(
            flushed.load(std::sync::atomic::Ordering::Relaxed),
            2_000_001,
            "not everything was written"
        );
    }

    /// A sink into an unbounded channel, and the channel's other end.
    fn futures_channel_like() -> (
        impl Sink<Message, Error = std::io::Error> + Unpin + Send + 'static,
        impl futures_util::Stream<Item = Message> + Unpin,
    ) {
        let (sender, receiver) = mpsc::unbounded_channel::<Message>();
        let sink = futures_util::sink::unfold(sender, |sender, message: Message| async move {
            sender
                .send(message)
                .map_err(|_| std::io::Error::from(std::io::ErrorKind::BrokenPipe))?;
            Ok::<_, std::io::Error>(sender)
        });
        let stream = futures_util::stream::unfold(receiver, |mut receiver| async move {
            receiver.recv().await.map(|message| (message, receiver))
        });
        (Box::pin(sink), Box::pin(stream))
    }
}
