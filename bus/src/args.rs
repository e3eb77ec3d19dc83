//! The command-line flags every service and the CLI share to open their session.

use std::path::PathBuf;

use openvln_settings::ConfigError;

use crate::config::BusConfig;

#[derive(Debug, Clone, Default, clap::Args)]
pub struct BusArgs {
    /// Connect to this Zenoh router (or peer) as a client, e.g. tcp/10.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// Session config (TOML: mode, connect, listen, multicast_scouting, query_timeout_ms,
    /// user, password_file, [tls] root_ca, certificate, private_key, mutual); OPENVLN_BUS__*
    /// environment variables override it, --connect overrides both; the password may also come
    /// from OPENVLN_BUS_PASSWORD.
    #[arg(long, value_name = "FILE")]
    pub bus_config: Option<PathBuf>,
}

impl BusArgs {
    pub fn config(&self) -> Result<BusConfig, ConfigError> {
        let config = BusConfig::load(self.bus_config.as_deref())?;
        Ok(match &self.connect {
            Some(endpoint) => {
                let client = config.client_of(endpoint);
                client
                    .validate()
                    .map_err(|(_, message)| ConfigError::Invalid {
                        origin: format!("--connect {endpoint}"),
                        message,
                    })?;
                client
            }
            None => config,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connect_makes_a_client_and_a_bad_endpoint_names_the_flag() {
        let args = |c: &str| BusArgs {
            connect: Some(c.into()),
            bus_config: None,
        };
        let c = args("tcp/10.0.0.1:7447").config().unwrap();
        assert_eq!(
            (c.mode, c.connect.as_slice()),
            (
                crate::Mode::Client,
                ["tcp/10.0.0.1:7447".to_string()].as_slice()
            )
        );
        let e = args("nonsense").config().unwrap_err().to_string();
        assert!(
            e.contains("--connect nonsense") && e.contains("PROTOCOL/ADDRESS"),
            "{e}"
        );
    }
}
