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
