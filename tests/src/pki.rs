//! Certificates made for one test: a CA, and leaf certificates it signs, as PEM files.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test CA that cannot be made is a failed test

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use std::path::{Path, PathBuf};

/// A certificate authority whose files live in `dir`.
#[derive(Debug)]
pub struct TestCa {
    dir: PathBuf,
    name: String,
    issuer: CertifiedIssuer<'static, KeyPair>,
    pub cert_path: PathBuf,
}

/// A certificate and its key on disk.
#[derive(Debug, Clone)]
pub struct Identity {
    pub cert_path: PathBuf,
    pub key_path: PathBuf,
}

impl Identity {
    /// Makes `args` show this certificate on Zenoh TLS links.
    pub fn show(&self, args: &mut fleet_link::ZenohArgs) {
        args.zenoh_tls_cert = Some(self.cert_path.clone());
        args.zenoh_tls_key = Some(self.key_path.clone());
    }
}

impl TestCa {
    pub fn new(dir: &Path, name: &str) -> TestCa {
        std::fs::create_dir_all(dir).unwrap();
        let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params
            .distinguished_name
            .push(DnType::CommonName, format!("{name} test CA"));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        let issuer = CertifiedIssuer::self_signed(params, KeyPair::generate().unwrap()).unwrap();
        let cert_path = dir.join(format!("{name}-ca.pem"));
        std::fs::write(&cert_path, issuer.pem()).unwrap();
        TestCa {
            dir: dir.to_owned(),
            name: name.to_owned(),
            issuer,
            cert_path,
        }
    }

    /// A certificate for `common_name`, valid for loopback as server and as client.
    pub fn issue(&self, common_name: &str) -> Identity {
        let mut params =
            CertificateParams::new(vec!["localhost".to_owned(), "127.0.0.1".to_owned()]).unwrap();
        params
            .distinguished_name
            .push(DnType::CommonName, common_name);
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        let key = KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &self.issuer).unwrap();
        let stem = self.dir.join(format!("{}-{common_name}", self.name));
        let identity = Identity {
            cert_path: stem.with_extension("crt.pem"),
            key_path: stem.with_extension("key.pem"),
        };
        std::fs::write(&identity.cert_path, cert.pem()).unwrap();
        std::fs::write(&identity.key_path, key.serialize_pem()).unwrap();
        identity
    }
}
