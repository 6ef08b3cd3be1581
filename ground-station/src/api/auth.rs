//! Bearer tokens: where they come from, and their constant-time check.

use super::error::ApiError;
use super::AppState;
use axum::extract::{Query, Request, State};
use axum::http::{header, HeaderMap, Method, Uri};
use axum::middleware::Next;
use axum::response::Response;
use rand::RngCore;
use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Equal in time independent of where the strings differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = u8::from(a.len() != b.len());
    for (i, expected) in b.iter().enumerate() {
        diff |= a.get(i).copied().unwrap_or(0) ^ expected;
    }
    diff == 0
}

/// The token file could not be read or made.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct TokenError {
    pub path: PathBuf,
    pub message: String,
}

/// Reads a token from `path` (surrounding whitespace ignored).
pub fn read_token(path: &Path) -> Result<String, TokenError> {
    let text = std::fs::read_to_string(path).map_err(|e| TokenError {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    cli_support::secret_file::warn_if_readable_by_others(path, "the token file");
    let token = text.trim().to_owned();
    if token.len() < 16 {
        return Err(TokenError {
            path: path.to_owned(),
            message: "the token must be at least 16 characters".into(),
        });
    }
    // A header value carries no line break, and a bearer token no space: a token with
    // one could never be presented, and every request would be refused.
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(TokenError {
            path: path.to_owned(),
            message: "the token must be one line of printable characters, no spaces \
                      (ASCII letters, digits and punctuation)"
                .into(),
        });
    }
    Ok(token)
}

/// The token in `dir/.token`, created (random, mode 0600) on first start.
pub fn station_token(dir: &Path) -> Result<(String, PathBuf), TokenError> {
    let path = dir.join(".token");
    if path.exists() {
        return read_token(&path).map(|t| (t, path));
    }
    let fail = |e: std::io::Error| TokenError {
        path: path.clone(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(fail)?;
    let mut bytes = [0u8; 32];
    rand::rng().fill_bytes(&mut bytes);
    let token: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut file = options.open(&path).map_err(fail)?;
    writeln!(file, "{token}").map_err(fail)?;
    Ok((token, path))
}

/// The WebSocket subprotocol clients ask for beside their token.
pub const WS_PROTOCOL: &str = "vibrobot.v1";
/// Prefix of the subprotocol that carries the token, for browsers, whose WebSocket API
/// cannot set an `Authorization` header.
pub const WS_TOKEN_PROTOCOL_PREFIX: &str = "vibrobot.bearer.";

/// A WebSocket handshake on a WebSocket route: the only requests that may carry the
/// token as `?access_token=` or a subprotocol (browsers cannot set headers there). On
/// REST routes such tokens would end up in logs and histories; they are not accepted.
fn is_websocket_handshake(request: &Request) -> bool {
    let upgrade = request
        .headers()
        .get(header::UPGRADE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("websocket"));
    let path = request.uri().path();
    let socket_route = path.ends_with("/ws") || path.ends_with("/foxglove");
    upgrade && request.method() == Method::GET && socket_route
}

/// The token of an `Authorization` header whose scheme is `Bearer`, in any case
/// (RFC 9110: auth schemes are case-insensitive).
fn bearer_token(value: &str) -> Option<&str> {
    let (scheme, token) = value.trim_start().split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// The subprotocols a WebSocket client offered (`Sec-WebSocket-Protocol`, any number of
/// headers, comma-separated).
pub fn offered_protocols(headers: &HeaderMap) -> impl Iterator<Item = &str> {
    headers
        .get_all(header::SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(str::trim)
}

/// The `vibrobot.bearer.TOKEN` entry a client offered in `Sec-WebSocket-Protocol`.
pub fn offered_token_protocol(headers: &HeaderMap) -> Option<&str> {
    offered_protocols(headers).find(|p| p.starts_with(WS_TOKEN_PROTOCOL_PREFIX))
}

fn query_token(uri: &Uri) -> Option<String> {
    let Query(params) = Query::<HashMap<String, String>>::try_from_uri(uri).ok()?;
    params.get("access_token").cloned()
}

/// A browser's page may open a WebSocket here only from the station's own origin or one
/// the operator allowed: otherwise any site the operator visits could drive the robots
/// with a token it read from the URL bar or storage. Clients without `Origin` are not
/// browsers and are not limited.
fn check_origin(headers: &HeaderMap, allowed: &[String]) -> Result<(), ApiError> {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = origin.to_str().unwrap_or("(not text)");
    let normalized = origin.trim_end_matches('/').to_ascii_lowercase();
    let host = headers
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .map(str::to_ascii_lowercase);
    let same_origin = normalized
        .split_once("://")
        .is_some_and(|(_, authority)| Some(authority) == host.as_deref());
    let listed = allowed
        .iter()
        .any(|a| a.trim_end_matches('/').eq_ignore_ascii_case(&normalized));
    if same_origin || listed {
        Ok(())
    } else {
        Err(ApiError::forbidden_origin(origin))
    }
}

/// What the presented token allows; handlers find it in the request's extensions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// The station token: everything.
    Full,
    /// The viewer token: reading and watching, never commanding.
    Viewer,
}

/// Rejects requests without a token. REST clients send `Authorization: Bearer`;
/// WebSocket upgrades may instead carry it as a subprotocol or an `access_token` query
/// parameter, and must come from an allowed origin. A viewer token may only read.
pub async fn require_token(
    State(app): State<AppState>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let websocket = is_websocket_handshake(&request);
    let headers = request.headers();
    if websocket {
        check_origin(headers, &app.allowed_origins)?;
    }
    let from_header = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer_token)
        .map(str::to_owned);
    let given = match from_header {
        Some(token) => Some(token),
        None if websocket => offered_token_protocol(headers)
            .and_then(|p| p.strip_prefix(WS_TOKEN_PROTOCOL_PREFIX))
            .map(str::to_owned)
            .or_else(|| query_token(request.uri())),
        None => None,
    };
    let given = given.ok_or_else(|| {
        ApiError::unauthorized(if websocket {
            "missing token: send Authorization: Bearer TOKEN, the subprotocol vibrobot.bearer.TOKEN, or ?access_token=TOKEN"
        } else {
            "missing Authorization: Bearer token"
        })
    })?;
    let given = given.trim().as_bytes();
    // Both comparisons always run, so timing does not tell which token was close.
    let full = constant_time_eq(given, app.token.as_bytes());
    let viewer = app
        .viewer_token
        .as_deref()
        .is_some_and(|token| constant_time_eq(given, token.as_bytes()));
    let access = match (full, viewer) {
        (true, _) => Access::Full,
        (false, true) => Access::Viewer,
        (false, false) => return Err(ApiError::unauthorized("wrong token")),
    };
    let reads = matches!(*request.method(), Method::GET | Method::HEAD);
    if access == Access::Viewer && !reads {
        return Err(ApiError::viewer_only());
    }
    let mut request = request;
    request.extensions_mut().insert(access);
    Ok(next.run(request).await)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equality_is_exact() {
        assert!(constant_time_eq(b"secret-token", b"secret-token"));
        assert!(!constant_time_eq(b"secret-tokem", b"secret-token"));
        assert!(!constant_time_eq(b"secret", b"secret-token"));
        assert!(!constant_time_eq(b"secret-token-and-more", b"secret-token"));
    }

    fn headers(pairs: &[(&str, &str)]) -> HeaderMap {
        let mut map = HeaderMap::new();
        for (name, value) in pairs {
            map.append(
                header::HeaderName::from_bytes(name.as_bytes()).unwrap(),
                value.parse().unwrap(),
            );
        }
        map
    }

    #[test]
    fn only_the_own_and_listed_origins_may_open_websockets() {
        let allowed = ["https://ops.example.com".to_owned()];
        let host = ("host", "station.local:8443");
        for ok in [
            vec![host],
            vec![host, ("origin", "https://station.local:8443")],
            vec![host, ("origin", "https://OPS.example.com/")],
        ] {
            assert!(check_origin(&headers(&ok), &allowed).is_ok(), "{ok:?}");
        }
        for bad in [
            vec![host, ("origin", "https://evil.example")],
            vec![host, ("origin", "null")],
            vec![host, ("origin", "https://station.local:9999")],
        ] {
            let err = check_origin(&headers(&bad), &allowed).unwrap_err();
            assert_eq!(err.status, axum::http::StatusCode::FORBIDDEN, "{bad:?}");
        }
    }

    #[test]
    fn the_bearer_scheme_is_case_insensitive() {
        assert_eq!(bearer_token("Bearer abc"), Some("abc"));
        assert_eq!(bearer_token("bearer abc"), Some("abc"));
        assert_eq!(bearer_token("BEARER  abc "), Some("abc"));
        assert_eq!(bearer_token("Basic abc"), None);
        assert_eq!(bearer_token("Bearerabc"), None);
    }

    #[test]
    fn tokens_outside_the_header_are_for_websocket_handshakes_only() {
        let request = |method: &str, uri: &str, upgrade: bool| {
            let mut builder = axum::http::Request::builder().method(method).uri(uri);
            if upgrade {
                builder = builder.header("upgrade", "websocket");
            }
            builder.body(axum::body::Body::empty()).unwrap()
        };
        assert!(is_websocket_handshake(&request("GET", "/api/v1/ws", true)));
        assert!(is_websocket_handshake(&request(
            "GET",
            "/api/v1/robots/r1/ws?access_token=x",
            true
        )));
        assert!(!is_websocket_handshake(&request(
            "GET",
            "/api/v1/ws",
            false
        )));
        assert!(!is_websocket_handshake(&request(
            "POST",
            "/api/v1/robots/r1/stop",
            true
        )));
        assert!(!is_websocket_handshake(&request(
            "GET",
            "/api/v1/robots",
            true
        )));
    }

    #[test]
    fn the_token_subprotocol_is_found_among_others() {
        let map = headers(&[(
            "sec-websocket-protocol",
            "vibrobot.v1, vibrobot.bearer.abc123",
        )]);
        assert_eq!(offered_token_protocol(&map), Some("vibrobot.bearer.abc123"));
        assert_eq!(
            offered_token_protocol(&headers(&[("sec-websocket-protocol", "chat")])),
            None
        );
        let uri: Uri = "/api/v1/ws?access_token=a%2Bb%20c".parse().unwrap();
        assert_eq!(query_token(&uri).as_deref(), Some("a+b c"));
    }

    #[test]
    fn a_token_file_holds_at_least_16_characters_around_which_space_is_ignored() {
        let scratch = tempfile::tempdir().unwrap();
        let path = scratch.path().join("token");
        std::fs::write(&path, "  0123456789abcdef\n").unwrap();
        assert_eq!(read_token(&path).unwrap(), "0123456789abcdef");
        std::fs::write(&path, "0123456789abcde\n").unwrap();
        let err = read_token(&path).unwrap_err().to_string();
        assert!(err.contains("at least 16 characters"), "{err}");
        assert!(err.contains(&path.display().to_string()), "{err}");
        let missing = scratch.path().join("absent");
        let err = read_token(&missing).unwrap_err().to_string();
        assert!(err.starts_with(&missing.display().to_string()), "{err}");
    }

    #[test]
    fn the_generated_token_file_is_private_and_reused() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("missions");
        let (token, path) = station_token(&dir).unwrap();
        assert_eq!(token.len(), 64);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        assert_eq!(station_token(&dir).unwrap().0, token);
    }
}
