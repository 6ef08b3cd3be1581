//! A bare Zenoh router for a site: robots and stations connect to it in client mode, and
//! it enforces the fleet's access-control policy. The same configuration serves
//! `zenohd`, for sites that already run it.

use crate::acl::FleetAcl;
use crate::zenoh_args::{ZenohArgs, ZenohConfigError, ZenohMode};

/// Where a router listens when not told: every interface, Zenoh's usual port.
pub const DEFAULT_ROUTER_LISTEN: &str = "tcp/0.0.0.0:7447";

/// The configuration of a router-mode session: `args` with the mode forced to router,
/// a default listener, and `acl` as its `access_control` section.
pub fn router_config(
    args: &ZenohArgs,
    acl: Option<&FleetAcl>,
) -> Result<zenoh::Config, ZenohConfigError> {
    if let Some(mode) = args.mode.filter(|m| *m != ZenohMode::Router) {
        return Err(ZenohConfigError::Setting {
            key: "mode",
            message: format!("a router runs in router mode, not {mode:?}"),
        });
    }
    let mut args = args.clone();
    args.mode = Some(ZenohMode::Router);
    if args.listen.is_empty() && args.zenoh_config.is_none() {
        args.listen.push(DEFAULT_ROUTER_LISTEN.to_owned());
    }
    let mut config = args.to_config()?;
    if let Some(acl) = acl {
        config
            .insert_json5("access_control", &acl.to_zenoh().to_string())
            .map_err(|e| ZenohConfigError::Setting {
                key: "access_control",
                message: e.to_string(),
            })?;
    }
    Ok(config)
}
