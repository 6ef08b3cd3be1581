//! The workspace's programs, as `cargo test --workspace` built them.
//!
//! Cargo builds a package's binaries for its own integration tests only, and the
//! packages whose programs these tests run (`ground-station`, `robot-agent`,
//! `sim-backend`) each have one; so the binaries sit next to this test's own folder.

use std::path::PathBuf;

/// `target/<profile>`, where this test runs from (`target/<profile>/deps/<test>`).
#[allow(clippy::expect_used)]
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    exe.parent()
        .and_then(|deps| deps.parent())
        .expect("a test runs from target/<profile>/deps")
        .to_owned()
}

/// The path of program `name` of this build (`target/<profile>/<name>`).
///
/// Panics, with what to run, when it is not built: `cargo test -p vibrobot-tests` alone
/// does not build other packages' programs.
pub fn path(name: &str) -> PathBuf {
    let program = profile_dir().join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        program.is_file(),
        "{} is not built: run `cargo test --workspace` first (benches: `cargo build --release --bins`)",
        program.display()
    );
    program
}

/// Program `name` as a robot computer runs it: built with the `deploy` profile
/// (`target/deploy/<name>`) when that build exists, else this build's; and which it is.
pub fn deployed(name: &str) -> (PathBuf, &'static str) {
    let deploy = profile_dir().parent().map(|target| {
        target
            .join("deploy")
            .join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
    });
    match deploy {
        Some(program) if program.is_file() => (program, "deploy profile"),
        _ => (path(name), "this build's profile, not deploy's"),
    }
}
