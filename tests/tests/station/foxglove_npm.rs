//! Foxglove live with Foxglove's own client library: `@foxglove/ws-protocol` from npm,
//! the one the Foxglove app is built on, run on Node.js (`tests/tools/foxglove_client.cjs`).
//! Our protocol client in the testkit reads the spec as we do; this one reads it as
//! Foxglove does, and Ajv checks every state against the schema its channel advertised.
//! It watches, drives with Twists, stops, and calls the `/fleet/stop` service.

use serde_json::Value;
use std::process::Command;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use vibrobot_tests::process::output_within;
use vibrobot_tests::station::{Rig, TOKEN};

/// What the script found, one JSON object a line, and whether it succeeded.
fn run_client(rig: &Rig, robot: &str) -> (bool, Vec<Value>, String) {
    let modules = vibrobot_tests::node::foxglove_modules();
    let url = format!("{}/foxglove", rig.station.base.replacen("http", "ws", 1));
    let output = output_within(
        Command::new("node")
            .arg(vibrobot_tests::tool("foxglove_client.cjs"))
            .args([url.as_str(), TOKEN, robot])
            .env("NODE_PATH", modules),
        Duration::from_secs(60),
    );
    let lines = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}")))
        .collect();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    (output.status.success(), lines, stderr)
}

fn found<'a>(lines: &'a [Value], key: &str) -> Vec<&'a Value> {
    lines.iter().filter_map(|line| line.get(key)).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn foxglove_s_own_client_library_watches_drives_and_stops_a_robot() {
    let rig = Rig::start("t-fg-npm", 1).await;
    let before = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    let (ok, lines, stderr) = tokio::task::block_in_place(|| run_client(&rig, "r1"));
    assert!(ok, "the Foxglove client failed: {lines:?}\n{stderr}");

    let info = found(&lines, "serverInfo");
    assert_eq!(info.len(), 1, "{lines:?}");
    assert_eq!(info[0]["supportedEncodings"], serde_json::json!(["json"]));
    let channels = found(&lines, "channel");
    let state_channel = channels
        .iter()
        .find(|c| c["topic"] == "/robots/r1/state")
        .unwrap_or_else(|| panic!("no state channel in {channels:?}"));
    assert_eq!(state_channel["schemaName"], "vibrobot.State");
    assert!(channels.iter().any(|c| c["topic"] == "/robots/r1/events"));

    // Message Data as the library decodes it: the station's receipt stamp in ns since
    // the Unix epoch, the payload a state of r1 in order.
    let after = SystemTime::now().duration_since(UNIX_EPOCH).unwrap();
    let states = lines
        .iter()
        .filter(|line| line.get("state").is_some())
        .collect::<Vec<_>>();
    assert_eq!(states.len(), 3, "{lines:?}");
    let mut last_seq = None;
    for line in &states {
        let stamp: u128 = line["timestamp_ns"].as_str().unwrap().parse().unwrap();
        assert!(
            (before.as_nanos()..=after.as_nanos()).contains(&stamp),
            "stamp {stamp} outside the run ({before:?}..{after:?})"
        );
        let seq = line["state"]["seq"].as_u64().unwrap();
        assert!(last_seq < Some(seq), "seq {seq} after {last_seq:?}");
        last_seq = Some(seq);
    }

    // Events come on their own channel, as foxglove.Log (checked against its schema).
    let events = found(&lines, "event");
    assert!(
        events.iter().any(|e| e["message"]
            .as_str()
            .unwrap_or("")
            .contains("idle -> identifying")),
        "no mode change among {events:?}"
    );

    // The Twists it published drove the robot, and the zero one stopped it.
    let sent = found(&lines, "sent");
    assert_eq!(sent.len(), 2, "{lines:?}");
    let done = found(&lines, "done");
    assert_eq!(done.len(), 1, "{lines:?}");
    // The fleet's stop as a service (std_srvs Trigger), called as the Service Call
    // panel calls it: every online robot stopped, and said so.
    let services = found(&lines, "service");
    assert_eq!(services.len(), 1, "{lines:?}");
    assert_eq!(services[0]["name"], "/fleet/stop");
    assert_eq!(services[0]["type"], "std_srvs/srv/Trigger");
    let response = found(&lines, "serviceResponse");
    assert_eq!(response.len(), 1, "{lines:?}");
    assert_eq!(response[0]["success"], true, "{}", response[0]);
    assert_eq!(response[0]["stopped"], serde_json::json!(["r1"]));
    assert_eq!(response[0]["message"], "stopped 1 of 1 online robots");
    let state = rig.station.handle.fleet.get("r1").unwrap().state.unwrap();
    assert!(state.odometry_m > 0.005, "odometry {}", state.odometry_m);
    assert_eq!(state.direction, proto::Direction::None);
    // What r1 said about itself, as the Parameters panel lists a node's parameters.
    let answers = found(&lines, "parameterValues");
    assert_eq!(answers.len(), 1, "{lines:?}");
    assert_eq!(answers[0]["id"], "every");
    let parameters = answers[0]["parameters"].as_array().unwrap();
    let parameter = |name: &str| {
        parameters
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("no {name} in {parameters:?}"))
    };
    let mass = parameter("/robots/r1.robot.oscillating_mass_kg");
    let table1_a = sim_backend::SimConfig::default();
    assert_eq!(mass["value"], table1_a.robot.oscillating_mass_kg);
    assert_eq!(mass["type"], "float64");
    assert_eq!(parameter("/robots/r1.backend")["value"], "sim");
    assert_eq!(
        parameter("/robots/r1.agent_version")["value"],
        env!("CARGO_PKG_VERSION")
    );
}
