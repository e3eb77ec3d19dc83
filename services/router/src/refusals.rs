//! The router's log of what its access control refused. Zenoh reports each refusal only as a
//! `trace` event of its ACL module, among as many for every allowed message; this layer picks
//! the refusals out and logs them at `warn` (target `openvln_router::acl`), the first
//! [`LOGGED_IN_FULL`] each, then one line per [`LOG_EVERY`], so a flood cannot flood the log.
//!
//! When a session first names a key, Zenoh decides (and traces) every kind of message on it at
//! once, to cache the decisions: those [`CACHED_DECISIONS`] events, on the thread that logged
//! "caching permissions for", are not refusals of anything sent and are skipped.

use std::cell::Cell;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::{Filtered, Targets};
use tracing_subscriber::layer::Context;

/// Zenoh's ACL module, whose trace events carry the decisions.
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";
const LOGGED_IN_FULL: u64 = 100;
const LOG_EVERY: u64 = 10_000;

/// How many decisions Zenoh computes when it caches a key's permissions (one per kind of
/// message its interceptors check: zenoh 1.10.2's `compute_keyexpr_cache`).
const CACHED_DECISIONS: u8 = 9;

static REFUSED: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Decisions still to come of a permission cache being filled on this thread.
    static CACHING: Cell<u8> = const { Cell::new(0) };
}

/// Messages the router's ACL refused since the process started.
pub fn refused() -> u64 {
    REFUSED.load(Ordering::Relaxed)
}

/// The layer, with its own filter (it needs Zenoh's ACL trace events whatever `RUST_LOG` says).
pub fn layer<S>() -> Filtered<Refusals, Targets, S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    Refusals.with_filter(Targets::new().with_target(ACL_TARGET, Level::TRACE))
}

pub struct Refusals;

impl<S: Subscriber> Layer<S> for Refusals {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let mut message = Message(String::new());
        event.record(&mut message);
        let text = message.0;
        if text.contains("caching permissions for") {
            CACHING.set(CACHED_DECISIONS);
            return;
        }
        let refused = text.contains(" is unauthorized to ");
        let decided = refused || text.contains(" is authorized to ");
        if decided && !text.starts_with("Using cached result") {
            let left = CACHING.get();
            if left > 0 {
                CACHING.set(left - 1);
                return;
            }
        }
        if text.contains("did not match any configured ACL subject") {
            // A user of the dictionary that the table does not name: everything it sends is
            // refused without a decision to trace.
            tracing::warn!(target: "openvln_router::acl", "ACL: a session with no identity of the table: {text}");
            return;
        }
        if !refused {
            return;
        }
        let n = REFUSED.fetch_add(1, Ordering::Relaxed) + 1;
        if n <= LOGGED_IN_FULL || n.is_multiple_of(LOG_EVERY) {
            tracing::warn!(target: "openvln_router::acl", refused = n, "ACL refused: {text}");
        }
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }
}

#[cfg(test)]
mod tests {
    use tracing_subscriber::prelude::*;

    use super::*;

    #[test]
    fn only_decisions_on_messages_sent_count_not_a_cache_being_filled() {
        let subscriber = tracing_subscriber::registry().with(layer());
        tracing::subscriber::with_default(subscriber, || {
            let before = refused();
            tracing::trace!(target: ACL_TARGET, "ACL (ingress): caching permissions for `openvln/x` ...");
            for kind in ["Query", "Reply", "Put", "Delete", "A", "B", "C", "D"] {
                tracing::trace!(target: ACL_TARGET, "z on dashboard is unauthorized to {kind} (ingress) on openvln/x");
            }
            tracing::trace!(target: ACL_TARGET, "z on dashboard is authorized to Sub (ingress) on openvln/x");
            assert_eq!(refused(), before, "a cache being filled");
            tracing::trace!(target: ACL_TARGET, "Using cached result: z is unauthorized to Put (ingress) on openvln/x");
            tracing::trace!(target: ACL_TARGET, "Using cached result: z is authorized to Put (ingress) on openvln/y");
            tracing::trace!(target: ACL_TARGET, "z on dashboard is unauthorized to Query (ingress) on openvln/z");
            // Other modules' words do not count.
            tracing::trace!("z on dashboard is unauthorized to Query (ingress) on openvln/z");
            assert_eq!(refused(), before + 2);
        });
    }
}
