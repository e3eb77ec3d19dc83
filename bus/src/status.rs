//! Presence of one service instance: its liveliness token `openvln/alive/{service}/{id}` and its
//! status queryable `openvln/{service}/{id}/status` (version, uptime, counters, rejects).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use openvln_schemas::{ServiceStatus, WireEncoding, keys};

use crate::session::{Bus, BusError, Served};

/// Named counters a service bumps and its status reports.
#[derive(Debug, Default)]
pub struct Counters(Mutex<BTreeMap<String, u64>>);

impl Counters {
    pub fn add(&self, name: &str, n: u64) {
        *self
            .0
            .lock()
            .expect("counters lock")
            .entry(name.to_string())
            .or_default() += n;
    }

    pub fn get(&self, name: &str) -> u64 {
        self.0
            .lock()
            .expect("counters lock")
            .get(name)
            .copied()
            .unwrap_or(0)
    }

    pub fn snapshot(&self) -> BTreeMap<String, u64> {
        self.0.lock().expect("counters lock").clone()
    }
}

/// Keeps a service visible while it lives: dropping it withdraws the token and the queryable.
pub struct Presence {
    pub counters: Arc<Counters>,
    pub detail: Arc<Mutex<BTreeMap<String, String>>>,
    _token: zenoh::liveliness::LivelinessToken,
    _status: Served,
}

impl Presence {
    pub fn start(bus: &Bus, service: &str, id: &str, version: &str) -> Result<Self, BusError> {
        let counters = Arc::new(Counters::default());
        let detail = Arc::new(Mutex::new(BTreeMap::new()));
        let started = Instant::now();
        let status = {
            let (counters, detail, rejects) = (counters.clone(), detail.clone(), bus.rejects());
            let (service, id, version) = (service.to_string(), id.to_string(), version.to_string());
            let key = keys::status(&service, &id);
            bus.serve_json(&key.clone(), move |_asked| {
                let status = ServiceStatus {
                    service: service.clone(),
                    id: id.clone(),
                    version: version.clone(),
                    uptime_s: started.elapsed().as_secs_f64(),
                    counters: counters.snapshot(),
                    rejects: rejects.snapshot(),
                    detail: detail.lock().expect("detail lock").clone(),
                };
                // Its own key, not the (possibly wildcard) one asked.
                vec![(
                    Some(key.clone()),
                    openvln_schemas::codec::encode(&status, WireEncoding::Json),
                )]
            })?
        };
        let token = bus.token(&keys::alive(service, id))?;
        Ok(Self {
            counters,
            detail,
            _token: token,
            _status: status,
        })
    }

    pub fn set_detail(&self, key: &str, value: impl Into<String>) {
        self.detail
            .lock()
            .expect("detail lock")
            .insert(key.to_string(), value.into());
    }
}
