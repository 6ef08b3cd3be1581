//! What every vibrobot program does the same way: parse flags into a one-line error
//! with exit code 2, log with `RUST_LOG`, and stop on SIGINT or SIGTERM.

use std::process::ExitCode;

/// Parses the command line; `--help`/`--version` print and exit 0, mistakes print one
/// line and exit 2.
pub fn parse_or_exit<T: clap::Parser>(program: &str) -> Result<T, ExitCode> {
    match T::try_parse() {
        Ok(cli) => Ok(cli),
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            Err(ExitCode::SUCCESS)
        }
        Err(e) => {
            let rendered = e.render().to_string();
            let first = rendered.lines().next().unwrap_or("invalid arguments");
            eprintln!(
                "{program}: error: {} (see {program} --help)",
                first.strip_prefix("error: ").unwrap_or(first)
            );
            Err(ExitCode::from(2))
        }
    }
}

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

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = ctrl_c => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = ctrl_c.await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = ctrl_c.await;
    }
    tracing::info!("shutdown requested");
}

/// Reads a `--config` file: TOML whose keys mirror the long flags. The error is one line
/// naming the file, the line and the problem.
pub fn read_config<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        format!(
            "{}: {}",
            path.display(),
            sim_backend::config::describe_toml_error(&text, &e)
        )
    })
}

/// Resolves `path` from a config file relative to the file's folder.
pub fn relative_to(config: &std::path::Path, path: std::path::PathBuf) -> std::path::PathBuf {
    if path.is_relative() {
        config
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join(path)
    } else {
        path
    }
}

/// Runs `main` on a multi-thread tokio runtime: exit 0 on success, 1 with a one-line
/// error otherwise.
pub fn run_async(
    program: &str,
    main: impl std::future::Future<Output = anyhow::Result<()>>,
) -> ExitCode {
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(runtime) => runtime,
        Err(e) => {
            eprintln!("{program}: error: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(main) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// Warns when a file holding a secret can be read by other users (as ssh does for keys).
pub fn warn_if_readable_by_others(path: &std::path::Path, what: &str) {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        if let Ok(meta) = std::fs::metadata(path) {
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                tracing::warn!(
                    "{what} {} can be read by other users (mode {mode:o}); chmod 600 it",
                    path.display()
                );
            }
        }
    }
    #[cfg(not(unix))]
    let _ = (path, what);
}
