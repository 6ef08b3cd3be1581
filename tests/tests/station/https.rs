//! HTTPS and browser-style WebSocket authentication: a certificate made for the test,
//! the token as a subprotocol or a query parameter, and the Origin check.

use fleet_link::loopback::{free_loopback_endpoint, loopback_session};
use futures_util::StreamExt;
use robot_agent::sim_agent::SimAgent;
use sim_backend::SimConfig;
use std::sync::Arc;
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use vibrobot_tests::pki::TestCa;
use vibrobot_tests::station::*;

struct SecureStation {
    station: TestStation,
    agent: SimAgent,
    ca: TestCa,
    port: u16,
    _files: tempfile::TempDir,
}

async fn start(test: &str) -> SecureStation {
    let files = scratch_dir(test);
    let ca = TestCa::new(files.path(), "site");
    let identity = ca.issue("station");
    let tls = ground_station::tls::server_config(&identity.cert_path, &identity.key_path).unwrap();
    let hub_endpoint = free_loopback_endpoint().unwrap();
    let hub = loopback_session(Some(&hub_endpoint), None).await.unwrap();
    let agent = SimAgent::spawn(&hub_endpoint, "https", "r1", SimConfig::default())
        .await
        .unwrap();
    let station = TestStation::start_on(hub, "https", "gs-tls", |options| {
        options.tls = Some(tls);
        options.allowed_origins = vec!["https://ops.example.com".into()];
    })
    .await;
    station.wait_online("r1").await;
    let port = station.handle.local_addr.port();
    SecureStation {
        station,
        agent,
        ca,
        port,
        _files: files,
    }
}

fn ring() -> Arc<rustls::crypto::CryptoProvider> {
    #[allow(deprecated)]
    Arc::new(rustls::crypto::ring::default_provider())
}

/// A WebSocket handshake over TLS with the given extra headers and path.
async fn open_wss(
    s: &SecureStation,
    path: &str,
    headers: &[(&'static str, String)],
) -> Result<
    (
        tokio_tungstenite::WebSocketStream<tokio_rustls::client::TlsStream<tokio::net::TcpStream>>,
        tokio_tungstenite::tungstenite::handshake::client::Response,
    ),
    tokio_tungstenite::tungstenite::Error,
> {
    let mut roots = rustls::RootCertStore::empty();
    let pem = std::fs::read(&s.ca.cert_path).unwrap();
    use rustls::pki_types::pem::PemObject;
    for cert in rustls::pki_types::CertificateDer::pem_slice_iter(&pem) {
        roots.add(cert.unwrap()).unwrap();
    }
    let config = rustls::ClientConfig::builder_with_provider(ring())
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    let tcp = tokio::net::TcpStream::connect(("127.0.0.1", s.port))
        .await
        .unwrap();
    let tls = tokio_rustls::TlsConnector::from(Arc::new(config))
        .connect("127.0.0.1".try_into().unwrap(), tcp)
        .await
        .unwrap();
    let mut request = format!("wss://127.0.0.1:{}{path}", s.port)
        .into_client_request()
        .unwrap();
    for (name, value) in headers {
        request
            .headers_mut()
            .insert(*name, HeaderValue::from_str(value).unwrap());
    }
    tokio::time::timeout(WAIT, tokio_tungstenite::client_async(request, tls))
        .await
        .expect("handshake hangs")
}

fn status_of(result: Result<impl Sized, tokio_tungstenite::tungstenite::Error>) -> u16 {
    match result {
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => response.status().as_u16(),
        Err(e) => panic!("not an HTTP refusal: {e}"),
        Ok(_) => 101,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_api_is_served_over_https_to_clients_that_trust_its_authority() {
    let s = start("https-rest").await;
    let ca = reqwest::Certificate::from_pem(&std::fs::read(&s.ca.cert_path).unwrap()).unwrap();
    let trusting = reqwest::Client::builder()
        .use_rustls_tls()
        .add_root_certificate(ca)
        .build()
        .unwrap();
    let base = format!("https://127.0.0.1:{}/api/v1", s.port);
    let (status, robots) = get(&trusting, &format!("{base}/robots")).await;
    assert_eq!(status, 200);
    assert_eq!(robots[0]["id"], "r1");
    let (status, ack) = post(
        &trusting,
        &format!("{base}/robots/r1/command"),
        r#"{"direction":"forward","speed":0.5}"#,
    )
    .await;
    assert_eq!(
        (status.as_u16(), ack["result"].as_str()),
        (200, Some("accepted"))
    );
    // Without the authority, or without TLS, nothing is served.
    let untrusting = reqwest::Client::builder().use_rustls_tls().build().unwrap();
    assert!(untrusting
        .get(format!("{base}/health"))
        .send()
        .await
        .is_err());
    let plain = reqwest::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
        .unwrap()
        .get(format!("http://127.0.0.1:{}/api/v1/health", s.port))
        .send()
        .await;
    assert!(
        plain.as_ref().map_or(true, |r| !r.status().is_success()),
        "plain HTTP answered on the HTTPS port: {plain:?}"
    );
    s.station.kill().await;
    s.agent.stop().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn browsers_authenticate_websockets_by_subprotocol_or_query_from_allowed_origins() {
    let s = start("https-ws").await;
    let own_origin = format!("https://127.0.0.1:{}", s.port);
    // The token as a subprotocol, from the station's own origin: the answer names vibrobot.v1.
    let (mut socket, response) = open_wss(
        &s,
        "/api/v1/ws",
        &[
            (
                "sec-websocket-protocol",
                format!("vibrobot.v1, vibrobot.bearer.{TOKEN}"),
            ),
            ("origin", own_origin.clone()),
        ],
    )
    .await
    .unwrap();
    assert_eq!(response.headers()["sec-websocket-protocol"], "vibrobot.v1");
    let frame = next_json_frame(&mut socket).await;
    assert_eq!(frame["robot_id"], "r1");
    // Only the token protocol offered: it is echoed, as browsers require an answer.
    let (_, response) = open_wss(
        &s,
        "/api/v1/robots/r1/ws",
        &[("sec-websocket-protocol", format!("vibrobot.bearer.{TOKEN}"))],
    )
    .await
    .unwrap();
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        format!("vibrobot.bearer.{TOKEN}").as_str()
    );
    // The token as a query parameter, from an origin on the allow list.
    let (mut socket, _) = open_wss(
        &s,
        &format!("/api/v1/robots/r1/ws?access_token={TOKEN}"),
        &[("origin", "https://ops.example.com".into())],
    )
    .await
    .unwrap();
    assert!(tokio::time::timeout(WAIT, socket.next())
        .await
        .unwrap()
        .is_some());

    // Refusals: another site's page, a wrong token, no token.
    assert_eq!(
        status_of(
            open_wss(
                &s,
                &format!("/api/v1/ws?access_token={TOKEN}"),
                &[("origin", "https://evil.example".into())],
            )
            .await
        ),
        403
    );
    assert_eq!(
        status_of(
            open_wss(
                &s,
                "/api/v1/ws",
                &[(
                    "sec-websocket-protocol",
                    "vibrobot.v1, vibrobot.bearer.wrong-token-0000".into()
                )],
            )
            .await
        ),
        401
    );
    assert_eq!(
        status_of(open_wss(&s, "/api/v1/ws", &[("origin", own_origin)]).await),
        401
    );
    // A query token is for WebSockets only, never for REST, where it would end up in logs.
    let ca = reqwest::Certificate::from_pem(&std::fs::read(&s.ca.cert_path).unwrap()).unwrap();
    let http = reqwest::Client::builder()
        .use_rustls_tls()
        .add_root_certificate(ca)
        .build()
        .unwrap();
    let response = http
        .get(format!(
            "https://127.0.0.1:{}/api/v1/robots?access_token={TOKEN}",
            s.port
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 401);
    s.station.kill().await;
    s.agent.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_teleop_link_reaches_an_https_station_through_its_ca_and_drives() {
    use ground_station::teleop::link::{self, Incoming, Outgoing, Target};
    let s = start("gs-teleop-tls").await;
    let pem = std::fs::read(&s.ca.cert_path).unwrap();
    let target = |tls| Target {
        url: format!("https://localhost:{}", s.port),
        token: TOKEN.to_owned(),
        tls,
        hz: 20,
    };
    let (to_console, mut from_link) = tokio::sync::mpsc::channel(256);
    let (to_link, from_console) = tokio::sync::mpsc::channel(16);
    let task = tokio::spawn(link::run(
        target(Some(ground_station::tls::tls_trusting(&pem).unwrap())),
        to_console,
        from_console,
    ));
    async fn next(from_link: &mut tokio::sync::mpsc::Receiver<Incoming>) -> Incoming {
        tokio::time::timeout(WAIT, from_link.recv())
            .await
            .expect("the link said nothing")
            .expect("the link ended")
    }
    assert!(matches!(
        next(&mut from_link).await,
        Incoming::Up { may_drive: true }
    ));
    loop {
        if let Incoming::State(robot, _) = next(&mut from_link).await {
            assert_eq!(robot, "r1");
            break;
        }
    }
    to_link
        .send(Outgoing::Twist {
            robot: "r1".into(),
            x: 0.6,
        })
        .await
        .unwrap();
    let setpoint = || {
        let state = s.station.handle.fleet.get("r1").and_then(|r| r.state);
        state.map_or(f64::NAN, |st| st.speed_setpoint)
    };
    wait_until("r1 drives", WAIT, || setpoint() == 0.6).await;
    // The console goes away: the station's cmd_vel deadman stops the robot.
    drop(to_link);
    tokio::time::timeout(WAIT, task).await.unwrap().unwrap();
    wait_until("r1 stops", WAIT, || setpoint() == 0.0).await;

    // A CA that did not sign the station's certificate: refused, said, retried.
    let other = vibrobot_tests::pki::TestCa::new(s._files.path(), "elsewhere");
    let untrusted =
        ground_station::tls::tls_trusting(&std::fs::read(&other.cert_path).unwrap()).unwrap();
    let (to_console, mut from_link) = tokio::sync::mpsc::channel(16);
    let (_to_link, from_console) = tokio::sync::mpsc::channel(16);
    let task = tokio::spawn(link::run(target(Some(untrusted)), to_console, from_console));
    match tokio::time::timeout(WAIT, from_link.recv())
        .await
        .unwrap()
        .unwrap()
    {
        Incoming::Down { error, retry_in } => {
            assert!(error.contains("TLS"), "{error}");
            assert_eq!(retry_in, Duration::from_millis(500));
        }
        other => panic!("{other:?}"),
    }
    task.abort();
    drop(s.agent);
}
