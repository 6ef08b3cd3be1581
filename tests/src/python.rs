//! Standard Python tools the tests check against (the OpenAPI validator, Foxglove's MCAP
//! reader, Prometheus' OpenMetrics parser, a PromQL parser), installed on first use into virtual environments under `target/`, from PyPI,
//! at pinned versions.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

/// What the OpenAPI checks install: the standard validator (it brings `jsonschema`).
const OPENAPI_TOOLS: &[&str] = &["openapi-spec-validator==0.9.0"];

/// What the readers of the system's output install: Foxglove's MCAP reader, the JSON
/// Schema validator, Prometheus' Python client (its OpenMetrics parser), and PyYAML with
/// a PromQL parser for the alerting rules the docs ship.
const READER_TOOLS: &[&str] = &[
    "mcap==1.6.0",
    "jsonschema==4.26.0",
    "prometheus-client==0.27.0",
    "PyYAML==6.0.5",
    "promql-parser==0.12.0",
];

/// The Python of a virtual environment holding the OpenAPI tools.
pub fn openapi_python() -> PathBuf {
    tools_python("openapi", OPENAPI_TOOLS)
}

/// The Python of a virtual environment holding the readers (MCAP, OpenMetrics).
pub fn readers_python() -> PathBuf {
    tools_python("readers", READER_TOOLS)
}

/// An exposition as Prometheus' own OpenMetrics parser reads it.
#[derive(Debug)]
pub struct OpenMetrics {
    /// Each family's type (`counter`, `gauge`, `histogram`, `info`…), by family name
    /// (OpenMetrics': a counter's without `_total`, an info's without `_info`).
    pub families: BTreeMap<String, String>,
    /// Every sample's value, by its name and labels as the text spells them.
    pub samples: BTreeMap<String, f64>,
}

/// What Prometheus' own OpenMetrics parser makes of `exposition`
/// (`tests/tools/check_metrics.py`). Fails the test, with the parser's words, if it is
/// not valid OpenMetrics.
pub fn parse_openmetrics(exposition: &str) -> OpenMetrics {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let file = dir.path().join("metrics.txt");
    std::fs::write(&file, exposition).unwrap_or_else(|e| panic!("{e}"));
    let parsed = run_reader("check_metrics.py", &file, |stderr| {
        format!("Prometheus' parser refused the exposition: {stderr}\n{exposition}")
    });
    let mut metrics = OpenMetrics {
        families: BTreeMap::new(),
        samples: BTreeMap::new(),
    };
    for (name, family) in parsed["families"].as_object().into_iter().flatten() {
        let kind = family["type"].as_str().unwrap_or_default();
        metrics.families.insert(name.clone(), kind.to_owned());
        for (sample, value) in family["samples"].as_object().into_iter().flatten() {
            let value = value.as_f64().unwrap_or(f64::NAN);
            metrics.samples.insert(sample.clone(), value);
        }
    }
    metrics
}

/// The Prometheus alerting rules in the ```yaml blocks of the Markdown file `path`, each
/// rule's name with the metric names its expression selects
/// (`tests/tools/check_alert_rules.py`). Fails the test if a block is not YAML or an
/// expression not PromQL.
pub fn alert_rules(path: &std::path::Path) -> BTreeMap<String, Vec<String>> {
    let rules = run_reader("check_alert_rules.py", path, str::to_owned);
    serde_json::from_value(rules).unwrap_or_else(|e| panic!("check_alert_rules.py: {e}"))
}

/// Runs `tests/tools/SCRIPT FILE` with the readers' Python and decodes the JSON it
/// prints; fails the test with `refusal(its stderr)` if it exits with an error.
fn run_reader(
    script: &str,
    file: &std::path::Path,
    refusal: impl FnOnce(&str) -> String,
) -> serde_json::Value {
    let output = Command::new(readers_python())
        .arg(crate::tool(script))
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    assert!(
        output.status.success(),
        "{}",
        refusal(&String::from_utf8_lossy(&output.stderr))
    );
    serde_json::from_slice(&output.stdout).unwrap_or_else(|e| panic!("{script}: {e}"))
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
    // Installed already, and of these pins (a changed pin installs again).
    let wanted = packages.join("\n");
    if std::fs::read_to_string(&ready).ok().as_deref() != Some(wanted.as_str()) {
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
        std::fs::write(&ready, wanted).unwrap_or_else(|e| panic!("{e}"));
    }
    python
}
