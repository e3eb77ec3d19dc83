//! Who may say what on the bus: the table of `deploy/acl.toml` (each identity, a Zenoh user name,
//! and the keys it may put on, subscribe to, query, answer and hold liveliness tokens on), turned
//! into Zenoh's `access_control` config. The router refuses everything the table does not allow.
//!
//! Only what a client sends is checked (the ingress flow): what it is sent (the egress flow) is
//! whatever its own subscriptions and queries asked for, so egress is open on `openvln/**`. A
//! query carries a payload, so `query` is as much a permission as `put`: the dashboard may query
//! metrics and scenes, never a submit key.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use serde_json::{Value, json};

use crate::RouterError;

/// Every key of the platform is under this; egress is open on it.
const ROOT_ALL: &str = "openvln/**";

/// One identity's permissions: key expressions, each a pattern that must include what the
/// identity declares (a subscription on `openvln/**` needs `openvln/**` here).
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Permissions {
    /// Keys it may put (and delete) on.
    pub put: Vec<String>,
    /// Keys it may subscribe to (samples and liveliness) and ask liveliness on.
    pub subscribe: Vec<String>,
    /// Keys it may query (a query's payload is a request: a lease, a result, an observation).
    pub query: Vec<String>,
    /// Keys it may declare a queryable on and reply on.
    pub answer: Vec<String>,
    /// Keys it may declare liveliness tokens on.
    pub token: Vec<String>,
}

/// The table: identity -> permissions.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AclTable {
    #[serde(default)]
    pub identity: BTreeMap<String, Permissions>,
}

impl AclTable {
    /// Reads and checks the table in `path`.
    pub fn load(path: &Path) -> Result<Self, RouterError> {
        let bad = |message: String| RouterError::Acl {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        Self::parse(&text).map_err(bad)
    }

    /// Parses and checks a table: identities are plain names, keys valid key expressions
    /// under `openvln/`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let table: AclTable = toml::from_str(text).map_err(|e| e.to_string())?;
        if table.identity.is_empty() {
            return Err("no [identity.NAME] table: nobody could say anything".into());
        }
        for (name, p) in &table.identity {
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                return Err(format!(
                    "identity '{name}': use letters, digits, '-' and '_' only"
                ));
            }
            for (column, keys) in p.columns() {
                for k in keys {
                    if let Err(e) = zenoh::key_expr::KeyExpr::try_from(k.as_str()) {
                        return Err(format!(
                            "identity {name}, {column}: '{k}' is not a key expression: {e}"
                        ));
                    }
                    if !k.starts_with("openvln/") {
                        return Err(format!(
                            "identity {name}, {column}: '{k}' is outside openvln/**"
                        ));
                    }
                }
            }
        }
        Ok(table)
    }

    /// Zenoh's `access_control` section: default deny, one subject per identity (by user
    /// name), its ingress rules, and open egress.
    pub fn to_zenoh(&self) -> Value {
        let mut rules = vec![json!({
            "id": "deliver",
            "messages": [
                "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
            ],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [ROOT_ALL],
        })];
        let (mut subjects, mut policies) = (vec![], vec![]);
        for (name, p) in &self.identity {
            let mut own = vec!["deliver".to_string()];
            for (column, keys) in p.columns() {
                if keys.is_empty() {
                    continue;
                }
                let id = format!("{name}-{column}");
                rules.push(json!({
                    "id": id,
                    "messages": messages(column),
                    "flows": ["ingress"],
                    "permission": "allow",
                    "key_exprs": keys,
                }));
                own.push(id);
            }
            subjects.push(json!({ "id": name, "usernames": [name] }));
            policies.push(json!({ "id": name, "rules": own, "subjects": [name] }));
        }
        json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        })
    }
}

impl Permissions {
    fn columns(&self) -> [(&'static str, &Vec<String>); 5] {
        [
            ("put", &self.put),
            ("subscribe", &self.subscribe),
            ("query", &self.query),
            ("answer", &self.answer),
            ("token", &self.token),
        ]
    }
}

/// The Zenoh messages one column allows a client to send.
fn messages(column: &str) -> &'static [&'static str] {
    match column {
        "put" => &["put", "delete"],
        "subscribe" => &[
            "declare_subscriber",
            "declare_liveliness_subscriber",
            "liveliness_query",
        ],
        "query" => &["query"],
        "answer" => &["declare_queryable", "reply"],
        "token" => &["liveliness_token"],
        _ => unreachable!("columns() names five columns"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_table_parses_and_becomes_a_zenoh_config_zenoh_accepts() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/acl.toml");
        let table = AclTable::load(&path).unwrap();
        // Every service of the key contract, and the dashboard.
        for who in openvln_schemas::keys::SERVICES.iter().chain(&["dashboard"]) {
            assert!(table.identity.contains_key(*who), "{who} missing");
        }
        // Only the trainer publishes weights; the dashboard and recorder only listen and ask.
        for (who, p) in &table.identity {
            let publishes_weights = p.put.iter().any(|k| k.contains("weights"));
            assert_eq!(publishes_weights, who == "trainer", "{who}: {:?}", p.put);
            if who == "dashboard" || who == "recorder" {
                // Nothing but their own status and presence.
                assert!(p.put.is_empty(), "{who}");
                assert!(
                    p.answer
                        .iter()
                        .all(|k| k == &format!("openvln/{who}/*/status"))
                );
                assert!(
                    p.token
                        .iter()
                        .all(|k| k == &format!("openvln/alive/{who}/*"))
                );
                assert!(
                    p.query
                        .iter()
                        .all(|k| !k.contains("submit") && !k.contains("lease")),
                    "{who} may hand in work: {:?}",
                    p.query
                );
            }
        }
        zenoh_config(&table);
    }

    /// The table as the router hands it to zenoh; panics if zenoh refuses it.
    fn zenoh_config(table: &AclTable) -> zenoh::Config {
        let mut config = zenoh::Config::default();
        config
            .insert_json5(
                "access_control",
                &openvln_bus::json5_text(&table.to_zenoh()),
            )
            .unwrap();
        config
    }

    #[test]
    fn line_separators_in_a_key_reach_zenoh_intact() {
        // scripts/fuzz (acl_table): an accepted key holding U+2029 made JSON that zenoh refused.
        for sep in ['\u{2028}', '\u{2029}'] {
            let key = format!("openvln/r{sep}rder/*/status");
            let text = format!("[identity.recorder]\nanswer = [\"{key}\"]\n");
            let table = AclTable::parse(&text).unwrap();
            let rules = zenoh_config(&table)
                .get_json("access_control/rules")
                .unwrap();
            assert!(rules.contains(&key), "{rules}");
        }
    }

    #[test]
    fn bad_tables_are_refused_naming_the_problem() {
        for (text, expect) in [
            ("", "no [identity.NAME]"),
            ("[identity.\"a b\"]\n", "identity 'a b'"),
            (
                "[identity.x]\nput = [\"openvln/a/**/\"]\n",
                "not a key expression",
            ),
            ("[identity.x]\nput = [\"other/a\"]\n", "outside openvln"),
            ("[identity.x]\nshout = [\"openvln/a\"]\n", "shout"),
        ] {
            let e = AclTable::parse(text).unwrap_err();
            assert!(e.contains(expect), "{text:?}: {e}");
        }
    }
}
