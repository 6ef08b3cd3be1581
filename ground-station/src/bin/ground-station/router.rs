//! `router` and `acl`: a bare Zenoh router for a site, and the access-control section a
//! fleet ACL file stands for.

use fleet_link::ZenohArgs;
use ground_station::cli::RouterArgs;
use std::path::Path;
use std::process::ExitCode;
use tracing::info;

/// `ground-station router`: validate everything (exit 2 on a mistake), then route until
/// SIGINT or SIGTERM.
pub fn command(args: RouterArgs) -> ExitCode {
    let planned = plan(&args.zenoh, args.acl.as_deref());
    match planned {
        Ok((config, acl)) => cli_support::run_async("ground-station", run(config, acl)),
        Err(e) => {
            let e = cli_support::blamed(&format!("{e:#}"));
            cli_support::eprint_after_logs(&format!("ground-station: error: {e}"));
            ExitCode::from(2)
        }
    }
}

pub fn acl_command(file: &Path) -> ExitCode {
    match fleet_link::FleetAcl::load(file) {
        Ok(acl) => {
            let section = serde_json::json!({ "access_control": acl.to_zenoh() });
            match serde_json::to_string_pretty(&section) {
                Ok(text) => {
                    cli_support::outln!("{text}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("ground-station: error: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            eprintln!("ground-station: error: {e}");
            ExitCode::from(2)
        }
    }
}

/// The router's configuration, and whether it enforces an ACL.
pub fn plan(zenoh: &ZenohArgs, acl: Option<&Path>) -> anyhow::Result<(zenoh::Config, bool)> {
    let mut acl = acl
        .map(fleet_link::FleetAcl::load)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    if let Some(acl) = acl.as_mut() {
        // The fleet file's own namespace wins; else the router's --namespace.
        if acl.namespace.is_none() {
            acl.namespace = Some(zenoh.namespace()?);
        }
    }
    let config = fleet_link::router_config(zenoh, acl.as_ref())?;
    Ok((config, acl.is_some()))
}

async fn run(config: zenoh::Config, acl: bool) -> anyhow::Result<()> {
    let described = fleet_link::describe_endpoints(&config);
    // A router meshed with others (`--connect`) says when that mesh link comes and goes.
    let session = fleet_link::link_watch::open_watched(config, |_, _| {})
        .await
        .map_err(|e| {
            anyhow::anyhow!(
                "cannot start the Zenoh router: {}",
                fleet_link::plain_zenoh_error(e)
            )
        })?;
    info!(
        zid = %session.zid(),
        access_control = acl,
        "Zenoh router up: {described}"
    );
    cli_support::shutdown_signal().await;
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing the router: {e}"))?;
    Ok(())
}
