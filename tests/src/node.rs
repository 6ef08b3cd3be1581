//! Foxglove's own client library and a standard JSON Schema validator, from the npm
//! registry at pinned versions, installed on first use under `target/` for the scripts
//! in `tests/tools/` that run on Node.js.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

/// What the Foxglove scripts install: the client the Foxglove app is built on, the
/// WebSocket it needs on Node.js, and Ajv for the channels' JSON Schemas.
const FOXGLOVE_TOOLS: &[&str] = &["@foxglove/ws-protocol@0.8.0", "ws@8.18.3", "ajv@8.17.1"];

/// `target/<profile>/node-tools/foxglove`, made on first use; a script run with
/// `NODE_PATH` set to its `node_modules` finds the packages.
pub fn foxglove_modules() -> PathBuf {
    static INSTALL: Mutex<()> = Mutex::new(());
    let _one_at_a_time = INSTALL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = crate::bins::profile_dir()
        .join("node-tools")
        .join("foxglove");
    let ready = dir.join(".installed");
    // Installed already, and of these pins (a changed pin installs again).
    let wanted = FOXGLOVE_TOOLS.join("\n");
    if std::fs::read_to_string(&ready).ok().as_deref() != Some(wanted.as_str()) {
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        crate::process::run_checked(
            Command::new("npm")
                .args([
                    "install",
                    "--no-audit",
                    "--no-fund",
                    "--no-save",
                    "--prefix",
                ])
                .arg(&dir)
                .args(FOXGLOVE_TOOLS),
            "installing Foxglove's client library from the npm registry (npm install)",
        );
        std::fs::write(&ready, wanted).unwrap_or_else(|e| panic!("{e}"));
    }
    dir.join("node_modules")
}
