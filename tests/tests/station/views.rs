//! Views that scale: `GET /robots` filtered and paged, `GET /fleet/summary`, and
//! `/ws?robots=` selecting robots.

use futures_util::StreamExt;
use reqwest::StatusCode;
use serde_json::Value;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use vibrobot_tests::station::{get, post, wait_until, Rig, TOKEN, WAIT};

fn ids(robots: &Value) -> Vec<&str> {
    robots
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn robots_are_filtered_paged_and_summed_up() {
    let mut rig = Rig::start("t-gs-views", 3).await;
    // r2 drives, r3 goes away, r1 idles.
    let (status, _) = post(
        &rig.http,
        &rig.url("/robots/r2/command"),
        r#"{"direction":"forward","speed":0.5}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK);
    rig.agents.pop().unwrap().stop().await;
    wait_until("r3 offline", WAIT, || {
        rig.station.handle.fleet.online("r3") == Some(false)
    })
    .await;
    wait_until("r2 drives", WAIT, || {
        rig.station
            .handle
            .fleet
            .get("r2")
            .and_then(|r| r.state)
            .is_some_and(|s| s.mode != proto::Mode::Idle)
    })
    .await;
    let list = |query: &str| {
        let url = rig.url(&format!("/robots{query}"));
        let http = rig.http.clone();
        async move {
            let response = http.get(url).bearer_auth(TOKEN).send().await.unwrap();
            let status = response.status();
            let link = response
                .headers()
                .get("link")
                .map(|v| v.to_str().unwrap().to_owned());
            (status, link, response.json::<Value>().await.unwrap())
        }
    };
    let (_, link, all) = list("").await;
    assert_eq!(ids(&all), ["r1", "r2", "r3"]);
    assert!(link.is_none());
    assert_eq!(ids(&list("?online=true").await.2), ["r1", "r2"]);
    assert_eq!(ids(&list("?online=false").await.2), ["r3"]);
    assert_eq!(ids(&list("?online=true&mode=idle").await.2), ["r1"]);
    assert_eq!(ids(&list("?after=r1").await.2), ["r2", "r3"]);
    // A replayed robot's id is `replay.` and a robot's: it may be 7 bytes longer.
    let longest_replayed = proto::keys::replayed_robot_id(&"x".repeat(proto::keys::MAX_ID_LEN));
    let (status, _, after_it) = list(&format!("?after={longest_replayed}")).await;
    assert_eq!(status, StatusCode::OK, "{after_it}");
    assert_eq!(ids(&after_it), Vec::<&str>::new());
    // Pages of two: a Link to the next page until the last.
    let (status, link, first) = list("?limit=2").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(ids(&first), ["r1", "r2"]);
    let link = link.expect("a next page");
    assert_eq!(link, r#"</api/v1/robots?limit=2&after=r2>; rel="next""#);
    let next = link
        .trim_start_matches("</api/v1/robots")
        .split('>')
        .next()
        .unwrap()
        .to_owned();
    let (_, link, second) = list(&next).await;
    assert_eq!(ids(&second), ["r3"]);
    assert!(link.is_none(), "the last page links nowhere");
    // Filters survive into the next page's link.
    let (_, link, _) = list("?online=true&limit=1").await;
    assert!(link.unwrap().contains("online=true"));
    for (query, expected, field) in [
        ("?limit=0", StatusCode::UNPROCESSABLE_ENTITY, "limit"),
        ("?limit=lots", StatusCode::UNPROCESSABLE_ENTITY, "limit"),
        ("?mode=flying", StatusCode::UNPROCESSABLE_ENTITY, "mode"),
        ("?online=yes", StatusCode::UNPROCESSABLE_ENTITY, "online"),
        ("?after=a/b", StatusCode::UNPROCESSABLE_ENTITY, "after"),
        ("?colour=red", StatusCode::BAD_REQUEST, "colour"),
        // Given twice, as `/ws` refuses it: the last one won, and the first was lost.
        (
            "?online=true&online=false",
            StatusCode::BAD_REQUEST,
            "online",
        ),
        ("?limit=1&limit=2", StatusCode::BAD_REQUEST, "limit"),
    ] {
        let (status, _, body) = list(query).await;
        assert_eq!(status, expected, "{query}: {body}");
        assert!(
            body["error"]["message"].as_str().unwrap().contains(field),
            "{query}: {body}"
        );
        // A mistake in the query is not one in a body (a GET has none; until
        // 2026-12-25 these said `malformed_body`).
        if expected == StatusCode::BAD_REQUEST {
            assert_eq!(body["error"]["code"], "malformed_query", "{query}: {body}");
        }
    }
    // `after` may name a replayed robot, and its refusal says so.
    let (status, _, body) = list("?after=replay.a/b").await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("replay."),
        "{body}"
    );

    let (status, summary) = get(&rig.http, &rig.url("/fleet/summary")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        (
            summary["robots"].as_u64(),
            summary["online"].as_u64(),
            summary["offline"].as_u64()
        ),
        (Some(3), Some(2), Some(1))
    );
    let by_mode = summary["by_mode"].as_object().unwrap();
    assert_eq!(by_mode.len(), 6, "{summary}");
    assert_eq!(by_mode["idle"], 1, "{summary}");
    let driving: u64 = ["identifying", "tracking", "limiting"]
        .iter()
        .map(|m| by_mode[*m].as_u64().unwrap())
        .sum();
    assert_eq!(driving, 1, "{summary}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_websocket_client_may_follow_only_the_robots_it_names() {
    let rig = Rig::start("t-gs-ws-select", 3).await;
    let open = |query: &str| {
        let url = format!("{}{query}", rig.url("/ws").replace("http://", "ws://"));
        async move {
            let mut request = url.into_client_request().unwrap();
            request
                .headers_mut()
                .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
            tokio_tungstenite::connect_async(request).await
        }
    };
    let (mut socket, _) = open("?robots=r1,r3").await.unwrap();
    let mut seen = std::collections::BTreeSet::new();
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        if let Ok(Some(Ok(Message::Text(text)))) =
            tokio::time::timeout(Duration::from_millis(500), socket.next()).await
        {
            let frame: Value = serde_json::from_str(&text).unwrap();
            seen.insert(frame["robot_id"].as_str().unwrap().to_owned());
        }
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), ["r1", "r3"]);
    // The longest replayed robot's id may be followed (and then nothing is seen).
    let longest_replayed = proto::keys::replayed_robot_id(&"x".repeat(proto::keys::MAX_ID_LEN));
    open(&format!("?robots={longest_replayed}")).await.unwrap();
    let too_long = format!("?robots={longest_replayed}x");
    for bad in ["?robots=", "?robots=a/b", "?robots=r1,*", too_long.as_str()] {
        match open(bad).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
                assert_eq!(response.status(), 422, "{bad}")
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
    // A misspelt or repeated parameter is refused, not ignored (it gave the whole fleet).
    for bad in ["?robot=r1", "?robots=r1&robots=r2", "?hz=5&hz=10"] {
        match open(bad).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(response)) => {
                assert_eq!(response.status(), 400, "{bad}");
                let body: Value =
                    serde_json::from_slice(response.body().as_deref().unwrap()).unwrap();
                assert_eq!(body["error"]["code"], "malformed_query", "{bad}: {body}");
            }
            other => panic!("{bad}: {other:?}"),
        }
    }
}

/// A route that takes no query parameter refuses one rather than drop it: until
/// 2026-12-25 `GET /robots/r1/events?limit=2` gave every event and `GET
/// /missions?robot=r1` every mission, as if filtered. A stop is never refused for its
/// query: it is carried out, the query unread.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_route_that_takes_no_query_refuses_one_and_a_stop_never_does() {
    let rig = Rig::start("t-views-noquery", 1).await;
    for (method, path) in [
        ("GET", "/robots/r1/events?limit=2"),
        ("GET", "/robots/r1?fields=mode"),
        ("GET", "/missions?robot=r1"),
        ("GET", "/fleet/summary?online=true"),
        ("GET", "/health?verbose"),
        ("POST", "/robots/r1/zero?to=1.5"),
    ] {
        let url = rig.url(path);
        let (status, body) = if method == "GET" {
            get(&rig.http, &url).await
        } else {
            post(&rig.http, &url, "").await
        };
        assert_eq!(status, StatusCode::BAD_REQUEST, "{path}: {body}");
        assert_eq!(body["error"]["code"], "malformed_query", "{path}: {body}");
        let message = body["error"]["message"].as_str().unwrap();
        let route = path.split('?').next().unwrap().replace("r1", "{id}");
        assert!(
            message.contains(&format!(
                "{method} /api/v1{route} takes no query parameters"
            )),
            "{path}: {message}"
        );
    }
    // A drive with a query is not carried out; a stop with one is.
    let sim = rig.agents[0].sim.clone();
    let (status, body) = post(
        &rig.http,
        &rig.url("/robots/r1/command?dry_run=true"),
        r#"{"direction":"forward","speed":0.6}"#,
    )
    .await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(
        sim.lock().rotor_setpoint_hz(),
        0.0,
        "the refused drive drove"
    );
    let (status, body) = post(
        &rig.http,
        &rig.url("/robots/r1/command"),
        r#"{"direction":"forward","speed":0.6}"#,
    )
    .await;
    assert_eq!(status, StatusCode::OK, "{body}");
    wait_until("r1 driving", WAIT, || sim.lock().rotor_setpoint_hz() > 0.0).await;
    for path in ["/robots/r1/stop?now=1", "/fleet/stop?all"] {
        let (status, body) = post(&rig.http, &rig.url(path), "").await;
        assert_eq!(status, StatusCode::OK, "{path}: {body}");
    }
    let (status, body) = post(
        &rig.http,
        &rig.url("/robots/r1/command?why=enough"),
        r#"{"direction":"forward","speed":0}"#,
    )
    .await;
    assert_eq!(
        status,
        StatusCode::OK,
        "a stop as a drive at speed 0: {body}"
    );
    wait_until("r1 stopped", WAIT, || sim.lock().rotor_setpoint_hz() == 0.0).await;
}

/// A route that takes no body refuses one rather than drop it: until 2026-12-25 `POST
/// /missions/current/stop {"keep":true}` stopped the mission, and `POST /robots/r1/zero
/// {"position_m":1.5}` made here position 0. An empty body, or `{}`, is no body.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_route_that_takes_no_body_refuses_one() {
    let scratch = vibrobot_tests::station::scratch_dir("gs-nobody");
    let dir = scratch.path().join("missions");
    let rig = Rig::start_with("t-views-nobody", 1, move |o| o.archive_dir = Some(dir)).await;
    let missions = || async {
        let (status, body) = get(&rig.http, &rig.url("/missions")).await;
        assert_eq!(status, StatusCode::OK, "{body}");
        body.as_array().unwrap().len()
    };
    let before = missions().await;
    for (path, body) in [
        ("/missions/current/stop", r#"{"keep":true}"#),
        ("/robots/r1/zero", r#"{"position_m":1.5}"#),
        ("/robots/r1/zero", "here"),
    ] {
        let (status, answer) = post(&rig.http, &rig.url(path), body).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{path}: {answer}");
        assert_eq!(
            answer["error"]["code"], "malformed_body",
            "{path}: {answer}"
        );
        let message = answer["error"]["message"].as_str().unwrap();
        let route = path.replace("r1", "{id}");
        assert!(
            message.contains(&format!("POST /api/v1{route} takes no body")),
            "{path}: {message}"
        );
    }
    assert_eq!(
        missions().await,
        before,
        "a refused call changed the missions"
    );
    for body in ["", "{}", " { } \n"] {
        let (status, answer) = post(&rig.http, &rig.url("/missions"), body).await;
        assert_eq!(status, StatusCode::CREATED, "{body:?}: {answer}");
        let (status, answer) = post(&rig.http, &rig.url("/robots/r1/zero"), body).await;
        assert_eq!(status, StatusCode::OK, "{body:?}: {answer}");
    }
    assert_eq!(missions().await, before + 3);
}

/// A name that is no mission is quoted in part in its 404, as ids are: until 2026-12-25
/// a 300-character name came back whole, in the route's error and in a replay's.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_unknown_mission_is_quoted_in_part() {
    let scratch = vibrobot_tests::station::scratch_dir("gs-longname");
    let dir = scratch.path().join("missions");
    let rig = Rig::start_with("t-views-longname", 1, move |o| o.archive_dir = Some(dir)).await;
    let long = "a".repeat(300);
    let (status, from_route) = get(&rig.http, &rig.url(&format!("/missions/{long}"))).await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{from_route}");
    let (status, from_replay) = post(
        &rig.http,
        &rig.url("/replays"),
        &serde_json::json!({ "mission": long }).to_string(),
    )
    .await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{from_replay}");
    for answer in [from_route, from_replay] {
        assert_eq!(answer["error"]["code"], "unknown_mission", "{answer}");
        let message = answer["error"]["message"].as_str().unwrap();
        assert!(message.len() < 100 && message.ends_with('…'), "{message}");
    }
}
