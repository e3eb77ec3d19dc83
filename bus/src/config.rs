//! How a service opens its session: TOML (`[bus]`-less, top-level keys) with `OPENVLN_BUS__*`
//! environment overrides and `--connect` on the command line.

use std::path::Path;

use openvln_settings::{ConfigError, load_over_defaults};
use serde::{Deserialize, Serialize};

pub const ENV_PREFIX: &str = "OPENVLN_BUS__";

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
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Peer,
            connect: Vec::new(),
            listen: vec!["tcp/127.0.0.1:0".into()],
            multicast_scouting: false,
            query_timeout_ms: 10_000,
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
        let (config, origin) = load_over_defaults(&Self::default(), path, ENV_PREFIX, env)?;
        config
            .validate()
            .map_err(|(field, message)| ConfigError::Invalid {
                origin: origin.of(field),
                message,
            })?;
        Ok(config)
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
        Ok(())
    }

    pub(crate) fn to_zenoh(&self) -> Result<zenoh::Config, String> {
        let mut c = zenoh::Config::default();
        let json = |v: &Vec<String>| serde_json::to_string(v).expect("strings serialise");
        let mode = match self.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| format!("zenoh config {key} = {value}: {e}"))
        };
        set(&mut c, "mode", mode.into())?;
        set(&mut c, "connect/endpoints", json(&self.connect))?;
        set(&mut c, "listen/endpoints", json(&self.listen))?;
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
        // failing: services may start before the router.
        set(&mut c, "connect/exit_on_failure", "false".into())?;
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
}
