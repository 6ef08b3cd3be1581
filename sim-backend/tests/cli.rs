//! `vibrosim` as a user runs it: real processes, real files.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

fn vibrosim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vibrosim"))
        .args(args)
        .output()
        .unwrap()
}

fn json(output: &Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

/// A folder for one test's files, removed when dropped.
fn scratch() -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix("vibrosim-cli-")
        .tempdir()
        .unwrap()
}

#[test]
fn response_prints_the_contract_fields() {
    let v = json(&vibrosim(&[
        "response",
        "--freq-hz",
        "13.5",
        "--hold-chassis",
        "--json",
    ]));
    for key in [
        "freq_hz",
        "freq_ratio",
        "relative_amplitude_m",
        "phase_lag_rad",
        "transmitted_force_n",
        "mean_speed_m_s",
    ] {
        assert!(v[key].is_number(), "{key} missing in {v}");
    }
    assert!((v["phase_lag_rad"].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 0.01);
    assert_eq!(v["mean_speed_m_s"].as_f64().unwrap(), 0.0);
}

#[test]
fn tow_and_table1_print_json() {
    let v = json(&vibrosim(&[
        "tow",
        "--freq-hz",
        "12.5",
        "--surface",
        "pv",
        "--json",
    ]));
    let tow = v["towing_force_n"].as_f64().unwrap();
    assert!(tow > 4.0 && tow < 5.5, "{tow}");
    let v = json(&vibrosim(&["table1", "--json"]));
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 7);
    for row in rows {
        for key in [
            "surface",
            "freq_hz",
            "measured_n",
            "simulated_n",
            "error_ratio",
        ] {
            assert!(!row[key].is_null(), "{key} missing in {row}");
        }
    }
}

#[test]
fn sweep_writes_csv_and_png() {
    let dir = scratch();
    let (csv, png) = (dir.path().join("sweep.csv"), dir.path().join("sweep.png"));
    let out = vibrosim(&[
        "sweep",
        "--from-hz",
        "10",
        "--to-hz",
        "12",
        "--step-hz",
        "0.5",
        "--quantity",
        "amplitude",
        "--hold-chassis",
        "--csv",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "freq_hz,relative_amplitude_m");
    assert_eq!(lines.len(), 6);
    let amplitudes: Vec<f64> = lines[1..]
        .iter()
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!(
        amplitudes.windows(2).all(|w| w[1] > w[0]),
        "rising towards 13.5 Hz: {amplitudes:?}"
    );
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

/// A plot or table that cannot be written is refused before the sweep, as input (exit
/// 2, one line that says why); it was tried after it, and the drawing library's words
/// printed with exit 1 (`ImageError(IoError(Os { code: 2, … }))`). A plot is a PNG: a
/// file of another name is refused and left as it was.
#[test]
fn an_output_that_cannot_be_written_is_refused_as_input() {
    let dir = scratch();
    let precious = dir.path().join("mission.mcap");
    std::fs::write(&precious, "keep me").unwrap();
    let nowhere = dir.path().join("no-such-dir");
    let cases = [
        ("--plot", nowhere.join("speed.png"), "no directory"),
        ("--plot", precious.clone(), "a plot is a PNG image"),
        ("--plot", dir.path().to_owned(), "is a directory"),
        ("--csv", nowhere.join("speed.csv"), "no directory"),
        ("--csv", dir.path().to_owned(), "is a directory"),
    ];
    for (flag, path, needle) in cases {
        let path = path.to_str().unwrap();
        let args = [
            "sweep",
            "--from-hz",
            "10",
            "--to-hz",
            "11",
            "--step-hz",
            "0.5",
            "--quantity",
            "speed",
            flag,
            path,
        ];
        let out = vibrosim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {path}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle) && stderr.contains(path), "{stderr}");
        assert!(out.stdout.is_empty(), "refused before the sweep printed");
    }
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "keep me");
}

#[test]
fn a_config_file_supplies_flags() {
    let dir = scratch();
    let robot = dir.path().join("robot.toml");
    std::fs::write(
        &robot,
        "[robot]\noscillating_mass_kg = 1.6\nchassis_mass_kg = 1.52\n",
    )
    .unwrap();
    let config = dir.path().join("vibrosim.toml");
    std::fs::write(
        &config,
        format!(
            "robot = {:?}\njson = true\n[response]\nfreq_hz = 10.67\nhold_chassis = true\n",
            robot
        ),
    )
    .unwrap();
    let v = json(&vibrosim(&[
        "response",
        "--config",
        config.to_str().unwrap(),
    ]));
    // With M = 1.6 kg the springs resonate at 10.67 Hz: a quarter-turn lag.
    assert!(
        (v["phase_lag_rad"].as_f64().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 0.01,
        "{v}"
    );
}

#[test]
fn bad_input_is_one_line_and_exit_code_2() {
    let dir = scratch();
    let bad_robot = dir.path().join("bad.toml");
    std::fs::write(&bad_robot, "[robot]\noscillating_mass_kg = -1.0\n").unwrap();
    let bad_surface = dir.path().join("slippery.toml");
    std::fs::write(&bad_surface, "[surface]\nmu_kinetic = 0.9\n").unwrap();
    // Each made every figure NaN, printed with exit code 0.
    let feather = dir.path().join("feather.toml");
    std::fs::write(&feather, "[robot]\nchassis_mass_kg = 1e-300\n").unwrap();
    let light = dir.path().join("light.toml");
    std::fs::write(&light, "[robot]\nchassis_mass_kg = 0.001\n").unwrap();
    let precious = dir.path().join("precious.txt");
    std::fs::write(&precious, "keep me").unwrap();
    let cases: [(Vec<&str>, &str); 16] = [
        // A step this small never finished (the integration ran for hours), and a
        // negative one was named by its config field, not its flag.
        (
            vec!["--max-step-s", "1e-12", "response", "--freq-hz", "12"],
            "--max-step-s must be at least 1e-6 s, got 1e-12",
        ),
        (
            vec!["--max-step-s", "-1", "response", "--freq-hz", "12"],
            "--max-step-s must be at least 1e-6 s, got -1",
        ),
        (
            vec!["--max-step-s", "NaN", "response", "--freq-hz", "12"],
            "--max-step-s must be at least 1e-6 s, got NaN",
        ),
        (
            vec![
                "tow",
                "--freq-hz",
                "12",
                "--robot",
                feather.to_str().unwrap(),
            ],
            "robot.chassis_mass_kg must be between 0.001 and 1000, got 1e-300",
        ),
        (
            vec!["tow", "--freq-hz", "12", "--robot", light.to_str().unwrap()],
            "--max-step-s",
        ),
        (vec!["response", "--freq-hz", "1e308"], "between"),
        (vec!["tow", "--freq-hz", "1e-300"], "between"),
        (vec!["response", "--freq-hz", "NaN"], "between"),
        (
            vec!["board", "--pty", precious.to_str().unwrap()],
            "not a pseudo-terminal link",
        ),
        (
            vec![
                "tow",
                "--freq-hz",
                "5",
                "--robot",
                bad_robot.to_str().unwrap(),
            ],
            "oscillating_mass_kg",
        ),
        (
            vec![
                "tow",
                "--freq-hz",
                "5",
                "--robot",
                bad_surface.to_str().unwrap(),
            ],
            "mu_kinetic",
        ),
        (
            vec!["tow", "--freq-hz", "5", "--surface", "ice"],
            "unknown surface",
        ),
        (vec!["response", "--freq-hz", "-3"], "between"),
        // A negative rate is a number out of range, not an unknown argument.
        (
            vec![
                "board",
                "--pty",
                "/tmp/vb-none",
                "--driver-fault-rate",
                "-1",
            ],
            "--driver-fault-rate must be zero or a positive rate per second, got -1",
        ),
        (vec!["response"], "--freq-hz"),
        (
            vec![
                "sweep",
                "--from-hz",
                "5",
                "--to-hz",
                "4",
                "--step-hz",
                "1",
                "--quantity",
                "tow",
            ],
            "--to-hz",
        ),
    ];
    for (args, needle) in cases {
        let out = vibrosim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"));
    }
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "keep me");
    // A huge number is quoted as it was written, not in its three hundred digits
    // (until 2026-12-25 each of these printed them all), and a grid too wide to count
    // is too many points (it overflowed: a panic, exit 101); one past the analyses' top
    // says so as its flag.
    for (args, needle) in [
        (
            vec![
                "sweep",
                "--from-hz",
                "5",
                "--to-hz",
                "500",
                "--step-hz",
                "1e-300",
                "--quantity",
                "tow",
            ],
            "sweep points is too many",
        ),
        (
            vec!["optimum", "--from-hz", "5", "--to-hz", "1e300"],
            "--to-hz must be between 0.1 and 500, got 1e300",
        ),
        (vec!["optimum", "--load-n", "1e300"], "got 1e300"),
        (vec!["optimum", "--slope-deg", "-1e300"], "got -1e300"),
        (vec!["optimum", "--backslip-limit", "1e300"], "got 1e300"),
        (
            vec!["board", "--pty", "/tmp/vb-none", "--drop-rate", "1e300"],
            "got 1e300",
        ),
        (
            vec!["board", "--pty", "/tmp/vb-none", "--stall-rate", "-1e300"],
            "got -1e300",
        ),
    ] {
        let out = vibrosim(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(stderr.len() < 200, "{args:?}: {stderr}");
    }
    // With a step that follows the light chassis, the figure is a number.
    let light = light.to_str().unwrap();
    let out = vibrosim(&[
        "tow",
        "--freq-hz",
        "12",
        "--robot",
        light,
        "--max-step-s",
        "1e-5",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let force = v["towing_force_n"].as_f64().unwrap();
    assert!(force.is_finite() && force > 0.0, "{v}");
    let out = vibrosim(&["--frobnicate"]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&out.stderr)
            .trim_end()
            .lines()
            .count(),
        1
    );
}

/// A frequency out of range is said as the flag (or variable) that gave it: until
/// 2026-12-25 every one read "drive frequency (Hz) must be …", and a sweep's `--to-hz
/// 900` as its grid's point, "got 510.0".
#[test]
fn a_frequency_out_of_range_is_said_as_its_flag() {
    use cli_support::audit::{one_line_error, run};
    let range = "must be between 0.1 and 500";
    let sweep_to_900 = [
        "sweep",
        "--quantity",
        "speed",
        "--from-hz",
        "10",
        "--to-hz",
        "900",
        "--step-hz",
        "100",
    ];
    let variable = "environment variable VIBROBOT_FREQ_HZ";
    for (args, env, said, got) in [
        (
            &["response", "--freq-hz", "0"][..],
            &[][..],
            "--freq-hz",
            "0.0",
        ),
        (&["tow", "--freq-hz", "600"], &[], "--freq-hz", "600.0"),
        (&sweep_to_900, &[], "--to-hz", "900.0"),
        (&["optimum", "--from-hz", "0.01"], &[], "--from-hz", "0.01"),
        (&["response"], &[("VIBROBOT_FREQ_HZ", "0")], variable, "0.0"),
    ] {
        let output = run(Path::new(env!("CARGO_BIN_EXE_vibrosim")), args, env).unwrap();
        let stderr = one_line_error(&output).unwrap_or_else(|e| panic!("{args:?}: {e}"));
        assert!(
            stderr.contains(&format!("{said} {range}, got {got}")),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn help_and_version_succeed() {
    for flag in ["--help", "--version"] {
        let out = vibrosim(&[flag]);
        assert!(out.status.success());
        assert!(!out.stdout.is_empty());
    }
}

/// `vibrosim board --pty LINK` ended by Ctrl-C or a `kill` takes its link away: left
/// behind, it pointed at a pseudo-terminal number the system gives the next terminal
/// opened, and an agent started on LINK would write its frames into that. Until
/// 2026-12-25 both signals ended the board where it was, the link left in place (and
/// with the reader of its status lines gone, the next line panicked).
#[test]
fn a_board_ended_by_a_signal_takes_its_pty_link_away() {
    use std::io::{BufRead, BufReader};
    let dir = scratch();
    for signal in ["-INT", "-TERM"] {
        let link = dir.path().join(format!("board{signal}.pty"));
        let mut board = Command::new(env!("CARGO_BIN_EXE_vibrosim"))
            .args(["board", "--pty", link.to_str().unwrap()])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut ready = String::new();
        BufReader::new(board.stdout.take().unwrap())
            .read_line(&mut ready)
            .unwrap();
        assert!(ready.contains("ready"), "{ready}");
        assert!(link.symlink_metadata().is_ok(), "no link while it runs");
        Command::new("kill")
            .args([signal, &board.id().to_string()])
            .status()
            .unwrap();
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let status = loop {
            if let Some(status) = board.try_wait().unwrap() {
                break status;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{signal}: still running"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let mut stderr = String::new();
        std::io::Read::read_to_string(&mut board.stderr.take().unwrap(), &mut stderr).unwrap();
        assert!(status.success(), "{signal}: {status:?}: {stderr}");
        assert!(
            link.symlink_metadata().is_err(),
            "{signal}: the link was left behind"
        );
        // Its status lines' reader gone (here, after the first), the board goes on and
        // ends quietly: printing the rest panicked its printing thread.
        assert!(!stderr.contains("panicked"), "{signal}: {stderr}");
    }
}

/// Output to a reader that has gone (`vibrosim table1 | true`, `sweep … | head -1`)
/// ends the output quietly, exit 0: `println!` panicked, a backtrace and exit 101.
#[test]
fn output_whose_reader_has_gone_ends_quietly() {
    let program = std::path::Path::new(env!("CARGO_BIN_EXE_vibrosim"));
    for args in [
        vec!["table1"],
        vec!["response", "--freq-hz", "12"],
        vec!["response", "--freq-hz", "12", "--json"],
        vec![
            "sweep",
            "--quantity",
            "speed",
            "--from-hz",
            "10",
            "--to-hz",
            "11",
            "--step-hz",
            "0.5",
        ],
        vec!["optimum", "--from-hz", "10", "--to-hz", "11"],
    ] {
        let (status, stderr) =
            cli_support::audit::run_with_its_reader_gone(program, &args).unwrap();
        assert_eq!(status.code(), Some(0), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
