//! The workspace's programs, as `cargo test --workspace` built them.
//!
//! Cargo builds a package's binaries for its own integration tests only, and the
//! packages whose programs these tests run (`ground-station`, `robot-agent`,
//! `sim-backend`) each have one; so the binaries sit next to this test's own folder.

use std::path::PathBuf;

/// The path of program `name` of this build (`target/<profile>/<name>`).
///
/// Panics, with what to run, when it is not built: `cargo test -p vibrobot-tests` alone
/// does not build other packages' programs.
#[allow(clippy::expect_used)]
pub fn path(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test's own path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("a test runs from target/<profile>/deps");
    let program = profile_dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        program.is_file(),
        "{} is not built: run `cargo test --workspace` first (benches: `cargo build --release --bins`)",
        program.display()
    );
    program
}
