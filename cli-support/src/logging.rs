//! Logs to stderr, filtered by `RUST_LOG`, through a writer thread that never makes a
//! logging thread wait ([`crate::log_writer`]).

use crate::log_writer::{LogFlush, LogWriter, FLUSH_AT_EXIT};
use std::sync::OnceLock;

/// Log filter when `RUST_LOG` is unset or unreadable: info, Zenoh's own chatter at warn.
const DEFAULT_LOG_FILTER: &str = "info,zenoh=warn";

/// The process's log writer, once [`init_tracing`] has started it.
static WRITER: OnceLock<LogWriter> = OnceLock::new();

/// Logs to stderr at `RUST_LOG`; colours only on a terminal, so that files and journald
/// get plain text. A `RUST_LOG` that is not a filter is said, not silently ignored.
///
/// Keep the answer until the program ends: dropping it waits (a little) for the last
/// lines to be written.
#[must_use = "dropping it at once flushes the log then, not at the program's end"]
pub fn init_tracing() -> Option<LogFlush> {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    let requested = std::env::var("RUST_LOG").ok();
    let (filter, refused) = match requested.as_deref().map(EnvFilter::try_new) {
        Some(Ok(filter)) => (filter, None),
        Some(Err(e)) => (EnvFilter::new(DEFAULT_LOG_FILTER), Some(e)),
        None => (EnvFilter::new(DEFAULT_LOG_FILTER), None),
    };
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal());
    // Without a thread of its own the log still works, writing in the caller.
    let lost = |newly: u64, since_start: u64| {
        tracing::warn!(
            since_start,
            "{newly} log lines dropped: stderr was not read fast enough"
        );
    };
    let flush = match LogWriter::spawn(std::io::stderr(), lost) {
        Ok((writer, flush)) => {
            builder
                .with_writer(WRITER.get_or_init(|| writer).clone())
                .init();
            Some(flush)
        }
        Err(e) => {
            builder.with_writer(std::io::stderr).init();
            tracing::warn!("cannot start the log writer thread ({e}): logging in the caller");
            None
        }
    };
    if let (Some(requested), Some(e)) = (requested, refused) {
        tracing::warn!(
            "RUST_LOG={requested:?} is not a log filter ({e}); logging at {DEFAULT_LOG_FILTER:?}"
        );
    }
    flush
}

/// Prints `line` to stderr after the log lines queued before it: through the log writer
/// once [`init_tracing`] has started it (waiting at most [`FLUSH_AT_EXIT`] for a stderr
/// nobody reads), else directly. For a program's last words, its one-line error.
pub fn eprint_after_logs(line: &str) {
    match WRITER.get() {
        Some(writer) => {
            writer.post_last(format!("{line}\n").as_bytes(), FLUSH_AT_EXIT);
        }
        None => eprintln!("{line}"),
    }
}

/// Log lines dropped so far because stderr was not read fast enough.
pub fn log_lines_dropped() -> u64 {
    WRITER.get().map_or(0, LogWriter::dropped)
}
