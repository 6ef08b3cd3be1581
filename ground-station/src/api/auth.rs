//! Bearer tokens: where they come from, and their constant-time check.

use super::error::ApiError;
use super::AppState;
use axum::extract::{Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::Response;
use rand::RngCore;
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
    let token = text.trim().to_owned();
    if token.len() < 16 {
        return Err(TokenError {
            path: path.to_owned(),
            message: "the token must be at least 16 characters".into(),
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

/// Rejects requests without `Authorization: Bearer <token>`.
pub async fn require_token(
    State(app): State<AppState>,
    request: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let given = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .ok_or_else(|| ApiError::unauthorized("missing Authorization: Bearer token"))?;
    if constant_time_eq(given.trim().as_bytes(), app.token.as_bytes()) {
        Ok(next.run(request).await)
    } else {
        Err(ApiError::unauthorized("wrong token"))
    }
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

    #[test]
    fn the_generated_token_file_is_private_and_reused() {
        let dir = std::env::temp_dir().join(format!("gs-token-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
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
