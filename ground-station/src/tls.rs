//! HTTPS for the API: a PEM certificate and key made into a rustls server config. The
//! handshakes run in `http_server`, one task per connection, each within
//! `HANDSHAKE_TIMEOUT` and counted against the connection cap.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// Longest a client may take to finish its handshake.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// The certificate or key cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("--tls-cert and --tls-key do not make a usable pair: {0}")]
    Config(String),
    /// A CA file (what `teleop` trusts) that cannot serve.
    #[error("not a PEM certificate: {0}")]
    NotPem(String),
    #[error("not a usable CA certificate: {0}")]
    UnusableCa(String),
    #[error("holds no PEM certificate")]
    NoCertificate,
    #[error("cannot make a TLS client: {0}")]
    Client(String),
}

/// A rustls server config from PEM files: a certificate chain and its private key.
pub fn server_config(cert: &Path, key: &Path) -> Result<Arc<rustls::ServerConfig>, TlsError> {
    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::{CertificateDer, PrivateKeyDer};
    let file_error = |path: &Path, message: String| TlsError::File {
        path: path.to_owned(),
        message,
    };
    let chain = CertificateDer::pem_file_iter(cert)
        .map_err(|e| file_error(cert, e.to_string()))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| file_error(cert, e.to_string()))?;
    if chain.is_empty() {
        return Err(file_error(cert, "no PEM certificate in the file".into()));
    }
    cli_support::secret_file::warn_if_readable_by_others(key, "the HTTPS private key");
    let private_key = PrivateKeyDer::from_pem_file(key).map_err(|e| {
        file_error(
            key,
            format!("no PEM private key (PKCS#8, PKCS#1 or SEC1) readable: {e}"),
        )
    })?;
    // ring, as Zenoh's TLS links use; rustls now prefers aws-lc-rs for post-quantum key
    // exchange, which would bring a second, C-built crypto library into the build.
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let mut config = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Config(e.to_string()))?
        .with_no_client_auth()
        .with_single_cert(chain, private_key)
        .map_err(|e| TlsError::Config(e.to_string()))?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(Arc::new(config))
}

/// A TLS client config that trusts the certificates of `ca_pem` (for `teleop`).
pub fn tls_trusting(ca_pem: &[u8]) -> Result<Arc<rustls::ClientConfig>, TlsError> {
    let mut roots = rustls::RootCertStore::empty();
    let mut found = 0;
    for cert in rustls::pki_types::pem::PemObject::pem_slice_iter(ca_pem) {
        let cert: rustls::pki_types::CertificateDer<'static> =
            cert.map_err(|e| TlsError::NotPem(e.to_string()))?;
        roots
            .add(cert)
            .map_err(|e| TlsError::UnusableCa(e.to_string()))?;
        found += 1;
    }
    if found == 0 {
        return Err(TlsError::NoCertificate);
    }
    // ring, as for the server (see `server_config`).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| TlsError::Client(e.to_string()))?
        .with_root_certificates(roots)
        .with_no_client_auth();
    Ok(Arc::new(config))
}
