//! A WebSocket sink whose writes must make progress. A Foxglove session reads its
//! client, runs its `cmd_vel` timeout and writes the feed in one loop; a client that
//! stops reading fills its socket, a write then waits, and without a deadline the loop
//! would wait with it for ever: that client's stop unread, the robot it drove by
//! `cmd_vel` still driving. A write that cannot go out within [`WRITE_DEADLINE`] fails
//! instead, the session ends, and what it drove stops with it.

use axum::extract::ws::Message;
use futures_util::{Sink, SinkExt};
use std::future::Future;
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::time::Sleep;

/// How long a write may wait for the client's socket. A client that reads slowly still
/// makes progress well within it (and loses Message Data, as the protocol says); one
/// that has stopped does not.
pub const WRITE_DEADLINE: Duration = Duration::from_secs(2);

/// `inner` with [`WRITE_DEADLINE`] on making ready and flushing.
pub struct WriteDeadline<S> {
    inner: S,
    /// Running while a write waits; cleared when it goes through.
    stalled: Option<Pin<Box<Sleep>>>,
}

impl<S> WriteDeadline<S> {
    pub fn new(inner: S) -> WriteDeadline<S> {
        WriteDeadline {
            inner,
            stalled: None,
        }
    }
}

impl<S: Sink<Message, Error = axum::Error> + Unpin> WriteDeadline<S> {
    fn within_deadline(
        &mut self,
        cx: &mut Context<'_>,
        poll: impl FnOnce(&mut S, &mut Context<'_>) -> Poll<Result<(), axum::Error>>,
    ) -> Poll<Result<(), axum::Error>> {
        if let Poll::Ready(result) = poll(&mut self.inner, cx) {
            self.stalled = None;
            return Poll::Ready(result);
        }
        let stalled = self
            .stalled
            .get_or_insert_with(|| Box::pin(tokio::time::sleep(WRITE_DEADLINE)));
        match stalled.as_mut().poll(cx) {
            Poll::Ready(()) => {
                self.stalled = None;
                Poll::Ready(Err(axum::Error::new(std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    format!("the client has not read for {WRITE_DEADLINE:?}"),
                ))))
            }
            Poll::Pending => Poll::Pending,
        }
    }
}

impl<S: Sink<Message, Error = axum::Error> + Unpin> Sink<Message> for WriteDeadline<S> {
    type Error = axum::Error;

    fn poll_ready(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.get_mut()
            .within_deadline(cx, |inner, cx| inner.poll_ready_unpin(cx))
    }

    fn start_send(self: Pin<&mut Self>, item: Message) -> Result<(), Self::Error> {
        self.get_mut().inner.start_send_unpin(item)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.get_mut()
            .within_deadline(cx, |inner, cx| inner.poll_flush_unpin(cx))
    }

    fn poll_close(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.get_mut()
            .within_deadline(cx, |inner, cx| inner.poll_close_unpin(cx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures_util::task::noop_waker_ref;

    /// A sink that is never ready.
    struct Stuck;

    impl Sink<Message> for Stuck {
        type Error = axum::Error;
        fn poll_ready(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), axum::Error>> {
            Poll::Pending
        }
        fn start_send(self: Pin<&mut Self>, _: Message) -> Result<(), axum::Error> {
            Ok(())
        }
        fn poll_flush(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), axum::Error>> {
            Poll::Pending
        }
        fn poll_close(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<Result<(), axum::Error>> {
            Poll::Pending
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_write_that_cannot_go_out_fails_after_the_deadline_and_not_before() {
        let mut sink = WriteDeadline::new(Stuck);
        let mut cx = Context::from_waker(noop_waker_ref());
        assert!(Pin::new(&mut sink).poll_flush(&mut cx).is_pending());
        tokio::time::advance(WRITE_DEADLINE - Duration::from_millis(10)).await;
        assert!(Pin::new(&mut sink).poll_flush(&mut cx).is_pending());
        tokio::time::advance(Duration::from_millis(20)).await;
        match Pin::new(&mut sink).poll_flush(&mut cx) {
            Poll::Ready(Err(e)) => assert!(e.to_string().contains("not read"), "{e}"),
            other => panic!("{other:?}"),
        }
    }
}
