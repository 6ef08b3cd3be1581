//! A bounded queue that hands the consumer everything queued at once. The ingest thread
//! and the recorder's writer thread take a whole batch per wake-up instead of one
//! message, so a busy station pays one thread wake-up per batch, not per message (with a
//! per-message channel the wake-ups cost more than the compression).

use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Places allocated up front; a burst grows the queue (and the consumer's batch, which
/// is swapped with it, keeps what it grew to).
const INITIAL_CAPACITY: usize = 4096;

#[derive(Debug)]
pub struct BatchQueue<T> {
    inner: Mutex<Inner<T>>,
    /// Signalled when the consumer sleeps and something arrives (or the queue closes).
    filled: Condvar,
    /// Signalled when a full queue was drained, for producers that wait.
    drained: Condvar,
    capacity: usize,
}

#[derive(Debug)]
struct Inner<T> {
    items: Vec<T>,
    consumer_waiting: bool,
    producers_waiting: usize,
    closed: bool,
}

/// Why an item was not queued; the item comes back.
#[derive(Debug, PartialEq, Eq)]
pub enum PushError<T> {
    Full(T),
    Closed(T),
}

impl<T> BatchQueue<T> {
    pub fn new(capacity: usize) -> Self {
        BatchQueue {
            inner: Mutex::new(Inner {
                // Grown as a burst needs it: a deep queue costs memory only once used.
                items: Vec::with_capacity(capacity.min(INITIAL_CAPACITY)),
                consumer_waiting: false,
                producers_waiting: 0,
                closed: false,
            }),
            filled: Condvar::new(),
            drained: Condvar::new(),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<T>> {
        // A panic while holding this lock leaves only a Vec behind: still consistent.
        self.inner
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Queues `item`; when full, waits for room if `wait`, else gives it back.
    pub fn push(&self, item: T, wait: bool) -> Result<(), PushError<T>> {
        self.push_up_to(item, self.capacity, wait)
    }

    /// Queues `item` without waiting while fewer than capacity + `reserve` items are
    /// queued: for the rare messages that a queue full of common ones must not cost.
    pub fn push_beyond(&self, item: T, reserve: usize) -> Result<(), PushError<T>> {
        self.push_up_to(item, self.capacity.saturating_add(reserve), false)
    }

    fn push_up_to(&self, item: T, limit: usize, wait: bool) -> Result<(), PushError<T>> {
        let mut inner = self.lock();
        loop {
            if inner.closed {
                return Err(PushError::Closed(item));
            }
            if inner.items.len() < limit {
                break;
            }
            if !wait {
                return Err(PushError::Full(item));
            }
            inner.producers_waiting += 1;
            inner = self
                .drained
                .wait(inner)
                .unwrap_or_else(|poisoned| poisoned.into_inner());
            inner.producers_waiting -= 1;
        }
        inner.items.push(item);
        if inner.consumer_waiting {
            inner.consumer_waiting = false;
            self.filled.notify_one();
        }
        Ok(())
    }

    /// Moves everything queued into `batch` (which should be empty), waiting up to
    /// `timeout` for the first item. Returns false once the queue is closed and empty.
    pub fn take(&self, batch: &mut Vec<T>, timeout: Duration) -> bool {
        let mut inner = self.lock();
        if inner.items.is_empty() && !inner.closed && !timeout.is_zero() {
            inner.consumer_waiting = true;
            inner = self
                .filled
                .wait_timeout(inner, timeout)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
            inner.consumer_waiting = false;
        }
        if inner.items.is_empty() {
            return !inner.closed;
        }
        std::mem::swap(&mut inner.items, batch);
        if inner.producers_waiting > 0 {
            self.drained.notify_all();
        }
        true
    }

    /// No more items are accepted; the consumer gets what is queued, then `false`.
    pub fn close(&self) {
        let mut inner = self.lock();
        inner.closed = true;
        self.filled.notify_one();
        self.drained.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_full_queue_refuses_or_waits_and_everything_arrives_in_order() {
        let queue = BatchQueue::new(4);
        for i in 0..4 {
            queue.push(i, false).unwrap();
        }
        assert_eq!(queue.push(99, false), Err(PushError::Full(99)));
        let queue = Arc::new(queue);
        let producer = {
            let queue = queue.clone();
            std::thread::spawn(move || {
                for i in 4..10_000 {
                    queue.push(i, true).unwrap();
                }
                queue.close();
            })
        };
        let mut seen = Vec::new();
        let mut batch = Vec::new();
        let mut batches = 0;
        while queue.take(&mut batch, Duration::from_millis(100)) {
            batches += usize::from(!batch.is_empty());
            seen.append(&mut batch);
        }
        producer.join().unwrap();
        assert_eq!(seen, (0..10_000).collect::<Vec<_>>());
        assert!(batches < 10_000, "one wake-up per item");
        assert_eq!(queue.push(1, true), Err(PushError::Closed(1)));
    }

    #[test]
    fn the_reserve_takes_what_a_full_queue_refuses_and_is_bounded_too() {
        let queue = BatchQueue::new(2);
        queue.push(0, false).unwrap();
        queue.push(1, false).unwrap();
        assert_eq!(queue.push(2, false), Err(PushError::Full(2)));
        queue.push_beyond(2, 2).unwrap();
        queue.push_beyond(3, 2).unwrap();
        assert_eq!(queue.push_beyond(4, 2), Err(PushError::Full(4)));
        // The common ones still see a full queue while the reserve is in use.
        assert_eq!(queue.push(4, false), Err(PushError::Full(4)));
        let mut batch = Vec::new();
        assert!(queue.take(&mut batch, Duration::ZERO));
        assert_eq!(batch, [0, 1, 2, 3]);
        queue.close();
        assert_eq!(queue.push_beyond(5, 2), Err(PushError::Closed(5)));
    }

    #[test]
    fn take_returns_after_the_timeout_when_nothing_comes() {
        let queue: BatchQueue<u8> = BatchQueue::new(4);
        let mut batch = Vec::new();
        assert!(queue.take(&mut batch, Duration::from_millis(20)));
        assert!(batch.is_empty());
        queue.close();
        assert!(
            !queue.take(&mut batch, Duration::from_secs(3600)),
            "a closed queue waits"
        );
    }
}
