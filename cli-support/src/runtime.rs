//! The async runtime a network program runs on, and the signals that stop it.

use std::process::ExitCode;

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
            last_words(&format!(
                "{program}: error: cannot start the async runtime: {e}"
            ));
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(main) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            last_words(&format!("{program}: error: {e:#}"));
            ExitCode::from(1)
        }
    }
}

/// A program's one-line error, after its log lines.
fn last_words(line: &str) {
    #[cfg(feature = "logging")]
    crate::eprint_after_logs(line);
    #[cfg(not(feature = "logging"))]
    eprintln!("{line}");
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
