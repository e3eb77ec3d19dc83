//! Counting the payloads a service refused, per key expression.

use std::collections::BTreeMap;
use std::sync::Mutex;

/// Refused payloads by the key expression they were declared on. Logged at the first refusal of
/// a key and then once every 1000, so a flood cannot drown the log.
#[derive(Debug, Default)]
pub struct Rejects(Mutex<BTreeMap<String, u64>>);

impl Rejects {
    pub fn count(&self, declared: &str, key: &str, why: &str) {
        let mut map = self.0.lock().expect("rejects lock");
        let n = map.entry(declared.to_string()).or_default();
        *n += 1;
        if *n == 1 || n.is_multiple_of(1000) {
            tracing::warn!("{key}: payload refused ({why}); {n} refused on {declared} so far");
        }
    }

    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.0.lock().expect("rejects lock").clone()
    }

    pub fn total(&self) -> u64 {
        self.0.lock().expect("rejects lock").values().sum()
    }
}
