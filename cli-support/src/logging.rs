//! Logs to stderr, filtered by `RUST_LOG`.

/// Log filter when `RUST_LOG` is unset or unreadable: info, Zenoh's own chatter at warn.
const DEFAULT_LOG_FILTER: &str = "info,zenoh=warn";

/// Logs to stderr at `RUST_LOG`; colours only on a terminal, so that files and journald
/// get plain text. A `RUST_LOG` that is not a filter is said, not silently ignored.
pub fn init_tracing() {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    let requested = std::env::var("RUST_LOG").ok();
    let (filter, refused) = match requested.as_deref().map(EnvFilter::try_new) {
        Some(Ok(filter)) => (filter, None),
        Some(Err(e)) => (EnvFilter::new(DEFAULT_LOG_FILTER), Some(e)),
        None => (EnvFilter::new(DEFAULT_LOG_FILTER), None),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
    if let (Some(requested), Some(e)) = (requested, refused) {
        tracing::warn!(
            "RUST_LOG={requested:?} is not a log filter ({e}); logging at {DEFAULT_LOG_FILTER:?}"
        );
    }
}
