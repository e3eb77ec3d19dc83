//! How a service opens its session: TOML (`[bus]`-less, top-level keys) with `OPENVLN_BUS__*`
//! environment overrides and `--connect` on the command line; the log-in and TLS files of a
//! secured deployment (see `deploy/acl.toml` and `scripts/make-certs`).

use std::path::{Path, PathBuf};

use openvln_settings::{ConfigError, load_over_defaults};
use serde::{Deserialize, Serialize};

/// `value` as JSON text that zenoh's JSON5 reader takes back unchanged. JSON leaves U+2028 and
/// U+2029 raw inside strings, where JSON5 reads them as line breaks and refuses the string
/// (found by `scripts/fuzz`: a password and an ACL key holding U+2029).
pub fn json5_text(value: &impl Serialize) -> String {
    serde_json::to_string(value)
        .expect("strings, lists and JSON values serialise")
        .replace('\u{2028}', "\\u2028")
        .replace('\u{2029}', "\\u2029")
}

pub const ENV_PREFIX: &str = "OPENVLN_BUS__";
/// The environment variable that holds the password of [`BusConfig::user`] (beats
/// `password_file`). Deliberately outside `OPENVLN_BUS__*`: a password is never a config value.
pub const PASSWORD_ENV: &str = "OPENVLN_BUS_PASSWORD";

/// A password: kept out of `Debug` output, so it never reaches a log.
#[derive(Clone, PartialEq, Eq)]
pub struct Password(String);

impl std::fmt::Debug for Password {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Password(<redacted>)")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Listens and meets the peers it is connected to (or told of by gossip) directly.
    #[default]
    Peer,
    /// Only connects to the endpoints it is given (a router); everything goes through them.
    Client,
}

/// Session settings. The defaults make a peer that listens on loopback only and never scouts by
/// multicast, so two stacks on one machine never meet by accident.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BusConfig {
    /// `peer` (default) or `client`.
    pub mode: Mode,
    /// Endpoints to connect to, e.g. `["tcp/10.0.0.1:7447"]`. Default: none.
    pub connect: Vec<String>,
    /// Endpoints to listen on. Default: `["tcp/127.0.0.1:0"]` (loopback, a free port). A client
    /// listens on none.
    pub listen: Vec<String>,
    /// UDP multicast scouting on 224.0.0.224:7446. Default: false.
    pub multicast_scouting: bool,
    /// How long a query waits for its replies, ms (1 to 600000). Default: 10000.
    pub query_timeout_ms: u64,
    /// The identity to log in to the router with (Zenoh user/password authentication; the
    /// router's ACL names what each identity may say). Default: none, no log-in.
    pub user: Option<String>,
    /// A file whose first line is `user`'s password (`scripts/make-credentials` writes one per
    /// identity). Default: none. [`PASSWORD_ENV`] in the environment beats it.
    pub password_file: Option<PathBuf>,
    /// TLS for `tls/HOST:PORT` endpoints. Default: off.
    pub tls: TlsFiles,
    /// Read from [`PASSWORD_ENV`] or `password_file` when the config is loaded.
    #[serde(skip)]
    password: Option<Password>,
}

/// The PEM files of TLS links (`tls/HOST:PORT` endpoints); `scripts/make-certs` makes a test CA
/// and certificates.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TlsFiles {
    /// The CA that signed the other side's certificate (a client checks the router's against
    /// it; with `mutual` the router checks the client's). Default: none.
    pub root_ca: Option<PathBuf>,
    /// This side's certificate: a listener's, and a client's under `mutual`. Default: none.
    pub certificate: Option<PathBuf>,
    /// The private key of `certificate`. Default: none.
    pub private_key: Option<PathBuf>,
    /// Mutual TLS: both ends show a certificate signed by `root_ca`. Default: false.
    pub mutual: bool,
}

impl TlsFiles {
    /// Whether any TLS file is given.
    pub fn is_set(&self) -> bool {
        self.root_ca.is_some() || self.certificate.is_some() || self.private_key.is_some()
    }

    /// Checks that the files exist and go together, for endpoints `listen` and `connect`.
    pub fn validate(&self, listen: &[String], connect: &[String]) -> Result<(), String> {
        let tls = |e: &&String| e.starts_with("tls/");
        for (name, file) in [
            ("root_ca", &self.root_ca),
            ("certificate", &self.certificate),
            ("private_key", &self.private_key),
        ] {
            if let Some(f) = file
                && !f.is_file()
            {
                return Err(format!("tls.{name}: no such file {}", f.display()));
            }
        }
        if self.certificate.is_some() != self.private_key.is_some() {
            return Err("tls.certificate and tls.private_key go together: give both".into());
        }
        if let Some(e) = connect.iter().find(tls)
            && self.root_ca.is_none()
        {
            return Err(format!(
                "connect endpoint {e} is TLS: tls.root_ca must name the CA that signed the router's certificate"
            ));
        }
        if let Some(e) = listen.iter().find(tls)
            && self.certificate.is_none()
        {
            return Err(format!(
                "listen endpoint {e} is TLS: tls.certificate and tls.private_key must name this side's certificate"
            ));
        }
        if self.mutual && (self.certificate.is_none() || self.root_ca.is_none()) {
            return Err("tls.mutual needs tls.root_ca, tls.certificate and tls.private_key".into());
        }
        Ok(())
    }

    /// Writes the files into zenoh's `transport/link/tls` settings.
    pub fn apply(&self, c: &mut zenoh::Config) -> Result<(), String> {
        let path = |p: &Path| json5_text(&p.to_string_lossy());
        let mut set = |key: &str, value: String| {
            c.insert_json5(&format!("transport/link/tls/{key}"), &value)
                .map_err(|e| format!("zenoh config transport/link/tls/{key}: {e}"))
        };
        if let Some(ca) = &self.root_ca {
            set("root_ca_certificate", path(ca))?;
        }
        if let (Some(cert), Some(key)) = (&self.certificate, &self.private_key) {
            set("listen_certificate", path(cert))?;
            set("listen_private_key", path(key))?;
            set("connect_certificate", path(cert))?;
            set("connect_private_key", path(key))?;
        }
        set("enable_mtls", self.mutual.to_string())
    }
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Peer,
            connect: Vec::new(),
            listen: vec!["tcp/127.0.0.1:0".into()],
            multicast_scouting: false,
            query_timeout_ms: 10_000,
            user: None,
            password_file: None,
            tls: TlsFiles::default(),
            password: None,
        }
    }
}

impl BusConfig {
    /// Reads `path` (or the defaults) with `OPENVLN_BUS__*` overrides from the environment.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        Self::load_with_env(path, std::env::vars())
    }

    pub fn load_with_env(
        path: Option<&Path>,
        env: impl IntoIterator<Item = (String, String)>,
    ) -> Result<Self, ConfigError> {
        let env: Vec<(String, String)> = env.into_iter().collect();
        // Refused before the loader, whose error would quote the value.
        let typo = format!("{ENV_PREFIX}PASSWORD");
        if env.iter().any(|(k, _)| *k == typo) {
            return Err(ConfigError::Invalid {
                origin: typo,
                message: format!(
                    "a password is never a config value: set {PASSWORD_ENV} (one underscore) or password_file (the value is not shown)"
                ),
            });
        }
        let (mut config, origin) =
            load_over_defaults(&Self::default(), path, ENV_PREFIX, env.iter().cloned())?;
        let invalid = |field: &str, message: String| ConfigError::Invalid {
            origin: origin.of(field),
            message,
        };
        if let Some((_, pw)) = env.iter().find(|(k, _)| k == PASSWORD_ENV) {
            config.password = Some(Password(pw.clone()));
        } else if let Some(file) = &config.password_file {
            let text = std::fs::read_to_string(file).map_err(|e| {
                invalid(
                    "password_file",
                    format!("cannot read password_file {}: {e}", file.display()),
                )
            })?;
            let pw = text.lines().next().unwrap_or_default().trim();
            if pw.is_empty() {
                return Err(invalid(
                    "password_file",
                    format!("password_file {} is empty", file.display()),
                ));
            }
            config.password = Some(Password(pw.to_string()));
        }
        config
            .validate()
            .map_err(|(field, message)| invalid(field, message))?;
        Ok(config)
    }

    /// Logs in as `user` with `password` (tests, and programs that hold the secret already).
    pub fn with_login(mut self, user: &str, password: &str) -> Self {
        self.user = Some(user.to_string());
        self.password = Some(Password(password.to_string()));
        self
    }

    /// A client of the router (or peer) at `endpoint`: what `--connect` means.
    pub fn client_of(mut self, endpoint: &str) -> Self {
        self.mode = Mode::Client;
        self.connect = vec![endpoint.to_string()];
        self.listen.clear();
        self
    }

    /// A peer that listens on `listen` and connects to `connect` (the embedded stack's layout).
    pub fn peer(listen: Vec<String>, connect: Vec<String>) -> Self {
        Self {
            mode: Mode::Peer,
            connect,
            listen,
            ..Self::default()
        }
    }

    pub(crate) fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(1..=600_000).contains(&self.query_timeout_ms) {
            return Err((
                "query_timeout_ms",
                format!(
                    "query_timeout_ms = {} must be in 1..=600000",
                    self.query_timeout_ms
                ),
            ));
        }
        for (field, list) in [("connect", &self.connect), ("listen", &self.listen)] {
            if let Some(bad) = list.iter().find(|e| !e.contains('/')) {
                return Err((
                    field,
                    format!(
                        "{field} endpoint '{bad}' is not of the form PROTOCOL/ADDRESS (e.g. tcp/127.0.0.1:7447)"
                    ),
                ));
            }
        }
        if self.mode == Mode::Client && self.connect.is_empty() {
            return Err((
                "connect",
                "a client needs at least one connect endpoint".into(),
            ));
        }
        match (&self.user, &self.password) {
            (Some(user), None) => {
                return Err((
                    "user",
                    format!("user {user} has no password: set {PASSWORD_ENV} or password_file"),
                ));
            }
            (None, Some(_)) => {
                return Err((
                    "password_file",
                    "a password without a user: set user too".into(),
                ));
            }
            _ => {}
        }
        self.tls
            .validate(&self.listen, &self.connect)
            .map_err(|m| ("tls", m))
    }

    /// The Zenoh config a session of this config opens with.
    pub fn to_zenoh(&self) -> Result<zenoh::Config, String> {
        let mut c = zenoh::Config::default();
        let mode = match self.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| format!("zenoh config {key} = {value}: {e}"))
        };
        set(&mut c, "mode", mode.into())?;
        set(&mut c, "connect/endpoints", json5_text(&self.connect))?;
        set(&mut c, "listen/endpoints", json5_text(&self.listen))?;
        set(
            &mut c,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        set(
            &mut c,
            "queries_default_timeout",
            self.query_timeout_ms.to_string(),
        )?;
        // A peer that cannot connect at start keeps retrying in the background instead of
        // failing, so peers may start before the router. A client still fails to open without a
        // router (zenoh needs one to open a client session), and says so (`Bus::open`'s hint).
        set(&mut c, "connect/exit_on_failure", "false".into())?;
        if let (Some(user), Some(Password(pw))) = (&self.user, &self.password) {
            set(&mut c, "transport/auth/usrpwd/user", json5_text(user))?;
            // Not through `set`: its error message would carry the password.
            c.insert_json5("transport/auth/usrpwd/password", &json5_text(pw))
                .map_err(|_| "zenoh config transport/auth/usrpwd/password refused".to_string())?;
        }
        if self.tls.is_set() {
            self.tls.apply(&mut c)?;
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn defaults_are_a_loopback_peer_without_multicast() {
        let c = BusConfig::load_with_env(None, env(&[])).unwrap();
        assert_eq!(c, BusConfig::default());
        assert!(!c.multicast_scouting && c.listen == ["tcp/127.0.0.1:0"]);
        assert!(c.to_zenoh().is_ok());
    }

    #[test]
    fn overrides_and_bad_values_name_their_origin() {
        let c = BusConfig::load_with_env(
            None,
            env(&[("OPENVLN_BUS__CONNECT", "[\"tcp/10.0.0.1:7447\"]")]),
        )
        .unwrap();
        assert_eq!(c.connect, ["tcp/10.0.0.1:7447"]);
        let e = BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__QUERY_TIMEOUT_MS", "0")]))
            .unwrap_err();
        assert!(
            e.to_string().contains("OPENVLN_BUS__QUERY_TIMEOUT_MS"),
            "{e}"
        );
        let e = BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__LISTEN", "[\"localhost\"]")]))
            .unwrap_err();
        assert!(e.to_string().contains("PROTOCOL/ADDRESS"), "{e}");
        let e =
            BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__MODE", "router")])).unwrap_err();
        assert!(e.to_string().contains("OPENVLN_BUS__MODE"), "{e}");
    }

    #[test]
    fn line_separators_in_a_login_reach_zenoh_intact() {
        // scripts/fuzz (bus_config): a password holding U+2029 made a config zenoh refused.
        let c = BusConfig::default().with_login("trainer\u{2028}", "p! = a\u{2029}r");
        let z = c.to_zenoh().unwrap();
        assert_eq!(
            z.get_json("transport/auth/usrpwd/user").unwrap(),
            "\"trainer\u{2028}\""
        );
        assert_eq!(
            z.get_json("transport/auth/usrpwd/password").unwrap(),
            "\"p! = a\u{2029}r\""
        );
    }

    #[test]
    fn a_password_comes_from_the_environment_or_a_file_and_never_shows() {
        let dir = std::env::temp_dir().join(format!("openvln-bus-pw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("trainer.password");
        std::fs::write(&file, "s3cret-from-file\n").unwrap();
        let file_s = file.to_str().unwrap();
        let from_file = BusConfig::load_with_env(
            None,
            env(&[
                ("OPENVLN_BUS__USER", "trainer"),
                ("OPENVLN_BUS__PASSWORD_FILE", file_s),
            ]),
        )
        .unwrap();
        assert_eq!(
            from_file.password,
            Some(Password("s3cret-from-file".into()))
        );
        let from_env = BusConfig::load_with_env(
            None,
            env(&[
                ("OPENVLN_BUS__USER", "trainer"),
                ("OPENVLN_BUS__PASSWORD_FILE", file_s),
                (PASSWORD_ENV, "s3cret-from-env"),
            ]),
        )
        .unwrap();
        assert_eq!(from_env.password, Some(Password("s3cret-from-env".into())));
        for c in [&from_file, &from_env] {
            let shown = format!("{c:?}");
            assert!(
                !shown.contains("s3cret") && shown.contains("trainer"),
                "{shown}"
            );
            let zenoh = c.to_zenoh().unwrap();
            assert_eq!(
                zenoh.get_json("transport/auth/usrpwd/user").unwrap(),
                "\"trainer\""
            );
        }
        let e = BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__USER", "trainer")]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("OPENVLN_BUS__USER") && e.contains(PASSWORD_ENV),
            "{e}"
        );
        let e = BusConfig::load_with_env(
            None,
            env(&[
                ("OPENVLN_BUS__USER", "trainer"),
                ("OPENVLN_BUS__PASSWORD_FILE", "/nonexistent/pw"),
            ]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("/nonexistent/pw"), "{e}");
        let e = BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__PASSWORD", "s3cret-typo")]))
            .unwrap_err()
            .to_string();
        assert!(e.contains(PASSWORD_ENV) && !e.contains("s3cret"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tls_endpoints_need_their_files() {
        let e = BusConfig::load_with_env(
            None,
            env(&[
                ("OPENVLN_BUS__MODE", "client"),
                ("OPENVLN_BUS__CONNECT", "[\"tls/10.0.0.1:7447\"]"),
            ]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("tls.root_ca"), "{e}");
        let e = BusConfig::load_with_env(
            None,
            env(&[("OPENVLN_BUS__TLS__ROOT_CA", "/nonexistent/ca.pem")]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("/nonexistent/ca.pem"), "{e}");
        let e = BusConfig::load_with_env(None, env(&[("OPENVLN_BUS__TLS__MUTUAL", "true")]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("tls.mutual"), "{e}");
    }
}
