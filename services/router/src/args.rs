//! The router's command line, shared by `openvln-router` and `openvln router`.

use std::path::PathBuf;

use crate::{AclTable, DEFAULT_LISTEN, DEFAULT_REST_PORT, RouterError, RouterOptions, TlsFiles};

#[derive(Debug, Clone, clap::Args)]
pub struct RouterArgs {
    /// Zenoh endpoint to listen on; repeat for several. `tcp/0.0.0.0:7447` serves other hosts
    /// (and opens REST on every interface too); `tls/0.0.0.0:7447` encrypts (--tls-*).
    #[arg(long, value_name = "ENDPOINT", default_value = DEFAULT_LISTEN)]
    pub listen: Vec<String>,
    /// HTTP port of the REST API (GET /openvln/metrics/** ...), bound to the first listen
    /// endpoint's IP; 0 turns REST off.
    #[arg(long, value_name = "PORT", default_value_t = DEFAULT_REST_PORT)]
    pub rest_port: u16,
    /// IP the REST API binds to instead (127.0.0.1: only a reverse proxy on this host reaches it).
    #[arg(long, value_name = "IP")]
    pub rest_ip: Option<std::net::IpAddr>,
    /// Access control table (deploy/acl.toml): who may put, subscribe, query, answer on what.
    /// Needs --credentials. Default: off, every session may say anything.
    #[arg(long, value_name = "FILE")]
    pub acl: Option<PathBuf>,
    /// `user:password` lines of the identities that may log in (scripts/make-credentials).
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<PathBuf>,
    /// PEM of the CA that signed the clients' certificates (with --tls-mutual).
    #[arg(long, value_name = "FILE")]
    pub tls_root_ca: Option<PathBuf>,
    /// PEM certificate the router shows on tls/ endpoints (scripts/make-certs).
    #[arg(long, value_name = "FILE")]
    pub tls_certificate: Option<PathBuf>,
    /// Private key of --tls-certificate.
    #[arg(long, value_name = "FILE")]
    pub tls_private_key: Option<PathBuf>,
    /// Mutual TLS: refuse clients without a certificate signed by --tls-root-ca.
    #[arg(long)]
    pub tls_mutual: bool,
}

impl RouterArgs {
    pub fn options(self) -> Result<RouterOptions, RouterError> {
        Ok(RouterOptions {
            listen: self.listen,
            rest_port: (self.rest_port != 0).then_some(self.rest_port),
            rest_ip: self.rest_ip,
            acl: self.acl.as_deref().map(AclTable::load).transpose()?,
            credentials: self.credentials,
            tls: TlsFiles {
                root_ca: self.tls_root_ca,
                certificate: self.tls_certificate,
                private_key: self.tls_private_key,
                mutual: self.tls_mutual,
            },
        })
    }
}
