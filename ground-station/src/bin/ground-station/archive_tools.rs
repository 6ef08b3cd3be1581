//! `replay`, `report` and `recover`: the mission archive's command-line tools.

use ground_station::cli::ReplayArgs;
use std::path::Path;
use std::process::ExitCode;
use tracing::info;

/// `recover` runs before logging starts and exits with `mcap recover`'s codes.
pub fn recover_command(file: &Path, output: Option<&Path>) -> ExitCode {
    use ground_station::archive::ArchiveError;
    let output = output
        .map(Path::to_owned)
        .unwrap_or_else(|| file.with_extension("recovered.mcap"));
    if let Err(e) = cli_support::output_file::check(&output, None) {
        eprintln!("ground-station: error: {e}");
        return ExitCode::from(2);
    }
    match ground_station::archive::recover::recover(file, &output) {
        Ok(r) if r.messages == 0 && r.truncated => {
            eprintln!(
                "ground-station: error: nothing recoverable in {}",
                file.display()
            );
            ExitCode::from(1)
        }
        Ok(r) => {
            cli_support::outln!(
                "{} messages written to {}{}",
                r.messages,
                output.display(),
                if r.truncated {
                    " (the end of the input was lost)"
                } else {
                    ""
                }
            );
            ExitCode::from(if r.truncated { 3 } else { 0 })
        }
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            // A wrong command line (no such mission, not a file, the output onto it) is
            // exit 2, as everywhere; the rest are mcap recover's "nothing recoverable".
            let usage = match &e {
                ArchiveError::OutputIsInput(_) | ArchiveError::NotAFile(_) => true,
                ArchiveError::Io { path, .. } => path == file,
                _ => false,
            };
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}

/// The warning for a file with no end: what `doing` does with it, and how to make it whole.
fn not_whole_warning(file: &Path, doing: &str) -> String {
    format!(
        "ground-station: warning: {} cannot be read to its end (a mission still being \
         recorded ends in the middle of its next chunk, a crash leaves one cut short): this \
         {doing} what comes before; `ground-station recover {}` writes a complete copy",
        file.display(),
        file.display()
    )
}

pub fn replay_command(args: ReplayArgs) -> ExitCode {
    use ground_station::archive::replay::{self, Payload, ReplayControl, ReplayOptions, Timeline};
    use ground_station::archive::replay_stream;
    let fail = |e: String, code: u8| {
        let e = cli_support::blamed(&e);
        cli_support::eprint_after_logs(&format!("ground-station: error: {e}"));
        ExitCode::from(code)
    };
    if !(args.rate.is_finite() && args.rate > 0.0) {
        return fail(
            format!("--rate must be a positive number, got {:?}", args.rate),
            2,
        );
    }
    let max_offset = ground_station::api::MAX_REPLAY_OFFSET_S;
    if !(args.start_offset_s.is_finite() && (0.0..=max_offset).contains(&args.start_offset_s)) {
        return fail(
            format!(
                "--start-offset-s must be between 0 and {max_offset} seconds, got {:?}",
                args.start_offset_s
            ),
            2,
        );
    }
    if args.rate > 1000.0 {
        return fail(
            format!("--rate must be at most 1000, got {:?}", args.rate),
            2,
        );
    }
    // A mission still being recorded (or cut short by a crash) has no end yet: it
    // replays what it holds, as the station's own replays of the current mission do.
    // Read as it plays: a file may hold millions of messages.
    let mut timeline = match replay_stream::Streamed::open(&args.file, args.robot.as_deref()) {
        Ok(timeline) => timeline,
        Err(e) => return fail(e.to_string(), 2),
    };
    if !timeline.ends_whole() {
        cli_support::eprint_after_logs(&not_whole_warning(&args.file, "replays"));
    }
    let start_offset = std::time::Duration::from_secs_f64(args.start_offset_s);
    timeline.seek(start_offset.as_nanos() as u64);
    if timeline.current().is_none() {
        if let Some(e) = timeline.take_error() {
            return fail(e.to_string(), 2);
        }
        return fail(
            format!(
                "--start-offset-s {} is past the end of the mission: it spans {:.3} s",
                args.start_offset_s,
                timeline.read_to().as_secs_f64()
            ),
            2,
        );
    }
    let span_s = timeline.summarised_span().map(|span| span.as_secs_f64());
    let (ns, config) = match (args.zenoh.namespace(), args.zenoh.to_config()) {
        (Ok(ns), Ok(config)) => (proto::keys::replay_namespace(&ns), config),
        (Err(e), _) => return fail(e.to_string(), 2),
        (_, Err(e)) => return fail(e.to_string(), 2),
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => return fail(format!("cannot start the async runtime: {e}"), 1),
    };
    let result = runtime.block_on(async move {
        let session = zenoh::open(config).await.map_err(|e| {
            format!(
                "cannot open the Zenoh session: {}",
                fleet_link::plain_zenoh_error(e)
            )
        })?;
        let bar = indicatif::ProgressBar::new((span_s.unwrap_or(0.0) * 10.0).ceil() as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {msg}") {
            bar.set_style(style);
        }
        let control = std::sync::Arc::new(ReplayControl::default());
        let stopper = control.clone();
        tokio::spawn(async move {
            cli_support::shutdown_signal().await;
            stopper.stop();
        });
        let length = span_s.map_or_else(|| "being recorded".to_owned(), |s| format!("{s:.1} s"));
        info!(namespace = %ns, rate = args.rate, "replaying {} ({length})", args.file.display());
        let options = ReplayOptions {
            rate: args.rate,
            looped: args.looped,
            start_offset,
        };
        let sent = replay::play(&mut timeline, options, &control, |m| {
            use zenoh::Wait;
            let (key, bytes) = match &m.payload {
                Payload::State(state) => (
                    proto::keys::robot_state(&ns, &m.robot_id),
                    proto::encode(state),
                ),
                Payload::Event(event) => (
                    proto::keys::robot_events(&ns, &m.robot_id),
                    proto::encode(event),
                ),
            };
            if let Ok(bytes) = bytes {
                if let Err(e) = session.put(key, bytes).wait() {
                    tracing::warn!("replay publish failed: {e}");
                }
            }
            let at = m.offset_ns as f64 * 1e-9;
            bar.set_position((at * 10.0) as u64);
            bar.set_message(format!("{at:.1} s of {length}"));
        })
        .await;
        bar.finish_and_clear();
        info!("replayed {sent} messages");
        let _ = session.close().await;
        // A file damaged past where it began to play ends the replay there.
        timeline.take_error().map_or(Ok(()), |e| Err(e.to_string()))
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => fail(e, 1),
    }
}

pub fn report_command(
    file: &Path,
    plot: Option<&Path>,
    robot: Option<&str>,
    json: bool,
) -> ExitCode {
    use ground_station::archive::report;
    if let Some(out) = plot {
        let refused =
            cli_support::output_file::check(out, Some(cli_support::output_file::PNG_PLOT));
        if let Err(e) = refused {
            eprintln!("ground-station: error: {e}");
            return ExitCode::from(2);
        }
    }
    let series_of = match (plot, robot) {
        (None, _) => report::SeriesOf::Nobody,
        (Some(_), Some(id)) => report::SeriesOf::Robot(id.to_owned()),
        (Some(_), None) => report::SeriesOf::FirstRobot,
    };
    let (mut summary, series) = match report::report(file, &series_of) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(id) = robot {
        summary.robots.retain(|r| r.robot_id == id);
        if summary.robots.is_empty() {
            let none = ground_station::archive::ArchiveError::Empty {
                path: file.to_owned(),
                robot: Some(id.to_owned()),
            };
            eprintln!("ground-station: error: {none}");
            return ExitCode::from(2);
        }
    }
    if !summary.complete {
        eprintln!("{}", not_whole_warning(file, "reports"));
    }
    if let Some(out) = plot {
        let chosen = robot
            .map(str::to_owned)
            .or_else(|| series.keys().next().cloned());
        let Some((id, s)) = chosen.and_then(|id| series.get(&id).map(|s| (id, s))) else {
            eprintln!("ground-station: error: no such robot in {}", file.display());
            return ExitCode::from(2);
        };
        if let Err(e) = report::plot(&id, s, out) {
            eprintln!("ground-station: error: {e}");
            return ExitCode::from(1);
        }
    }
    if json {
        match serde_json::to_string(&summary) {
            Ok(text) => cli_support::outln!("{text}"),
            Err(e) => {
                eprintln!("ground-station: error: {e}");
                return ExitCode::from(1);
            }
        }
    } else {
        cli_support::outln!("{}", summary.file);
        for r in &summary.robots {
            cli_support::outln!(
                "robot {}: {} states over {:.1} s",
                r.robot_id,
                r.states,
                r.duration_s
            );
            cli_support::outln!(
                "  distance {} m (path {} m), mean speed {} m/s, max {} m/s",
                fixed(r.distance_m, 3),
                fixed(r.path_length_m, 3),
                fixed(r.mean_speed_m_s, 4),
                fixed(r.max_speed_m_s, 4)
            );
            if r.mean_drive_freq_hz > 0.0 {
                cli_support::outln!(
                    "  drive {:.2} Hz vs natural {:.2} Hz (means while driving)",
                    r.mean_drive_freq_hz,
                    r.mean_natural_freq_hz
                );
            } else {
                cli_support::outln!("  not driven");
            }
            cli_support::outln!(
                "  peak transmitted force {:.2} N, back-slip mean {:.2} % max {:.2} %",
                r.peak_transmitted_force_n,
                100.0 * r.mean_backslip_ratio,
                100.0 * r.max_backslip_ratio
            );
            cli_support::outln!(
                "  commands {}, failsafe events {}, fault events {}",
                r.commands,
                r.failsafe_events,
                r.fault_events
            );
            if let Some(info) = &r.info {
                let robot = &info.robot;
                cli_support::outln!(
                    "  robot-agent {} ({} backend): M {} kg, chassis {} kg, m·e {} kg·m, k {} N/m, ζ {}",
                    info.agent_version,
                    info.backend.name(),
                    robot.oscillating_mass_kg,
                    robot.chassis_mass_kg,
                    robot.eccentric_mass_kg * robot.eccentricity_m,
                    robot.spring_stiffness_n_m,
                    robot.damping_ratio
                );
            }
        }
        if !summary.markers.is_empty() {
            cli_support::outln!("markers:");
            for m in &summary.markers {
                cli_support::outln!("  {:>9.3} s  {}  {}", m.mission_time_s, m.time, m.label);
            }
        }
    }
    ExitCode::SUCCESS
}

/// `value` to `decimals` places, without the sign of a value that rounds to zero: an
/// idle robot's distance of -0.00001 m is "0.000", not "-0.000".
fn fixed(value: f64, decimals: usize) -> String {
    let text = format!("{value:.decimals$}");
    match text.strip_prefix('-') {
        Some(digits) if digits.chars().all(|c| c == '0' || c == '.') => digits.to_owned(),
        _ => text,
    }
}

#[cfg(test)]
mod tests {
    use super::fixed;

    #[test]
    fn a_figure_that_rounds_to_zero_has_no_sign() {
        assert_eq!(fixed(-0.00001, 3), "0.000");
        assert_eq!(fixed(-0.0, 4), "0.0000");
        assert_eq!(fixed(-0.0006, 3), "-0.001");
        assert_eq!(fixed(1.23456, 3), "1.235");
        assert_eq!(fixed(-2.5, 1), "-2.5");
    }
}
