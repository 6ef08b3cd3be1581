//! A log writer that never makes its caller wait for stderr.
//!
//! `tracing`'s formatter writes in the thread that logs. Writing to stderr directly, a
//! control thread that logs an accepted command waits whenever stderr is not being read
//! (a stalled journald, a full pipe nobody drains); while it waits it runs no ticks, no
//! failsafe and answers no stop. Here a line is queued, and one `log-writer` thread does
//! the writing. A full queue drops the line and counts it; the writer says how many it
//! lost once it can write again.

use std::collections::VecDeque;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

/// The most lines waiting for the writer; past it, lines are dropped.
pub const QUEUED_LINES: usize = 4096;
/// The most bytes waiting for the writer (a few lines can be long).
pub const QUEUED_BYTES: usize = 1 << 20;

/// Where log lines are posted: cheap to clone, never waits on the sink.
#[derive(Clone)]
pub struct LogWriter {
    shared: Arc<Shared>,
}

/// Waits, at most a given time, for the lines posted so far to be written.
/// Dropping it waits up to [`FLUSH_AT_EXIT`]: a program's last lines are not lost, and a
/// stderr nobody reads does not hold its exit.
pub struct LogFlush {
    shared: Arc<Shared>,
}

/// How long a program's exit waits for its queued log lines.
pub const FLUSH_AT_EXIT: Duration = Duration::from_secs(2);

struct Shared {
    queue: Mutex<Queue>,
    /// The writer waits here for lines.
    posted: Condvar,
    /// Flushes wait here for the writer to catch up.
    written: Condvar,
    dropped: AtomicU64,
    capacity: Capacity,
}

#[derive(Clone, Copy)]
struct Capacity {
    lines: usize,
    bytes: usize,
}

#[derive(Default)]
struct Queue {
    lines: VecDeque<Vec<u8>>,
    bytes: usize,
    /// Lines ever queued, and lines the writer has finished with: a flush waits for
    /// the second to reach the first as it was when the flush began.
    queued_total: u64,
    written_total: u64,
}

thread_local! {
    /// Set on the writer thread: its own note about dropped lines is never dropped.
    static ON_WRITER_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

impl LogWriter {
    /// Starts the `log-writer` thread, which writes every posted line to `sink`. After a
    /// write, if lines were dropped since the last such call, it calls `lost(newly,
    /// since_start)` (which may log: the writer's own lines are never dropped).
    pub fn spawn<W: Write + Send + 'static>(
        sink: W,
        lost: impl Fn(u64, u64) + Send + 'static,
    ) -> std::io::Result<(LogWriter, LogFlush)> {
        LogWriter::spawn_with(
            sink,
            lost,
            Capacity {
                lines: QUEUED_LINES,
                bytes: QUEUED_BYTES,
            },
        )
    }

    fn spawn_with<W: Write + Send + 'static>(
        sink: W,
        lost: impl Fn(u64, u64) + Send + 'static,
        capacity: Capacity,
    ) -> std::io::Result<(LogWriter, LogFlush)> {
        let shared = Arc::new(Shared {
            queue: Mutex::new(Queue::default()),
            posted: Condvar::new(),
            written: Condvar::new(),
            dropped: AtomicU64::new(0),
            capacity,
        });
        let writer = LogWriter {
            shared: shared.clone(),
        };
        let on_thread = writer.clone();
        std::thread::Builder::new()
            .name("log-writer".into())
            .spawn(move || on_thread.write_forever(sink, lost))?;
        Ok((writer, LogFlush { shared }))
    }

    /// Queues `line`, or drops it if the queue is full.
    pub fn post(&self, line: &[u8]) {
        let forced = ON_WRITER_THREAD.with(|flag| flag.get());
        let mut queue = self.shared.lock();
        let room = self.shared.capacity;
        if !forced && (queue.lines.len() >= room.lines || queue.bytes + line.len() > room.bytes) {
            drop(queue);
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        queue.push(line.to_vec());
        drop(queue);
        self.shared.posted.notify_one();
    }

    /// Queues `line` even past the queue's bounds, then waits up to `within` for it to be
    /// written: for a program's last words, which must come after its log lines.
    pub fn post_last(&self, line: &[u8], within: Duration) -> bool {
        self.shared.lock().push(line.to_vec());
        self.shared.posted.notify_one();
        self.shared.flush(within)
    }

    /// Lines dropped since the start because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    fn write_forever<W: Write>(&self, mut sink: W, lost: impl Fn(u64, u64)) {
        ON_WRITER_THREAD.with(|flag| flag.set(true));
        let mut reported = 0;
        let mut batch = Vec::new();
        loop {
            let taken = {
                let mut queue = self.shared.lock();
                while queue.lines.is_empty() {
                    queue = self
                        .shared
                        .posted
                        .wait(queue)
                        .unwrap_or_else(PoisonError::into_inner);
                }
                queue.bytes = 0;
                std::mem::take(&mut queue.lines)
            };
            batch.clear();
            for line in &taken {
                batch.extend_from_slice(line);
            }
            // Nothing to tell anyone if stderr is gone: the lines are lost either way.
            let _ = sink.write_all(&batch).and_then(|()| sink.flush());
            // Said before the flush is over: a program's last words come after it.
            let dropped = self.dropped();
            if dropped > reported {
                lost(dropped - reported, dropped);
                reported = dropped;
            }
            {
                let mut queue = self.shared.lock();
                queue.written_total += taken.len() as u64;
            }
            self.shared.written.notify_all();
        }
    }
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("dropped", &self.dropped())
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for LogFlush {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogFlush").finish_non_exhaustive()
    }
}

impl std::io::Write for &LogWriter {
    /// One call is one line: `tracing`'s formatter writes each event whole.
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.post(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = &'a LogWriter;

    fn make_writer(&'a self) -> Self::Writer {
        self
    }
}

impl Queue {
    fn push(&mut self, line: Vec<u8>) {
        self.bytes += line.len();
        self.queued_total += 1;
        self.lines.push_back(line);
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Queue> {
        self.queue.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Whether every line queued before the call was written within `within`.
    fn flush(&self, within: Duration) -> bool {
        let deadline = Instant::now() + within;
        let mut queue = self.lock();
        let target = queue.queued_total;
        while queue.written_total < target {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            queue = self
                .written
                .wait_timeout(queue, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        true
    }
}

impl LogFlush {
    /// Whether every line posted before the call was written within `within`.
    pub fn flush(&self, within: Duration) -> bool {
        self.shared.flush(within)
    }
}

impl Drop for LogFlush {
    fn drop(&mut self) {
        self.shared.flush(FLUSH_AT_EXIT);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    /// A sink that writes nothing until it is let go, as a pipe nobody reads.
    struct StuckSink {
        let_go: Arc<(Mutex<bool>, Condvar)>,
        written: Arc<Mutex<Vec<u8>>>,
    }

    impl Write for StuckSink {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let (flag, changed) = &*self.let_go;
            let mut free = flag.lock().unwrap();
            while !*free {
                free = changed.wait(free).unwrap();
            }
            self.written.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    struct Rig {
        writer: LogWriter,
        flush: LogFlush,
        let_go: Arc<(Mutex<bool>, Condvar)>,
        written: Arc<Mutex<Vec<u8>>>,
        /// What the writer said it lost: (newly, since the start).
        reports: Arc<Mutex<Vec<(u64, u64)>>>,
    }

    fn stuck(lines: usize, bytes: usize) -> Rig {
        let let_go = Arc::new((Mutex::new(false), Condvar::new()));
        let written = Arc::new(Mutex::new(Vec::new()));
        let sink = StuckSink {
            let_go: let_go.clone(),
            written: written.clone(),
        };
        let reports = Arc::new(Mutex::new(Vec::new()));
        let heard = reports.clone();
        let lost = move |newly, total| heard.lock().unwrap().push((newly, total));
        let (writer, flush) = LogWriter::spawn_with(sink, lost, Capacity { lines, bytes }).unwrap();
        Rig {
            writer,
            flush,
            let_go,
            written,
            reports,
        }
    }

    /// A test that leaves its sink stuck would wait at exit for the flush.
    impl Drop for Rig {
        fn drop(&mut self) {
            self.let_go();
        }
    }

    impl Rig {
        fn let_go(&self) {
            *self.let_go.0.lock().unwrap() = true;
            self.let_go.1.notify_all();
        }

        fn text(&self) -> String {
            String::from_utf8(self.written.lock().unwrap().clone()).unwrap()
        }
    }

    /// Posts `lines` from another thread; the answer is `None` if posting waited.
    fn post_from_thread(writer: &LogWriter, lines: Vec<String>) -> Option<()> {
        let writer = writer.clone();
        let (done, finished) = mpsc::channel();
        std::thread::spawn(move || {
            for line in lines {
                writer.post(line.as_bytes());
            }
            let _ = done.send(());
        });
        // Generous: posting 1000 lines takes microseconds; only a wait on the sink
        // takes forever.
        finished.recv_timeout(Duration::from_secs(30)).ok()
    }

    #[test]
    fn posting_never_waits_for_a_stuck_sink_and_counts_what_it_dropped() {
        let rig = stuck(8, 1 << 20);
        let lines: Vec<String> = (0..1000).map(|i| format!("line {i}\n")).collect();
        assert!(
            post_from_thread(&rig.writer, lines).is_some(),
            "posting waited for the sink"
        );
        // The writer took at most one batch into the stuck write; the queue holds 8.
        let dropped = rig.writer.dropped();
        assert!((1000 - 16..=1000 - 8).contains(&dropped), "{dropped}");
        assert!(
            !rig.flush.flush(Duration::from_millis(50)),
            "nothing was written"
        );
        rig.let_go();
        assert!(rig.flush.flush(Duration::from_secs(30)));
        let text = rig.text();
        let kept: Vec<&str> = text.lines().collect();
        assert_eq!(kept.len() as u64, 1000 - dropped, "{text}");
        // What was kept is in the order it was posted, starting from the first line.
        assert_eq!(kept[0], "line 0");
        let numbers: Vec<u32> = kept
            .iter()
            .map(|l| l.trim_start_matches("line ").parse().unwrap())
            .collect();
        assert!(numbers.windows(2).all(|w| w[0] < w[1]), "{numbers:?}");
        // The loss was said once, whole, after the write that the stuck sink held, and
        // before the flush was over.
        assert_eq!(*rig.reports.lock().unwrap(), vec![(dropped, dropped)]);
        // A later loss is said as what is new.
        *rig.let_go.0.lock().unwrap() = false;
        let more: Vec<String> = (0..100).map(|i| format!("more {i}\n")).collect();
        assert!(post_from_thread(&rig.writer, more).is_some());
        let dropped_again = rig.writer.dropped() - dropped;
        assert!(dropped_again > 0);
        rig.let_go();
        assert!(rig.flush.flush(Duration::from_secs(30)));
        assert_eq!(
            rig.reports.lock().unwrap()[1],
            (dropped_again, dropped + dropped_again)
        );
    }

    #[test]
    fn the_byte_bound_drops_a_line_the_line_bound_would_take() {
        let rig = stuck(1000, 64);
        let lines: Vec<String> = (0..10).map(|_| format!("{}\n", "x".repeat(29))).collect();
        assert!(post_from_thread(&rig.writer, lines).is_some());
        // 30 bytes a line: two queued, and up to two more taken into the stuck write.
        let dropped = rig.writer.dropped();
        assert!((6..=8).contains(&dropped), "{dropped}");
    }

    #[test]
    fn last_words_pass_a_full_queue_and_come_after_the_lines_before_them() {
        let rig = stuck(2, 1 << 20);
        assert!(
            post_from_thread(&rig.writer, vec!["a\n".into(), "b\n".into(), "c\n".into()]).is_some()
        );
        let last = {
            let writer = rig.writer.clone();
            std::thread::spawn(move || {
                writer.post_last(b"program: error: it broke\n", Duration::from_secs(30))
            })
        };
        rig.let_go();
        assert!(last.join().unwrap(), "the last words were not written");
        let text = rig.text();
        assert!(text.ends_with("program: error: it broke\n"), "{text}");
        assert!(text.starts_with("a\n"), "{text}");
    }

    #[test]
    fn a_flush_gives_up_on_a_stuck_sink_at_its_deadline() {
        let rig = stuck(8, 1 << 20);
        rig.writer.post(b"one\n");
        assert!(!rig.flush.flush(Duration::from_millis(20)));
        assert!(!rig.writer.post_last(b"last\n", Duration::from_millis(20)));
        rig.let_go();
        assert!(rig.flush.flush(Duration::from_secs(30)));
        assert_eq!(rig.text(), "one\nlast\n");
    }
}
