//! `vibrobot-tests`: the end-to-end tests that span crates (agents + station + router +
//! serial emulator, real processes where that is what a user runs), the benchmarks that
//! do, and the one testkit they share:
//!
//! - [`station`]: a ground station and simulated robots in this process on loopback,
//!   HTTP helpers, a site router; [`pki`] a test certificate authority;
//! - [`agent`]: an agent in process and a minimal station speaking the agent's keys;
//! - [`bins`]: the workspace's programs; [`process`] waiting for and reaping children;
//! - [`relay`]: a TCP relay that injects link faults; [`stats`]: benchmark statistics;
//! - [`python`]: standard Python checkers (the OpenAPI validator), installed on first use;
//!   [`node`]: Foxglove's own client library and Ajv from npm, the same way;
//! - [`quality`]: the controller against the offline optimum, surfaces × loads × robots.
//!
//! Test-only: no product crate may depend on it.

pub mod agent;
pub mod bins;
pub mod foxglove;
pub mod node;
pub mod pki;
pub mod process;
pub mod python;
pub mod quality;
pub mod relay;
pub mod station;
pub mod stats;

use std::time::Duration;

/// How long a test waits for anything on loopback before it fails.
pub const WAIT: Duration = Duration::from_secs(15);

/// `tests/tools/NAME`: the scripts that standard outside tools run against the system.
pub fn tool(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tools")
        .join(name)
}

/// A free TCP port on loopback (free when asked; a race only with other processes).
#[allow(clippy::unwrap_used)]
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The TOML example of `docs/deployment.md` that contains `marker`: the guide's files
/// are tested as users will copy them.
#[allow(clippy::expect_used)]
pub fn deployment_example(marker: &str) -> String {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/deployment.md"
    ))
    .expect("docs/deployment.md");
    doc.split("```toml\n")
        .skip(1)
        .filter_map(|rest| rest.split("```").next())
        .find(|block| block.contains(marker))
        .unwrap_or_else(|| panic!("no TOML example with {marker:?} in docs/deployment.md"))
        .to_owned()
}

/// The samples of a Prometheus/OpenMetrics exposition, `name{labels}` -> value. Fails on
/// text that does not end in `# EOF` or a line that is neither a comment nor a sample.
#[allow(clippy::unwrap_used)]
pub fn exposition_samples(text: &str) -> std::collections::BTreeMap<String, f64> {
    assert!(text.trim_end().ends_with("# EOF"), "no # EOF:\n{text}");
    text.lines()
        .filter(|line| !line.starts_with('#') && !line.is_empty())
        .map(|line| {
            let (name, value) = line
                .rsplit_once(' ')
                .unwrap_or_else(|| panic!("not a sample: {line}"));
            let value = value
                .parse()
                .unwrap_or_else(|_| panic!("not a number: {line}"));
            (name.to_owned(), value)
        })
        .collect()
}
