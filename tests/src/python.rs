//! Standard Python tools the tests check against (the OpenAPI validator), installed on
//! first use into a virtual environment under `target/`, from PyPI, at pinned versions.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

/// What the OpenAPI checks install: the standard validator (it brings `jsonschema`).
const OPENAPI_TOOLS: &[&str] = &["openapi-spec-validator==0.9.0"];

/// `target/<profile>/python-tools/openapi`, made on first use.
fn venv() -> PathBuf {
    let tools = crate::bins::profile_dir().join("python-tools");
    tools.join("openapi")
}

/// The Python of a virtual environment holding the OpenAPI tools. Panics with what went
/// wrong (no python3, PyPI out of reach): the checks must not pass by being skipped.
pub fn openapi_python() -> PathBuf {
    static INSTALL: Mutex<()> = Mutex::new(());
    let _one_at_a_time = INSTALL.lock().unwrap_or_else(|p| p.into_inner());
    let venv = venv();
    let python = venv.join("bin").join("python");
    let ready = venv.join(".installed");
    if !ready.is_file() {
        crate::process::run_checked(
            Command::new("python3").args(["-m", "venv"]).arg(&venv),
            "making a Python virtual environment (python3 -m venv)",
        );
        crate::process::run_checked(
            Command::new(&python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                ])
                .args(OPENAPI_TOOLS),
            "installing the OpenAPI validator from PyPI",
        );
        std::fs::write(&ready, OPENAPI_TOOLS.join("\n")).unwrap_or_else(|e| panic!("{e}"));
    }
    python
}
