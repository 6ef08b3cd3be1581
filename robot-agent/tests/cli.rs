//! The `robot-agent` program's configuration layers, as a user meets them (the program's
//! end-to-end tests live in the workspace's `tests` crate).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cli_support::audit::{one_line_error, run};
use std::path::Path;
use std::process::Output;

fn agent(args: &[&str], env: &[(&str, &str)]) -> Output {
    run(Path::new(env!("CARGO_BIN_EXE_robot-agent")), args, env).unwrap()
}

/// An `agent.toml` holding `text`, in a folder removed when the first is dropped.
fn agent_toml(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("agent.toml");
    std::fs::write(&file, text).unwrap();
    (dir, file)
}

#[test]
fn a_bad_variable_is_refused_by_the_flags_own_check() {
    let output = agent(
        &["--id", "r1", "--backend", "sim"],
        &[("VIBROBOT_BACKSLIP_LIMIT", "5")],
    );
    let stderr = one_line_error(&output).unwrap();
    assert!(
        stderr.contains("environment variable VIBROBOT_BACKSLIP_LIMIT must be above 0"),
        "{stderr}"
    );
}

#[test]
fn a_negative_number_is_a_value_out_of_range_not_an_unknown_argument() {
    let output = agent(&["--id", "r1", "--backslip-limit", "-1"], &[]);
    let stderr = one_line_error(&output).unwrap();
    assert!(
        stderr.contains("--backslip-limit must be above 0") && stderr.contains("got -1"),
        "{stderr}"
    );
}

/// A state leaves at most once a control period (10 ms), and the loop's schedule has a
/// floor of one every 10 s: until 2026-12-25 `--telemetry-hz 500` ran at 100 and 0.01 at
/// 0.1, both without a word.
#[test]
fn a_telemetry_rate_the_agent_cannot_keep_is_refused() {
    for (value, needle) in [
        ("500", "--telemetry-hz must be 0.1 to 100 (a state each 10 ms control period at most), got 500.0"),
        ("0.01", "--telemetry-hz must be 0.1 to 100 (a state each 10 ms control period at most), got 0.01"),
    ] {
        let output = agent(&["--id", "r1", "--backend", "sim", "--telemetry-hz", value], &[]);
        assert_eq!(output.status.code(), Some(2), "{value}: {output:?}");
        let stderr = one_line_error(&output).unwrap();
        assert!(stderr.contains(needle), "{value}: {stderr}");
    }
}

#[test]
fn a_huge_number_is_quoted_as_written() {
    // Until 2026-12-25 each printed the number's three hundred digits.
    for (flag, value, needle) in [
        (
            "--backslip-limit",
            "1e300",
            "at most 1 (a share of the distance rolled), got 1e300",
        ),
        ("--telemetry-hz", "1e300", "at most), got 1e300"),
        (
            "--travel-limits",
            "1e300,-1e300",
            "the lower travel limit (1e300 m) must be below the upper one (-1e300 m)",
        ),
    ] {
        let output = agent(&["--id", "r1", "--backend", "sim", flag, value], &[]);
        let stderr = one_line_error(&output).unwrap();
        assert!(stderr.contains(needle), "{flag}: {stderr}");
        assert!(stderr.len() < 200, "{flag}: {stderr}");
    }
}

#[test]
fn an_endpoint_that_cannot_be_reached_is_refused_at_start_in_a_sentence() {
    // From a config file, as a robot computer's agent.toml would give it.
    let (_dir, file) = agent_toml("connect = [\"tcp/10.0.0.1:74470\"]\n");
    // An agent that took it would run, retrying for ever: `run` kills it at its limit.
    let config = file.to_str().unwrap();
    let output = agent(
        &[
            "--id",
            "r1",
            "--backend",
            "sim",
            "--no-multicast-scouting",
            "--config",
            config,
        ],
        &[],
    );
    let stderr = one_line_error(&output).unwrap();
    assert!(
        stderr.contains("the port must be 1 to 65535, got \"74470\""),
        "{stderr}"
    );
}

#[test]
fn an_unknown_config_key_names_the_key_and_the_file() {
    let (_dir, file) = agent_toml("id = \"r1\"\ntelemetry_hertz = 20\n");
    let output = agent(&["--config", file.to_str().unwrap()], &[]);
    let stderr = one_line_error(&output).unwrap();
    assert!(stderr.contains("`telemetry_hertz`"), "{stderr}");
    assert!(stderr.contains(file.to_str().unwrap()), "{stderr}");
    assert!(stderr.contains("line 2"), "{stderr}");
}

#[test]
fn help_names_the_variables() {
    let output = agent(&["--help"], &[]);
    assert_eq!(output.status.code(), Some(0));
    let help = String::from_utf8_lossy(&output.stdout);
    assert!(help.contains("VIBROBOT_TELEMETRY_HZ"), "{help}");
}
