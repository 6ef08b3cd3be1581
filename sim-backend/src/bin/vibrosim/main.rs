//! `vibrosim`: the offline simulator's command line. See `vibrosim --help`.

mod cli;

use cli::{Cli, Command, SweepArgs};
use indicatif::{ProgressBar, ProgressStyle};
use robot_model::RobotFile;
use sim_backend::analysis::steady::drive_frequency;
use sim_backend::analysis::sweep::frequency_grid;
use sim_backend::analysis::{response, sweep, tow, MeasureOptions, Quantity, SweepPoint};
use sim_backend::{table1, MotorKind, SimConfig};
use std::io::Write;
use std::process::ExitCode;

/// A failure, with the exit code it maps to.
enum Failure {
    /// The user's input cannot work (exit 2).
    Input(String),
    /// Something else went wrong, e.g. an output file (exit 1).
    Runtime(String),
}

fn input<E: std::fmt::Display>(e: E) -> Failure {
    Failure::Input(e.to_string())
}

fn main() -> ExitCode {
    let cli: Cli = match cli_support::parse_or_exit("vibrosim") {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    match run(&cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(message)) => {
            eprintln!("vibrosim: error: {}", cli_support::blamed(&message));
            ExitCode::from(2)
        }
        Err(Failure::Runtime(message)) => {
            eprintln!("vibrosim: error: {message}");
            ExitCode::from(1)
        }
    }
}

fn run(cli: &Cli) -> Result<(), Failure> {
    let config = sim_config(cli)?;
    let json = cli.common.json;
    let options = MeasureOptions::default();
    match &cli.command {
        Command::Response(args) => {
            let freq = required(args.freq_hz, "--freq-hz")?;
            let freq = drive_frequency("--freq-hz", freq).map_err(input)?;
            let r = response(&config, freq, args.hold_chassis, &options).map_err(input)?;
            if json {
                print_json(&r)
            } else {
                cli_support::outln!(
                    "drive frequency      {:.4} Hz (ratio {:.4} to f_n = {:.4} Hz)",
                    r.freq_hz,
                    r.freq_ratio,
                    config.robot.natural_freq_hz()
                );
                cli_support::outln!("stroke amplitude     {:.6} m", r.relative_amplitude_m);
                cli_support::outln!(
                    "phase lag            {:.4} rad ({:.1}°)",
                    r.phase_lag_rad,
                    r.phase_lag_rad.to_degrees()
                );
                cli_support::outln!("transmitted force    {:.4} N", r.transmitted_force_n);
                cli_support::outln!("mean speed           {:.5} m/s", r.mean_speed_m_s);
                cli_support::outln!(
                    "back-slip            {:.2} % of distance rolled",
                    100.0 * r.backslip_ratio
                );
                cli_support::outln!("electrical power     {:.3} W", r.electrical_power_w);
                Ok(())
            }
        }
        Command::Tow(args) => {
            let freq = required(args.freq_hz, "--freq-hz")?;
            let freq = drive_frequency("--freq-hz", freq).map_err(input)?;
            let t = tow(&config, freq, &options).map_err(input)?;
            if json {
                print_json(&t)
            } else {
                cli_support::outln!(
                    "towing force {:.4} N at {:.4} Hz",
                    t.towing_force_n,
                    t.freq_hz
                );
                Ok(())
            }
        }
        Command::Sweep(args) => run_sweep(&config, args, json, &options),
        Command::Optimum(args) => run_optimum(&config, args, json, &options),
        Command::Table1 => run_table1(json),
        Command::Board(args) => run_board(cli.common.motor.is_some(), config, args),
    }
}

fn required(value: Option<f64>, flag: &str) -> Result<f64, Failure> {
    value.ok_or_else(|| {
        Failure::Input(format!(
            "{flag} is required (or {} in the --config file)",
            flag.trim_start_matches("--").replace('-', "_")
        ))
    })
}

/// Robot file, surface preset and motor choice made into one simulation setup.
fn sim_config(cli: &Cli) -> Result<SimConfig, Failure> {
    let file = match &cli.common.robot {
        Some(path) => RobotFile::load(path).map_err(input)?,
        None => RobotFile::default(),
    };
    file.validate(cli.common.surface.as_deref())
        .map_err(input)?;
    let config = SimConfig {
        robot: file.robot,
        motor: file.motor,
        surface: file.surface(cli.common.surface.as_deref()).map_err(input)?,
        motor_kind: cli
            .common
            .motor
            .map(MotorKind::from)
            .unwrap_or(MotorKind::Ideal),
        sensors: file.sensors,
        // Its range is `SimConfig::validate`'s, below.
        max_step_s: cli
            .common
            .max_step_s
            .unwrap_or(sim_backend::sim::DEFAULT_MAX_STEP_S),
        ..SimConfig::default()
    };
    let config = SimConfig {
        load: match cli.common.load_n {
            None => config.load,
            Some(f) if f.is_finite() && (0.0..=1000.0).contains(&f) => {
                sim_backend::Load::Constant { force_n: -f }
            }
            Some(f) => {
                return Err(Failure::Input(format!(
                    "--load-n must be a drag between 0 and 1000 N, got {f:?}"
                )))
            }
        },
        slope_rad: match cli.common.slope_deg {
            None => config.slope_rad,
            Some(a) if a.is_finite() && (-30.0..=30.0).contains(&a) => a.to_radians(),
            Some(a) => {
                return Err(Failure::Input(format!(
                    "--slope-deg must be between -30 and 30 degrees, got {a:?}"
                )))
            }
        },
        ..config
    };
    config.validate().map_err(input)?;
    Ok(config)
}

fn run_optimum(
    config: &SimConfig,
    args: &cli::OptimumArgs,
    json: bool,
    options: &MeasureOptions,
) -> Result<(), Failure> {
    let limit = args.backslip_limit.unwrap_or(0.02);
    if !(limit.is_finite() && limit > 0.0 && limit <= 1.0) {
        return Err(Failure::Input(format!(
            "--backslip-limit must be above 0 and at most 1 (a share of the distance rolled), got {limit:?}"
        )));
    }
    let freqs = frequency_grid(
        args.from_hz.unwrap_or(5.0),
        args.to_hz.unwrap_or(config.motor.max_speed_hz),
        args.step_hz.unwrap_or(0.25),
    )
    .map_err(input)?;
    let bar = ProgressBar::new(freqs.len() as u64 + 8);
    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} frequencies, {eta} left")
    {
        bar.set_style(style);
    }
    let best = sim_backend::analysis::optimum(config, &freqs, limit, options, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .map_err(input)?;
    bar.finish_and_clear();
    if json {
        return print_json(&serde_json::json!({
            "backslip_limit": limit,
            "load_n": match config.load { sim_backend::Load::Constant { force_n } => -force_n, _ => 0.0 },
            "slope_deg": config.slope_rad.to_degrees(),
            "optimum": best,
        }));
    }
    match best {
        Some(o) => {
            cli_support::outln!("best constant drive  {:.3} Hz (back-slip limit {:.1} %)", o.freq_hz, 100.0 * limit);
            cli_support::outln!("mean speed           {:.5} m/s", o.mean_speed_m_s);
            cli_support::outln!("back-slip            {:.2} % of distance rolled", 100.0 * o.backslip_ratio);
            cli_support::outln!("electrical power     {:.3} W", o.electrical_power_w);
            cli_support::outln!("metres per joule     {:.5} m/J", o.metres_per_joule);
        }
        None => cli_support::outln!(
            "no drive frequency moves the robot forward within {:.1} % back-slip: the load is too much for this ground",
            100.0 * limit
        ),
    }
    Ok(())
}

fn run_sweep(
    config: &SimConfig,
    args: &SweepArgs,
    json: bool,
    options: &MeasureOptions,
) -> Result<(), Failure> {
    let from = required(args.from_hz, "--from-hz")?;
    let to = required(args.to_hz, "--to-hz")?;
    let step = required(args.step_hz, "--step-hz")?;
    let quantity: Quantity = args
        .quantity
        .ok_or_else(|| Failure::Input("--quantity is required: tow, speed or amplitude".into()))?
        .into();
    let freqs = frequency_grid(from, to, step).map_err(input)?;
    use cli_support::output_file::{check, PNG_PLOT};
    if let Some(path) = &args.plot {
        check(path, Some(PNG_PLOT)).map_err(input)?;
    }
    if let Some(path) = &args.csv {
        check(path, None).map_err(input)?;
    }
    let bar = if freqs.len() >= 20 {
        let bar = ProgressBar::new(freqs.len() as u64);
        if let Ok(style) =
            ProgressStyle::with_template("{bar:40} {pos}/{len} frequencies, {eta} left")
        {
            bar.set_style(style);
        }
        Some(bar)
    } else {
        None
    };
    let mut progress = |done: usize, _total: usize| {
        if let Some(bar) = &bar {
            bar.set_position(done as u64);
        }
    };
    let points = sweep(
        config,
        &freqs,
        quantity,
        args.hold_chassis,
        options,
        &mut progress,
    )
    .map_err(input)?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    if let Some(path) = &args.csv {
        write_csv(path, quantity, &points)?;
    }
    if let Some(path) = &args.plot {
        let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.freq_hz, p.value)).collect();
        let title = format!("{} vs drive frequency", quantity.column());
        sim_backend::plot::line_plot(
            path,
            &title,
            "drive frequency [Hz]",
            &format!("{} [{}]", quantity.column(), quantity.unit()),
            &xy,
        )
        .map_err(|e| Failure::Runtime(e.to_string()))?;
    }
    if json {
        print_json(
            &serde_json::json!({ "quantity": quantity, "unit": quantity.unit(), "points": points }),
        )
    } else {
        cli_support::outln!("freq_hz,{}", quantity.column());
        for p in &points {
            cli_support::outln!("{:.4},{:.6e}", p.freq_hz, p.value);
        }
        Ok(())
    }
}

fn write_csv(
    path: &std::path::Path,
    quantity: Quantity,
    points: &[SweepPoint],
) -> Result<(), Failure> {
    let mut text = format!("freq_hz,{}\n", quantity.column());
    for p in points {
        text.push_str(&format!("{},{}\n", p.freq_hz, p.value));
    }
    std::fs::write(path, text)
        .map_err(|e| Failure::Runtime(format!("cannot write {}: {e}", path.display())))
}

fn run_board(
    motor_chosen: bool,
    mut config: SimConfig,
    args: &cli::BoardArgs,
) -> Result<(), Failure> {
    if !motor_chosen {
        config.motor_kind = MotorKind::Dc;
    }
    for (name, p) in [
        ("--drop-rate", args.drop_rate),
        ("--corrupt-rate", args.corrupt_rate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(Failure::Input(format!(
                "{name} must be a probability between 0 and 1, got {p:?}"
            )));
        }
    }
    for (name, r) in [
        ("--stall-rate", args.stall_rate),
        ("--disconnect-rate", args.disconnect_rate),
        ("--driver-fault-rate", args.driver_fault_rate),
    ] {
        if !(r.is_finite() && r >= 0.0) {
            return Err(Failure::Input(format!(
                "{name} must be zero or a positive rate per second, got {r:?}"
            )));
        }
    }
    let port = match (&args.pty, &args.device) {
        (Some(path), _) => {
            sim_backend::board::check_pty_link(path).map_err(input)?;
            sim_backend::board::Port::Pty(path.clone())
        }
        (None, Some(device)) => sim_backend::board::Port::Device(device.clone()),
        (None, None) => return Err(Failure::Input("give --pty PATH or --device DEV".into())),
    };
    let faults = sim_backend::board::Faults {
        drop_rate: args.drop_rate,
        corrupt_rate: args.corrupt_rate,
        stall_rate: args.stall_rate,
        disconnect_rate: args.disconnect_rate,
        driver_fault_rate: args.driver_fault_rate,
        seed: args.seed,
    };
    let (control, events) = sim_backend::board::BoardControl::new();
    // Ctrl-C and a `kill` end the board as a stop does, so that it takes its link away.
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, control.stop_flag())
            .map_err(|e| Failure::Runtime(format!("cannot handle signal {signal}: {e}")))?;
    }
    // Status lines as JSON, for scripts and tests.
    std::thread::spawn(move || {
        let mut out = std::io::stdout();
        for event in events {
            let line = serde_json::json!({ "event": event.kind, "detail": event.detail });
            // A reader gone (`| head -1`) ends the lines, not the board.
            if writeln!(out, "{line}").and_then(|()| out.flush()).is_err() {
                break;
            }
        }
    });
    sim_backend::board::run(&port, config, faults, &control)
        .map_err(|e| Failure::Runtime(e.to_string()))
}

fn run_table1(json: bool) -> Result<(), Failure> {
    let rows = table1::compare().map_err(input)?;
    let rms = table1::rms_error(&rows);
    if json {
        return print_json(&serde_json::json!({ "rows": rows, "rms_error_ratio": rms }));
    }
    cli_support::outln!(
        "{:<8} {:>6} {:>8} {:>11} {:>12} {:>8}",
        "surface",
        "config",
        "freq_hz",
        "measured_n",
        "simulated_n",
        "error"
    );
    for r in &rows {
        cli_support::outln!(
            "{:<8} {:>6} {:>8.2} {:>11.2} {:>12.2} {:>7.1}%",
            r.surface,
            format!("{:?}", r.configuration),
            r.freq_hz,
            r.measured_n,
            r.simulated_n,
            100.0 * r.error_ratio
        );
    }
    cli_support::outln!("RMS error {:.1}%", 100.0 * rms);
    Ok(())
}

fn print_json<T: serde::Serialize>(value: &T) -> Result<(), Failure> {
    let text = serde_json::to_string(value).map_err(|e| Failure::Runtime(e.to_string()))?;
    cli_support::outln!("{text}");
    Ok(())
}

cli_support::audit_program_test!(
    <cli::Cli as clap::CommandFactory>::command(),
    include_str!("../../../../docs/interfaces.md")
);
