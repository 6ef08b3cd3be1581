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

    /// Long enough for what should take microseconds; only a wait that never ends
    /// reaches it.
    const PATIENCE: Duration = Duration::from_secs(30);

    #[derive(Default)]
    struct SinkState {
        /// Whether writes go through; until then a write waits, as on a pipe nobody reads.
        free: bool,
        /// Whether the writer is inside a write.
        entered: bool,
        /// How long a write takes once free.
        slowness: Duration,
        written: Vec<u8>,
    }

    #[derive(Clone, Default)]
    struct Sink(Arc<(Mutex<SinkState>, Condvar)>);

    impl Write for Sink {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            let (state, changed) = &*self.0;
            let mut state = state.lock().unwrap();
            state.entered = true;
            changed.notify_all();
            while !state.free {
                state = changed.wait(state).unwrap();
            }
            let slowness = state.slowness;
            drop(state);
            std::thread::sleep(slowness);
            let mut state = self.0 .0.lock().unwrap();
            state.written.extend_from_slice(buf);
            Ok(buf.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    struct Rig {
        writer: LogWriter,
        flush: LogFlush,
        sink: Sink,
        /// What the writer said it lost: (newly, since the start).
        reports: Arc<Mutex<Vec<(u64, u64)>>>,
    }

    /// A writer on a sink that starts stuck; `capacity` `None` is the shipped one.
    fn rig(capacity: Option<Capacity>) -> Rig {
        let sink = Sink::default();
        let reports = Arc::new(Mutex::new(Vec::new()));
        let heard = reports.clone();
        let lost = move |newly, total| heard.lock().unwrap().push((newly, total));
        let (writer, flush) = match capacity {
            Some(capacity) => LogWriter::spawn_with(sink.clone(), lost, capacity),
            None => LogWriter::spawn(sink.clone(), lost),
        }
        .unwrap();
        Rig {
            writer,
            flush,
            sink,
            reports,
        }
    }

    fn capacity(lines: usize, bytes: usize) -> Option<Capacity> {
        Some(Capacity { lines, bytes })
    }

    /// A test that leaves its sink stuck would wait at exit for the flush.
    impl Drop for Rig {
        fn drop(&mut self) {
            self.set_free(true);
        }
    }

    impl Rig {
        fn set_free(&self, free: bool) {
            let (state, changed) = &*self.sink.0;
            let mut state = state.lock().unwrap();
            state.free = free;
            state.entered = false;
            changed.notify_all();
        }

        /// Posts `line` and waits until the writer is stuck writing it: the queue is
        /// then empty, and whatever is posted next stays in it.
        fn plug(&self, line: &str) {
            self.writer.post(line.as_bytes());
            let (state, changed) = &*self.sink.0;
            let state = state.lock().unwrap();
            let (state, waited) = changed
                .wait_timeout_while(state, PATIENCE, |s| !s.entered)
                .unwrap();
            assert!(
                !waited.timed_out() && !state.free,
                "the writer never took the plug"
            );
        }

        fn text(&self) -> String {
            String::from_utf8(self.sink.0 .0.lock().unwrap().written.clone()).unwrap()
        }

        fn reports(&self) -> Vec<(u64, u64)> {
            self.reports.lock().unwrap().clone()
        }
    }

    /// Posts `lines` from another thread; `None` if posting waited.
    fn post_from_thread(writer: &LogWriter, lines: Vec<String>) -> Option<()> {
        let writer = writer.clone();
        let (done, finished) = mpsc::channel();
        std::thread::spawn(move || {
            for line in lines {
                writer.post(line.as_bytes());
            }
            let _ = done.send(());
        });
        finished.recv_timeout(PATIENCE).ok()
    }

    fn numbered(word: &str, n: usize) -> Vec<String> {
        (0..n).map(|i| format!("{word} {i}\n")).collect()
    }

    #[test]
    fn posting_never_waits_for_a_stuck_sink_and_says_what_it_dropped() {
        let rig = rig(capacity(8, 1 << 20));
        rig.plug("plug\n");
        assert!(
            post_from_thread(&rig.writer, numbered("line", 1000)).is_some(),
            "posting waited for the sink"
        );
        assert_eq!(rig.writer.dropped(), 992);
        assert!(
            !rig.flush.flush(Duration::from_millis(50)),
            "nothing was written"
        );
        assert_eq!(rig.reports(), vec![]);
        rig.set_free(true);
        assert!(rig.flush.flush(PATIENCE));
        // The first lines are kept, in order; the loss is said once, whole, before the
        // flush is over.
        assert_eq!(
            rig.text(),
            format!("plug\n{}", numbered("line", 8).concat())
        );
        assert_eq!(rig.reports(), vec![(992, 992)]);
        // A later loss is said as what is new.
        rig.set_free(false);
        rig.plug("plug again\n");
        assert!(post_from_thread(&rig.writer, numbered("more", 100)).is_some());
        rig.set_free(true);
        assert!(rig.flush.flush(PATIENCE));
        assert_eq!(rig.reports(), vec![(992, 992), (92, 1084)]);
        assert!(rig.text().ends_with(&numbered("more", 8).concat()));
    }

    #[test]
    fn the_shipped_queue_holds_its_lines_and_then_drops() {
        let rig = rig(None);
        rig.plug("plug\n");
        assert!(post_from_thread(&rig.writer, numbered("l", QUEUED_LINES)).is_some());
        assert_eq!(rig.writer.dropped(), 0);
        rig.writer.post(b"one too many\n");
        assert_eq!(rig.writer.dropped(), 1);
        rig.set_free(true);
        assert!(rig.flush.flush(PATIENCE));
        assert_eq!(rig.text().lines().count(), QUEUED_LINES + 1);
    }

    #[test]
    fn the_byte_bound_takes_a_line_that_just_fits_and_drops_the_next() {
        let rig = rig(capacity(1000, 60));
        rig.plug("plug\n");
        let line = format!("{}\n", "x".repeat(29));
        rig.writer.post(line.as_bytes());
        rig.writer.post(line.as_bytes());
        assert_eq!(rig.writer.dropped(), 0, "60 bytes of 60");
        rig.writer.post(b"y\n");
        assert_eq!(rig.writer.dropped(), 1);
        rig.set_free(true);
        assert!(rig.flush.flush(PATIENCE));
        // Written bytes leave room again.
        rig.writer.post(line.as_bytes());
        assert!(rig.flush.flush(PATIENCE));
        assert_eq!(rig.writer.dropped(), 1);
        assert_eq!(rig.text(), format!("plug\n{line}{line}{line}"));
    }

    #[test]
    fn last_words_pass_a_full_queue_and_come_after_the_lines_before_them() {
        let rig = rig(capacity(2, 1 << 20));
        rig.plug("plug\n");
        for line in ["a\n", "b\n", "c\n"] {
            rig.writer.post(line.as_bytes());
        }
        assert_eq!(rig.writer.dropped(), 1);
        let last = {
            let writer = rig.writer.clone();
            std::thread::spawn(move || writer.post_last(b"program: error: it broke\n", PATIENCE))
        };
        rig.set_free(true);
        assert!(last.join().unwrap(), "the last words were not written");
        assert_eq!(rig.text(), "plug\na\nb\nprogram: error: it broke\n");
    }

    #[test]
    fn a_flush_gives_up_on_a_stuck_sink_at_its_deadline() {
        let rig = rig(capacity(8, 1 << 20));
        rig.plug("one\n");
        assert!(!rig.flush.flush(Duration::from_millis(20)));
        assert!(!rig.writer.post_last(b"last\n", Duration::from_millis(20)));
        rig.set_free(true);
        assert!(rig.flush.flush(PATIENCE));
        assert_eq!(rig.text(), "one\nlast\n");
    }

    #[test]
    fn a_tracing_event_is_one_whole_line_through_the_writer() {
        let rig = rig(capacity(8, 1 << 20));
        rig.set_free(true);
        let subscriber = tracing_subscriber::fmt()
            .with_ansi(false)
            .without_time()
            .with_writer(rig.writer.clone())
            .finish();
        tracing::subscriber::with_default(subscriber, || {
            tracing::info!(robot = "r1", "command accepted");
        });
        assert!(rig.flush.flush(PATIENCE));
        assert_eq!(
            rig.text(),
            " INFO cli_support::log_writer::tests: command accepted robot=\"r1\"\n"
        );
        // `write_all` of any writer is one line, posted once.
        std::io::Write::write_all(&mut &rig.writer, b"plain\n").unwrap();
        assert!(rig.flush.flush(PATIENCE));
        assert!(rig.text().ends_with("r1\"\nplain\n"), "{}", rig.text());
    }

    #[test]
    fn dropping_the_flush_waits_for_the_last_lines() {
        let sink = Sink::default();
        {
            let mut state = sink.0 .0.lock().unwrap();
            state.free = true;
            state.slowness = Duration::from_millis(200);
        }
        let (writer, flush) = LogWriter::spawn(sink.clone(), |_, _| {}).unwrap();
        writer.post(b"last line\n");
        drop(flush);
        assert_eq!(sink.0 .0.lock().unwrap().written, b"last line\n");
    }

    #[test]
    fn a_flush_with_nothing_posted_is_over_at_once() {
        let rig = rig(capacity(8, 1 << 20));
        assert!(rig.flush.flush(Duration::ZERO));
    }
}
