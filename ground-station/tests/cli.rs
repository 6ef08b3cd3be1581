//! The `ground-station` program's configuration layers, as a user meets them (the
//! program's end-to-end tests live in the workspace's `tests` crate).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use cli_support::audit::{one_line_error, run};
use std::path::Path;
use std::process::Output;

fn station(args: &[&str], env: &[(&str, &str)]) -> Output {
    run(Path::new(env!("CARGO_BIN_EXE_ground-station")), args, env).unwrap()
}

#[test]
fn a_variable_beats_the_file_and_a_flag_beats_both() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("station.toml");
    // Each layer gives an invalid split duration of its own: the error says which won.
    std::fs::write(&file, "[serve]\nsplit_duration_s = -1\n").unwrap();
    let config = file.to_str().unwrap();
    let from_file = one_line_error(&station(&["serve", "--config", config], &[])).unwrap();
    assert!(from_file.contains("got -1"), "{from_file}");
    let env = [("VIBROBOT_SPLIT_DURATION_S", "-2")];
    let from_env = one_line_error(&station(&["serve", "--config", config], &env)).unwrap();
    assert!(from_env.contains("got -2"), "{from_env}");
    let args = ["serve", "--config", config, "--split-duration-s=-3"];
    let from_flag = one_line_error(&station(&args, &env)).unwrap();
    assert!(from_flag.contains("got -3"), "{from_flag}");
}

#[test]
fn a_negative_number_is_a_value_out_of_range_not_an_unknown_argument() {
    for (args, words) in [
        (
            ["replay", "x.mcap", "--rate", "-1"],
            "--rate must be a positive number, got -1",
        ),
        (
            ["replay", "x.mcap", "--start-offset-s", "-1"],
            "--start-offset-s must be between 0 and",
        ),
        // Quoted as written, not in three hundred digits (until 2026-12-25).
        (
            ["replay", "x.mcap", "--start-offset-s", "1e300"],
            "seconds, got 1e300",
        ),
        (
            ["replay", "x.mcap", "--rate", "1e300"],
            "--rate must be at most 1000, got 1e300",
        ),
        (
            [
                "serve",
                "--split-duration-s",
                "1e300",
                "--no-multicast-scouting",
            ],
            "got 1e300",
        ),
        // A split this small made a mission file of each state or two: 200 files in 4 s
        // of one robot (until 2026-12-25).
        (
            [
                "serve",
                "--split-duration-s",
                "0.001",
                "--no-multicast-scouting",
            ],
            "--split-duration-s must be at least 1 and at most 31622400, got 0.001",
        ),
        (
            [
                "serve",
                "--split-size-mb",
                "0.000001",
                "--no-multicast-scouting",
            ],
            "--split-size-mb must be at least 1 and at most 1000000, got 1e-6",
        ),
    ] {
        let stderr = one_line_error(&station(&args, &[])).unwrap();
        assert!(stderr.contains(words), "{args:?}: {stderr}");
        assert!(stderr.len() < 200, "{args:?}: {stderr}");
    }
}

#[test]
fn a_bad_value_in_the_file_names_the_key_and_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("station.toml");
    std::fs::write(&file, "station_id = \"gs-a\"\nbind = \"not an address\"\n").unwrap();
    let stderr = one_line_error(&station(
        &["serve", "--config", file.to_str().unwrap()],
        &[],
    ))
    .unwrap();
    assert!(
        stderr.contains("line 2") && stderr.contains("`bind`"),
        "{stderr}"
    );
}

#[test]
fn a_key_another_command_owns_is_unknown_here() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("router.toml");
    std::fs::write(&file, "bind = \"127.0.0.1:8080\"\n").unwrap();
    let stderr = one_line_error(&station(
        &["router", "--config", file.to_str().unwrap()],
        &[],
    ))
    .unwrap();
    assert!(stderr.contains("unknown key `bind`"), "{stderr}");
    assert!(stderr.contains("ground-station router"), "{stderr}");
}

#[test]
fn teleop_refuses_bad_flags_in_one_line_before_touching_the_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "secret\n").unwrap();
    let token = token.to_str().unwrap();
    let missing = dir.path().join("missing").to_str().unwrap().to_owned();
    let cases: [(&[&str], &str); 6] = [
        (&["teleop", "--token-file", &missing], "--token-file"),
        (
            &["teleop", "--token-file", token, "--url", "station:8080"],
            "http://",
        ),
        (
            &["teleop", "--token-file", token, "--url", "https://station"],
            "--ca-file",
        ),
        (
            &["teleop", "--token-file", token, "--deadman-ms", "20"],
            "--deadman-ms",
        ),
        (
            &["teleop", "--token-file", token, "--robot", "a/b"],
            "--robot",
        ),
        (
            &[
                "teleop",
                "--token-file",
                token,
                "--ca-file",
                token,
                "--url",
                "https://s",
            ],
            "PEM",
        ),
    ];
    for (args, needle) in cases {
        let out = station(args, &[]);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let stderr = one_line_error(&out).unwrap();
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    // Good flags, but no terminal (as under CI): said, not a garbled screen.
    let out = station(&["teleop", "--token-file", token], &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("needs a terminal"), "{stderr}");
    let help = station(&["teleop", "--help"], &[]);
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--latch"));
}

/// Output to a reader that has gone (`ground-station openapi | true`, `report M | head`)
/// ends the output quietly, with the exit code the run had: `println!` panicked, a
/// backtrace and exit 101.
#[test]
fn output_whose_reader_has_gone_ends_quietly() {
    let program = Path::new(env!("CARGO_BIN_EXE_ground-station"));
    let (status, stderr) =
        cli_support::audit::run_with_its_reader_gone(program, &["openapi"]).unwrap();
    assert_eq!(status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
