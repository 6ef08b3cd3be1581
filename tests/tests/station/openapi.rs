//! `GET /api/v1/openapi.json`: valid OpenAPI 3.1 by the standard validator, naming every
//! route the contract (interfaces §4) lists and only those, each one served, and every
//! real answer a documented response matching its documented schema.

use reqwest::{Method, StatusCode};
use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use vibrobot_tests::station::{Rig, TOKEN, WAIT};

const VIEWER: &str = "viewer-token-0123456789abcdef";

async fn document(rig: &Rig) -> Value {
    // No token: tools fetch the document before they have one.
    let response = rig.http.get(rig.url("/openapi.json")).send().await.unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    response.json().await.unwrap()
}

/// Runs the checker on `spec` (and `exchanges`), failing with what it printed.
fn check(dir: &Path, spec: &Value, exchanges: Option<&Value>) -> String {
    let spec_path = dir.join("openapi.json");
    std::fs::write(&spec_path, serde_json::to_vec_pretty(spec).unwrap()).unwrap();
    let python = vibrobot_tests::python::openapi_python();
    let mut command = Command::new(python);
    command
        .arg(vibrobot_tests::tool("check_openapi.py"))
        .arg(&spec_path);
    if let Some(exchanges) = exchanges {
        let path = dir.join("exchanges.json");
        std::fs::write(&path, serde_json::to_vec_pretty(exchanges).unwrap()).unwrap();
        command.arg(path);
    }
    let output = command.output().unwrap();
    let printed = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(output.status.success(), "the checker failed:\n{printed}");
    printed
}

/// Every `(METHOD, path)` the document has, paths as written (`/api/v1/robots/{id}`).
fn operations(spec: &Value) -> BTreeSet<(String, String)> {
    spec["paths"]
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(path, item)| {
            item.as_object()
                .unwrap()
                .keys()
                .map(move |method| (method.to_uppercase(), path.clone()))
        })
        .collect()
}

/// The routes interfaces §4 lists: `` `GET /robots/{id}` `` and the like in its tables,
/// alternatives such as `pause|resume` taken as the one path parameter they are.
fn contract_routes() -> BTreeSet<(String, String)> {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/interfaces.md"
    ))
    .unwrap();
    let section = doc
        .split("## 4. REST and WebSocket API")
        .nth(1)
        .unwrap()
        .split("\n## 5.")
        .next()
        .unwrap();
    let mut routes = BTreeSet::new();
    for line in section.lines().filter(|l| l.starts_with("| `")) {
        let first_cell = line.split(" | ").next().unwrap();
        for code in first_cell.split('`').skip(1).step_by(2) {
            let mut words = code.split_whitespace();
            let (Some(method), Some(path)) = (words.next(), words.next()) else {
                continue;
            };
            if !["GET", "POST"].contains(&method) {
                continue;
            }
            let path = path.replace("pause|resume|stop|seek", "{action}");
            let path = if path == "/metrics" {
                path
            } else {
                format!("/api/v1{path}")
            };
            routes.insert((method.to_owned(), path));
        }
    }
    routes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_document_is_valid_openapi_3_1_and_names_exactly_the_served_routes() {
    let scratch = vibrobot_tests::station::scratch_dir("gs-openapi");
    let rig = Rig::start("t-gs-openapi", 1).await;
    let spec = document(&rig).await;
    assert!(
        spec["openapi"].as_str().unwrap().starts_with("3.1"),
        "{}",
        spec["openapi"]
    );
    assert_eq!(
        spec["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
    let printed = check(scratch.path(), &spec, None);
    assert!(printed.contains("valid OpenAPI 3.1"), "{printed}");

    // The checker itself refuses a broken document (it can fail).
    let mut broken = spec.clone();
    broken["paths"]["/api/v1/robots"]["get"]["responses"] = json!("none");
    let spec_path = scratch.path().join("broken.json");
    std::fs::write(&spec_path, broken.to_string()).unwrap();
    let status = Command::new(vibrobot_tests::python::openapi_python())
        .arg(vibrobot_tests::tool("check_openapi.py"))
        .arg(&spec_path)
        .output()
        .unwrap()
        .status;
    assert!(!status.success(), "the validator took a broken document");

    let documented = operations(&spec);
    let contract = contract_routes();
    assert!(contract.len() >= 20, "{contract:?}");
    let undocumented: Vec<_> = contract.difference(&documented).collect();
    let unlisted: Vec<_> = documented.difference(&contract).collect();
    assert!(
        undocumented.is_empty(),
        "in the contract, not in OpenAPI: {undocumented:?}"
    );
    assert!(
        unlisted.is_empty(),
        "in OpenAPI, not in the contract: {unlisted:?}"
    );

    // Each documented operation is served: the router's fallback ("no such route", or
    // 405) never answers it.
    let base = rig.url("").replace("/api/v1", "");
    for (method, path) in &documented {
        let concrete = path
            .replace("{id}", "r1")
            .replace("{name}", "none.mcap")
            .replace("{action}", "pause");
        let concrete = if path.starts_with("/api/v1/replays/") {
            concrete.replacen("r1", "1", 1)
        } else {
            concrete
        };
        let response = rig
            .http
            .request(
                Method::from_bytes(method.as_bytes()).unwrap(),
                format!("{base}{concrete}"),
            )
            .bearer_auth(TOKEN)
            .send()
            .await
            .unwrap();
        let status = response.status();
        let body: Value = response.json().await.unwrap_or(Value::Null);
        assert_ne!(
            status,
            StatusCode::METHOD_NOT_ALLOWED,
            "{method} {concrete}"
        );
        assert_ne!(
            body["error"]["message"], "no such route",
            "{method} {concrete}: not served"
        );
    }
    // And the fallback does answer what is not documented.
    let response = rig
        .http
        .get(rig.url("/robots/r1/nothing"))
        .bearer_auth(TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::NOT_FOUND);
}

/// Requests and what the station answered, for the checker.
struct Recorder<'r> {
    rig: &'r Rig,
    exchanges: Vec<Value>,
    /// Headers of no meaning sent with each call besides its own (0: none).
    crowd: usize,
}

impl Recorder<'_> {
    /// `method` on `template` with `{…}` filled from `concrete`; records the answer and
    /// returns its status and JSON body.
    async fn call(
        &mut self,
        method: Method,
        template: &str,
        concrete: &str,
        token: Option<&str>,
        body: Option<&str>,
    ) -> (StatusCode, Value) {
        let base = self.rig.url("").replace("/api/v1", "");
        let mut request = self
            .rig
            .http
            .request(method.clone(), format!("{base}{concrete}"));
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        for i in 0..self.crowd {
            request = request.header(format!("x-crowd-{i}"), "1");
        }
        let sent: Value = body
            .and_then(|b| serde_json::from_str(b).ok())
            .unwrap_or(Value::Null);
        if let Some(body) = body {
            request = request
                .header("content-type", "application/json")
                .body(body.to_owned());
        }
        let response = request.send().await.unwrap();
        let status = response.status();
        let json = response
            .headers()
            .get("content-type")
            .is_some_and(|v| v.to_str().unwrap().starts_with("application/json"));
        let body: Value = if json {
            response.json().await.unwrap()
        } else {
            drop(response.bytes().await.unwrap());
            Value::Null
        };
        self.exchanges.push(json!({
            "method": method.as_str().to_lowercase(),
            "path": template,
            "status": status.as_u16(),
            "request": sent,
            "body": body,
        }));
        (status, body)
    }

    /// A real WebSocket handshake; records its 101.
    async fn upgrade(&mut self, template: &str, concrete: &str, protocol: Option<&str>) {
        let url = self
            .rig
            .url("")
            .replace("/api/v1", "")
            .replace("http://", "ws://");
        let mut request = format!("{url}{concrete}").into_client_request().unwrap();
        let headers = request.headers_mut();
        headers.insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
        if let Some(protocol) = protocol {
            headers.insert("sec-websocket-protocol", protocol.parse().unwrap());
        }
        let (_socket, response) =
            tokio::time::timeout(WAIT, tokio_tungstenite::connect_async(request))
                .await
                .unwrap()
                .unwrap();
        self.exchanges.push(json!({
            "method": "get",
            "path": template,
            "status": response.status().as_u16(),
            "body": null,
        }));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn real_answers_are_documented_and_match_their_schemas() {
    use Method as M;
    let scratch = vibrobot_tests::station::scratch_dir("gs-openapi-answers");
    let dir = scratch.path().join("missions");
    let rig = Rig::start_with("t-gs-openapi-answers", 1, move |o| {
        o.archive_dir = Some(dir);
        o.viewer_token = Some(VIEWER.to_owned());
    })
    .await;
    let spec = document(&rig).await;
    let mut r = Recorder {
        rig: &rig,
        exchanges: Vec::new(),
        crowd: 0,
    };
    let t = Some(TOKEN);
    let drive = Some(r#"{"direction":"forward","speed":0.4}"#);
    // Refused by the layer in front of every route: the document says so on each.
    let far = format!("/api/v1/robots/{}", "a".repeat(9000));
    let (status, _) = r.call(M::GET, "/api/v1/robots/{id}", &far, t, None).await;
    assert_eq!(status, StatusCode::URI_TOO_LONG);
    r.crowd = 120;
    let (status, _) = r
        .call(M::POST, "/api/v1/missions", "/api/v1/missions", t, None)
        .await;
    assert_eq!(status, StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE);
    r.crowd = 0;
    r.call(M::GET, "/api/v1/health", "/api/v1/health", None, None)
        .await;
    r.call(M::GET, "/api/v1/ready", "/api/v1/ready", None, None)
        .await;
    r.call(
        M::GET,
        "/api/v1/openapi.json",
        "/api/v1/openapi.json",
        None,
        None,
    )
    .await;
    r.call(M::GET, "/api/v1/network", "/api/v1/network", t, None)
        .await;
    r.call(M::GET, "/api/v1/network", "/api/v1/network", None, None)
        .await;
    r.call(M::GET, "/metrics", "/metrics", t, None).await;
    r.call(M::GET, "/metrics", "/metrics", None, None).await;
    r.call(M::GET, "/api/v1/robots", "/api/v1/robots", t, None)
        .await;
    r.call(
        M::GET,
        "/api/v1/robots",
        "/api/v1/robots?limit=1&online=true",
        t,
        None,
    )
    .await;
    r.call(
        M::GET,
        "/api/v1/robots",
        "/api/v1/robots?mode=flying",
        t,
        None,
    )
    .await;
    r.call(
        M::GET,
        "/api/v1/robots",
        "/api/v1/robots?colour=red",
        t,
        None,
    )
    .await;
    r.call(
        M::GET,
        "/api/v1/fleet/summary",
        "/api/v1/fleet/summary",
        t,
        None,
    )
    .await;
    let robot = "/api/v1/robots/{id}";
    r.call(M::GET, robot, "/api/v1/robots/r1", t, None).await;
    r.call(M::GET, robot, "/api/v1/robots/nobody", t, None)
        .await;
    let command = "/api/v1/robots/{id}/command";
    let (status, _) = r
        .call(M::POST, command, "/api/v1/robots/r1/command", t, drive)
        .await;
    assert_eq!(status, StatusCode::OK);
    r.call(
        M::POST,
        command,
        "/api/v1/robots/r1/command",
        t,
        Some("{nope"),
    )
    .await;
    r.call(
        M::POST,
        command,
        "/api/v1/robots/r1/command",
        t,
        Some(r#"{"direction":"forward","speed":3}"#),
    )
    .await;
    // A misspelt goal: 400, and the schema says so (no other keys).
    let (status, _) = r
        .call(
            M::POST,
            command,
            "/api/v1/robots/r1/command",
            t,
            Some(r#"{"direction":"forward","speed":0.4,"untill":{"distance_m":1}}"#),
        )
        .await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    let (status, _) = r
        .call(
            M::POST,
            command,
            "/api/v1/robots/r1/command",
            t,
            Some(r#"{"direction":"forward","speed":0.4,"until":{"distance_m":1,"metres":2}}"#),
        )
        .await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    r.call(
        M::POST,
        command,
        "/api/v1/robots/r1/command",
        Some(VIEWER),
        drive,
    )
    .await;
    r.call(M::POST, command, "/api/v1/robots/nobody/command", t, drive)
        .await;
    r.call(
        M::POST,
        command,
        "/api/v1/robots/r1/command",
        t,
        Some(&" ".repeat(5000)),
    )
    .await;
    let events = "/api/v1/robots/{id}/events";
    r.call(M::GET, events, "/api/v1/robots/r1/events", t, None)
        .await;
    r.call(M::GET, events, "/api/v1/robots/nobody/events", t, None)
        .await;
    let info = "/api/v1/robots/{id}/info";
    r.call(M::GET, info, "/api/v1/robots/r1/info", t, None)
        .await;
    r.call(M::GET, info, "/api/v1/robots/nobody/info", t, None)
        .await;
    // A query on a route that takes none: 400, and the document says so.
    let (status, _) = r
        .call(M::GET, events, "/api/v1/robots/r1/events?limit=2", t, None)
        .await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    let stop = "/api/v1/robots/{id}/stop";
    r.call(M::POST, stop, "/api/v1/robots/r1/stop", t, None)
        .await;
    r.call(M::POST, stop, "/api/v1/robots/nobody/stop", t, None)
        .await;
    let fleet_stop = "/api/v1/fleet/stop";
    let (status, _) = r.call(M::POST, fleet_stop, fleet_stop, t, None).await;
    assert_eq!(status, StatusCode::OK);
    r.call(M::POST, fleet_stop, fleet_stop, Some(VIEWER), None)
        .await;
    // Feeds: real handshakes, and refusals.
    r.upgrade("/api/v1/ws", "/api/v1/ws?hz=10", None).await;
    r.upgrade("/api/v1/robots/{id}/ws", "/api/v1/robots/r1/ws", None)
        .await;
    r.upgrade(
        "/api/v1/foxglove",
        "/api/v1/foxglove",
        Some("foxglove.sdk.v1"),
    )
    .await;
    r.call(M::GET, "/api/v1/ws", "/api/v1/ws", t, None).await;
    r.call(M::GET, "/api/v1/foxglove", "/api/v1/foxglove", t, None)
        .await;
    r.call(
        M::GET,
        "/api/v1/robots/{id}/ws",
        "/api/v1/robots/nobody/ws",
        t,
        None,
    )
    .await;
    // Missions and replays.
    let (_, started) = r
        .call(M::POST, "/api/v1/missions", "/api/v1/missions", t, None)
        .await;
    let name = started["name"].as_str().unwrap().to_owned();
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    r.call(M::GET, "/api/v1/missions", "/api/v1/missions", t, None)
        .await;
    r.call(
        M::POST,
        "/api/v1/missions",
        "/api/v1/missions",
        Some(VIEWER),
        None,
    )
    .await;
    let markers = "/api/v1/missions/current/markers";
    r.call(M::POST, markers, markers, t, Some(r#"{"label":"here"}"#))
        .await;
    r.call(M::POST, markers, markers, t, Some(r#"{"label":""}"#))
        .await;
    r.call(M::POST, markers, markers, t, Some(r#"{"name":"here"}"#))
        .await;
    let current = "/api/v1/missions/current";
    r.call(M::GET, current, current, t, None).await;
    let stop_mission = "/api/v1/missions/current/stop";
    r.call(M::POST, stop_mission, stop_mission, t, None).await;
    r.call(M::POST, stop_mission, stop_mission, t, None).await;
    r.call(M::GET, current, current, t, None).await;
    r.call(M::POST, markers, markers, t, Some(r#"{"label":"late"}"#))
        .await;
    let mission = "/api/v1/missions/{name}";
    r.call(
        M::GET,
        mission,
        &format!("/api/v1/missions/{name}"),
        t,
        None,
    )
    .await;
    r.call(M::GET, mission, "/api/v1/missions/none.mcap", t, None)
        .await;
    let mcap = "/api/v1/missions/{name}/mcap";
    let (status, _) = r
        .call(
            M::GET,
            mcap,
            &format!("/api/v1/missions/{name}/mcap"),
            t,
            None,
        )
        .await;
    assert_eq!(status, StatusCode::OK);
    r.call(M::GET, mcap, "/api/v1/missions/none.mcap/mcap", t, None)
        .await;
    let replays = "/api/v1/replays";
    let start = json!({"mission": name, "rate": 2.0}).to_string();
    let (status, replay) = r.call(M::POST, replays, replays, t, Some(&start)).await;
    assert_eq!(status, StatusCode::CREATED, "{replay}");
    r.call(
        M::POST,
        replays,
        replays,
        t,
        Some(r#"{"mission":"none.mcap"}"#),
    )
    .await;
    r.call(
        M::POST,
        replays,
        replays,
        t,
        Some(r#"{"mission":"x.mcap","rate":0}"#),
    )
    .await;
    r.call(M::POST, replays, replays, t, Some(r#"{"film":"x"}"#))
        .await;
    r.call(M::GET, replays, replays, t, None).await;
    let act = "/api/v1/replays/{id}/{action}";
    let id = replay["id"].as_u64().unwrap();
    let one = "/api/v1/replays/{id}";
    r.call(M::GET, one, &format!("/api/v1/replays/{id}"), t, None)
        .await;
    r.call(M::GET, one, "/api/v1/replays/12345", t, None).await;
    r.call(
        M::POST,
        act,
        &format!("/api/v1/replays/{id}/seek"),
        t,
        Some(r#"{"offset_s":100000}"#),
    )
    .await;
    r.call(
        M::POST,
        act,
        &format!("/api/v1/replays/{id}/pause"),
        t,
        None,
    )
    .await;
    r.call(
        M::POST,
        act,
        &format!("/api/v1/replays/{id}/seek"),
        t,
        Some(r#"{"offset_s":0.1}"#),
    )
    .await;
    r.call(
        M::POST,
        act,
        &format!("/api/v1/replays/{id}/seek"),
        t,
        Some(r#"{"offset_s":-1}"#),
    )
    .await;
    r.call(
        M::POST,
        act,
        &format!("/api/v1/replays/{id}/seek"),
        t,
        Some("{}"),
    )
    .await;
    r.call(M::POST, act, &format!("/api/v1/replays/{id}/jump"), t, None)
        .await;
    r.call(M::POST, act, "/api/v1/replays/999/stop", t, None)
        .await;
    r.call(M::POST, act, &format!("/api/v1/replays/{id}/stop"), t, None)
        .await;

    let exchanges = Value::Array(r.exchanges);
    let printed = check(scratch.path(), &spec, Some(&exchanges));
    eprintln!("{printed}");
    let statuses: BTreeSet<u64> = exchanges
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["status"].as_u64().unwrap())
        .collect();
    // The sequence reached the answers it was meant to.
    for expected in [101, 200, 201, 400, 401, 403, 404, 413, 422] {
        assert!(
            statuses.contains(&expected),
            "no {expected} in {statuses:?}"
        );
    }
    // And the checker catches an answer that does not match (it can fail).
    let mut wrong = exchanges.clone();
    wrong.as_array_mut().unwrap().push(json!({
        "method": "get", "path": "/api/v1/robots/{id}", "status": 200,
        "body": {"id": 7, "online": "yes"},
    }));
    let spec_path = scratch.path().join("openapi.json");
    let wrong_path = scratch.path().join("wrong.json");
    std::fs::write(&wrong_path, wrong.to_string()).unwrap();
    let output = Command::new(vibrobot_tests::python::openapi_python())
        .arg(vibrobot_tests::tool("check_openapi.py"))
        .arg(&spec_path)
        .arg(&wrong_path)
        .output()
        .unwrap();
    assert!(!output.status.success(), "a wrong answer passed");
}
