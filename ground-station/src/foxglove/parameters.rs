//! Foxglove's `parameters` capability, read-only: what each robot said about itself
//! (`NS/robots/{id}/info`) as the parameters of a node `/robots/{id}`, named as
//! foxglove_bridge names a ROS 2 node's (`/robots/r1.telemetry_hz`,
//! `/robots/r1.robot.oscillating_mass_kg`), so that Foxglove's Parameters panel lists
//! them. They are the robot's own, set by its flags and robot.toml: a `setParameters` is
//! refused and answered with the values as they are.

use crate::fleet::Fleet;
use proto::RobotInfo;
use serde::Serialize;
use serde_json::{json, Value};

/// One parameter as `parameterValues` carries it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Parameter {
    pub name: String,
    pub value: Value,
    /// `float64` for a number that is a real (so that 50.0 does not read as an integer).
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    pub kind: Option<&'static str>,
}

/// Every parameter of robot `id` that said `info`, in a fixed order.
pub fn of_robot(id: &str, info: &RobotInfo) -> Vec<Parameter> {
    let node = format!("/robots/{id}");
    let text = |name: &str, value: &str| Parameter {
        name: format!("{node}.{name}"),
        value: json!(value),
        kind: None,
    };
    let real = |name: &str, value: f64| Parameter {
        name: format!("{node}.{name}"),
        value: json!(value),
        kind: Some("float64"),
    };
    let r = &info.robot;
    let mut parameters = vec![
        text("agent_version", &info.agent_version),
        Parameter {
            name: format!("{node}.protocol_version"),
            value: json!(info.protocol_version),
            kind: None,
        },
        text("backend", info.backend.name()),
        real("control_period_s", info.control_period_s),
        real("telemetry_hz", info.telemetry_hz),
        real("failsafe_timeout_s", info.failsafe_timeout_s),
        real("backslip_limit", info.backslip_limit),
        real("robot.eccentric_mass_kg", r.eccentric_mass_kg),
        real("robot.eccentricity_m", r.eccentricity_m),
        real("robot.oscillating_mass_kg", r.oscillating_mass_kg),
        real("robot.chassis_mass_kg", r.chassis_mass_kg),
        real("robot.spring_stiffness_n_m", r.spring_stiffness_n_m),
        real("robot.damping_ratio", r.damping_ratio),
        real("robot.motor_max_speed_hz", r.motor_max_speed_hz),
        real("robot.motor_max_power_w", r.motor_max_power_w),
    ];
    if let Some(limits) = info.travel_limits {
        parameters.push(real("travel_limits.min_m", limits.min_m));
        parameters.push(real("travel_limits.max_m", limits.max_m));
    }
    if let Some(surface) = info.simulated_surface {
        parameters.push(real("simulated_surface.mu_static", surface.mu_static));
        parameters.push(real("simulated_surface.mu_kinetic", surface.mu_kinetic));
        parameters.push(real("simulated_surface.mu_rolling", surface.mu_rolling));
    }
    parameters
}

/// The parameters `names` asks for (every one when it is empty); a name no robot has is
/// left out, as the spec has it.
pub fn values(fleet: &Fleet, names: &[String]) -> Vec<Parameter> {
    let every = fleet
        .infos()
        .into_iter()
        .flat_map(|(id, info)| of_robot(&id, &info));
    if names.is_empty() {
        return every.collect();
    }
    let wanted: std::collections::HashSet<&str> = names.iter().map(String::as_str).collect();
    every.filter(|p| wanted.contains(p.name.as_str())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> RobotInfo {
        RobotInfo {
            backend: proto::BackendKind::Sim,
            travel_limits: Some(proto::TravelLimits {
                min_m: -0.5,
                max_m: 2.0,
            }),
            ..crate::robot_info::example()
        }
    }

    #[test]
    fn a_robot_s_info_reads_as_a_node_s_parameters() {
        let parameters = of_robot("r1", &info());
        let text = serde_json::to_string(&parameters[..5]).unwrap();
        assert_eq!(
            text,
            r#"[{"name":"/robots/r1.agent_version","value":"0.1.0"},{"name":"/robots/r1.protocol_version","value":1},{"name":"/robots/r1.backend","value":"sim"},{"name":"/robots/r1.control_period_s","value":0.01,"type":"float64"},{"name":"/robots/r1.telemetry_hz","value":50.0,"type":"float64"}]"#
        );
        let names: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
        assert!(
            names.contains(&"/robots/r1.travel_limits.min_m"),
            "{names:?}"
        );
        assert!(
            !names.iter().any(|n| n.contains("simulated_surface")),
            "{names:?}"
        );
    }

    #[test]
    fn asked_names_are_answered_and_unknown_ones_left_out() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        fleet.set_info("r1", &info());
        fleet.set_online("r2", true);
        assert_eq!(values(&fleet, &[]).len(), of_robot("r1", &info()).len());
        let asked = [
            "/robots/r1.telemetry_hz",
            "/robots/r2.telemetry_hz",
            "/nothing",
        ]
        .map(String::from);
        let answered = values(&fleet, &asked);
        assert_eq!(answered.len(), 1, "{answered:?}");
        assert_eq!(answered[0].value, json!(50.0));
    }
}
