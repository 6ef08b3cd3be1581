//! Standard Python tools the tests check against (the OpenAPI validator, Foxglove's MCAP
//! reader), installed on first use into virtual environments under `target/`, from PyPI,
//! at pinned versions.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

/// What the OpenAPI checks install: the standard validator (it brings `jsonschema`).
const OPENAPI_TOOLS: &[&str] = &["openapi-spec-validator==0.9.0"];

/// What the mission-file checks install: Foxglove's MCAP reader and the JSON Schema
/// validator.
const MCAP_TOOLS: &[&str] = &["mcap==1.6.0", "jsonschema==4.26.0"];

/// The Python of a virtual environment holding the OpenAPI tools.
pub fn openapi_python() -> PathBuf {
    tools_python("openapi", OPENAPI_TOOLS)
}

/// The Python of a virtual environment holding the MCAP reader.
pub fn mcap_python() -> PathBuf {
    tools_python("mcap", MCAP_TOOLS)
}

/// The Python of `target/<profile>/python-tools/NAME`, holding `packages`, made on first
/// use. Panics with what went wrong (no python3, PyPI out of reach): the checks must not
/// pass by being skipped.
fn tools_python(name: &str, packages: &[&str]) -> PathBuf {
    static INSTALL: Mutex<()> = Mutex::new(());
    let _one_at_a_time = INSTALL.lock().unwrap_or_else(|p| p.into_inner());
    let venv = crate::bins::profile_dir().join("python-tools").join(name);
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
                .args(packages),
            &format!("installing {} from PyPI", packages.join(", ")),
        );
        std::fs::write(&ready, packages.join("\n")).unwrap_or_else(|e| panic!("{e}"));
    }
    python
}
