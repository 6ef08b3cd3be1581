//! The `robot-agent` program's configuration layers, as a user meets them (the program's
//! end-to-end tests live in the workspace's `tests` crate).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Output};

fn agent(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_robot-agent"));
    command.args(args);
    for (name, value) in env {
        command.env(name, value);
    }
    command.output().unwrap()
}

fn one_line_error(output: &Output) -> String {
    assert_eq!(output.status.code(), Some(2), "{output:?}");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    stderr
}

#[test]
fn a_bad_variable_is_refused_by_the_flags_own_check() {
    let output = agent(
        &["--id", "r1", "--backend", "sim"],
        &[("VIBROBOT_BACKSLIP_LIMIT", "5")],
    );
    let stderr = one_line_error(&output);
    assert!(
        stderr.contains("--backslip-limit must be above 0"),
        "{stderr}"
    );
}

#[test]
fn an_unknown_config_key_names_the_key_and_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("agent.toml");
    std::fs::write(&file, "id = \"r1\"\ntelemetry_hertz = 20\n").unwrap();
    let output = agent(&["--config", file.to_str().unwrap()], &[]);
    let stderr = one_line_error(&output);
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
