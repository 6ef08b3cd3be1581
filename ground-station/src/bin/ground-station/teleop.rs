//! `ground-station teleop`: checks its flags, then hands the terminal to the console.

use ground_station::cli::TeleopArgs;
use ground_station::teleop::{self, link::Target, TeleopOptions};
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

fn options(args: TeleopArgs) -> Result<TeleopOptions, String> {
    let url = args
        .url
        .unwrap_or_else(|| "http://127.0.0.1:8080".to_owned());
    let (_, _, https) = teleop::link::parse_url(&url).map_err(|e| e.to_string())?;
    let token_file = args
        .token_file
        .unwrap_or_else(|| Path::new("missions").join(".token"));
    let token = std::fs::read_to_string(&token_file)
        .map_err(|e| {
            format!(
                "--token-file {}: {e} (the station's token; `demo` and `serve` write it into their --archive-dir)",
                token_file.display()
            )
        })?
        .trim()
        .to_owned();
    if token.is_empty() {
        return Err(format!("--token-file {} is empty", token_file.display()));
    }
    let tls = match (&args.ca_file, https) {
        (Some(ca), _) => {
            let pem = std::fs::read(ca).map_err(|e| format!("--ca-file {}: {e}", ca.display()))?;
            Some(ground_station::tls::tls_trusting(&pem).map_err(|e| format!("--ca-file {}: {e}", ca.display()))?)
        }
        (None, true) => {
            return Err(format!(
                "--url {url} is https: give --ca-file with the CA that signed the station's certificate"
            ))
        }
        (None, false) => None,
    };
    let deadman_ms = args.deadman_ms.unwrap_or(500);
    if !(100..=5000).contains(&deadman_ms) {
        return Err(format!(
            "--deadman-ms must be between 100 and 5000, got {deadman_ms}"
        ));
    }
    if let Some(robot) = &args.robot {
        if !proto::keys::is_valid_id(robot) {
            return Err(format!(
                "--robot {robot:?} must be {}",
                proto::keys::ID_RULE
            ));
        }
    }
    Ok(TeleopOptions {
        target: Target {
            url,
            token,
            tls,
            hz: 20,
        },
        robot: args.robot,
        latch: args.latch,
        deadman: Duration::from_millis(deadman_ms),
    })
}

pub fn command(args: TeleopArgs) -> ExitCode {
    let options = match options(args) {
        Ok(options) => options,
        Err(e) => {
            eprintln!(
                "ground-station: error: {}",
                cli_support::blamed(&e.to_string())
            );
            return ExitCode::from(2);
        }
    };
    // No log lines on the console's screen: they would tear it.
    cli_support::run_async("ground-station", async move {
        teleop::run(options).await.map_err(anyhow::Error::from)
    })
}
