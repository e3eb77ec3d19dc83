//! The session and the typed operations over it.

use std::sync::Arc;
use std::time::Duration;

use openvln_schemas::codec::{self, DecodeError, WireEncoding};
use serde::Serialize;
use serde::de::DeserializeOwned;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::sample::SampleKind;

use crate::config::BusConfig;
use crate::rejects::Rejects;

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error(
        "cannot open a Zenoh session (mode {mode}, connect {connect:?}, listen {listen:?}): {message}"
    )]
    Open {
        mode: String,
        connect: Vec<String>,
        listen: Vec<String>,
        message: String,
    },
    #[error("{key}: {message}")]
    Zenoh { key: String, message: String },
    #[error(
        "{key}: no reply within {timeout_ms} ms (is the service that answers it running and reachable?)"
    )]
    NoReply { key: String, timeout_ms: u128 },
    #[error("{key}: {source}")]
    Decode { key: String, source: DecodeError },
    #[error("{key}: the service answered with an error: {message}")]
    Remote { key: String, message: String },
}

fn zenoh_error(key: &str, e: impl std::fmt::Display) -> BusError {
    BusError::Zenoh {
        key: key.to_string(),
        message: e.to_string(),
    }
}

fn encoding(e: WireEncoding) -> Encoding {
    match e {
        WireEncoding::Json => Encoding::APPLICATION_JSON,
        WireEncoding::Cbor => Encoding::APPLICATION_CBOR,
    }
}

/// One reply to a query: the key it came from and its payload, or the error it carried.
#[derive(Debug, Clone)]
pub struct Reply {
    pub key: String,
    pub payload: Result<Vec<u8>, String>,
    pub encoding: String,
}

/// A declared subscriber, queryable or liveliness watch; dropping it undeclares.
pub struct Served(#[allow(dead_code)] Box<dyn Send + Sync>);

/// A query whose reply comes later (from another thread, e.g. after batching).
pub struct Pending {
    query: Query,
    encoding: WireEncoding,
    /// The key the reply goes out on (see [`reply_key`]).
    reply_key: zenoh::key_expr::KeyExpr<'static>,
}

/// A reply goes out on the queryable's own key when the query was a wildcard (`openvln/*/*/lease`
/// answered by `openvln/train/run-3/lease`): the asker learns who answered, and the router's
/// access control checks the reply against the keys the answerer may reply on.
fn reply_key(
    declared: &zenoh::key_expr::KeyExpr<'static>,
    asked: &zenoh::key_expr::KeyExpr<'_>,
) -> zenoh::key_expr::KeyExpr<'static> {
    let wild = |k: &str| k.contains('*') || k.contains('$');
    if wild(asked.as_str()) && !wild(declared.as_str()) {
        declared.clone()
    } else {
        asked.clone().into_owned()
    }
}

impl Pending {
    pub fn key(&self) -> &str {
        self.query.key_expr().as_str()
    }

    pub fn reply<T: Serialize>(self, answer: Result<T, String>) {
        let key = self.reply_key.clone();
        let sent = match answer {
            Ok(v) => self
                .query
                .reply(key, codec::encode(&v, self.encoding))
                .encoding(encoding(self.encoding))
                .wait(),
            Err(message) => self.query.reply_err(message).wait(),
        };
        if let Err(e) = sent {
            tracing::warn!("{}: could not reply: {e}", self.query.key_expr());
        }
    }
}

/// Every reply of a query, its errors named after `asked`.
fn collect_replies(
    replies: &zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
    asked: &str,
) -> Vec<Reply> {
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        out.push(match reply.result() {
            Ok(s) => Reply {
                key: s.key_expr().to_string(),
                payload: Ok(s.payload().to_bytes().into_owned()),
                encoding: s.encoding().to_string(),
            },
            Err(e) => Reply {
                key: asked.to_string(),
                payload: Err(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
                encoding: e.encoding().to_string(),
            },
        });
    }
    out
}

/// A query on its way (see [`Bus::query_start`]).
pub struct InFlight {
    replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
    key: String,
    timeout_ms: u128,
}

impl InFlight {
    /// The first good reply decoded as `rep`, or the answerer's error, or no reply in time.
    pub fn wait<Rep: DeserializeOwned>(self, rep: WireEncoding) -> Result<Rep, BusError> {
        let mut remote = None;
        while let Ok(reply) = self.replies.recv() {
            match reply.result() {
                Ok(sample) => {
                    let got = sample.encoding().to_string();
                    let from = sample.key_expr().to_string();
                    return codec::decode(&sample.payload().to_bytes(), &got, rep)
                        .map_err(|source| BusError::Decode { key: from, source });
                }
                Err(e) => {
                    remote.get_or_insert(
                        String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
                    );
                }
            }
        }
        Err(match remote {
            Some(message) => BusError::Remote {
                key: self.key,
                message,
            },
            None => BusError::NoReply {
                key: self.key,
                timeout_ms: self.timeout_ms,
            },
        })
    }
}

/// A session over the wire contract. Cheap to clone (one session underneath).
#[derive(Clone)]
pub struct Bus {
    session: zenoh::Session,
    rejects: Arc<Rejects>,
    timeout: Duration,
}

impl Bus {
    pub fn open(config: &BusConfig) -> Result<Self, BusError> {
        let open_error = |message: String| BusError::Open {
            mode: format!("{:?}", config.mode).to_lowercase(),
            connect: config.connect.clone(),
            listen: config.listen.clone(),
            message,
        };
        let zc = config.to_zenoh().map_err(open_error)?;
        let session = zenoh::open(zc).wait().map_err(|e| {
            // A refused log-in or TLS handshake reads as "unable to connect" too.
            let hint = match config.mode {
                crate::Mode::Client => {
                    " (is the router up? a router that asks for a log-in or TLS refuses a session without the right user, password or certificates)"
                }
                crate::Mode::Peer => "",
            };
            open_error(format!("{e}{hint}"))
        })?;
        Ok(Self {
            session,
            rejects: Arc::default(),
            timeout: Duration::from_millis(config.query_timeout_ms),
        })
    }

    /// The Zenoh ids of the routers this session is connected to now.
    pub fn routers(&self) -> Vec<String> {
        self.session
            .info()
            .routers_zid()
            .wait()
            .map(|z| z.to_string())
            .collect()
    }

    /// Closes the session: its tokens disappear and its queryables stop answering at once.
    pub fn close(&self) {
        if let Err(e) = self.session.close().wait() {
            tracing::warn!("closing the Zenoh session: {e}");
        }
    }

    pub fn rejects(&self) -> Arc<Rejects> {
        self.rejects.clone()
    }

    /// This session's Zenoh id.
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// A reliable put: it waits for room rather than drop the sample (results, weights, ...).
    pub fn put<T: Serialize>(
        &self,
        key: &str,
        value: &T,
        enc: WireEncoding,
    ) -> Result<(), BusError> {
        self.session
            .put(key, codec::encode(value, enc))
            .encoding(encoding(enc))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error(key, e))
    }

    /// A put that is dropped when the network is congested, for samples the next one replaces
    /// (live poses).
    pub fn put_latest<T: Serialize>(
        &self,
        key: &str,
        value: &T,
        enc: WireEncoding,
    ) -> Result<(), BusError> {
        self.session
            .put(key, codec::encode(value, enc))
            .encoding(encoding(enc))
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| zenoh_error(key, e))
    }

    /// A put of raw bytes with any encoding string (for tools and tests that send what they like).
    pub fn put_bytes(&self, key: &str, bytes: Vec<u8>, mime: &str) -> Result<(), BusError> {
        self.session
            .put(key, bytes)
            .encoding(Encoding::from(mime.to_string()))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error(key, e))
    }

    /// Calls `handler` with every well-formed `T` put on `key` (the sample's key and the value);
    /// the rest is counted in [`Bus::rejects`].
    pub fn subscribe<T, F>(
        &self,
        key: &str,
        enc: WireEncoding,
        handler: F,
    ) -> Result<Served, BusError>
    where
        T: DeserializeOwned + 'static,
        F: Fn(&str, T) + Send + Sync + 'static,
    {
        let (declared, rejects) = (key.to_string(), self.rejects.clone());
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |sample| {
                if sample.kind() != SampleKind::Put {
                    return;
                }
                let got = sample.encoding().to_string();
                let key = sample.key_expr().as_str();
                match codec::decode::<T>(&sample.payload().to_bytes(), &got, enc) {
                    Ok(v) => handler(key, v),
                    Err(e) => rejects.count(&declared, key, &e.to_string()),
                }
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(Served(Box::new(sub)))
    }

    /// Calls `handler` with every sample put on `key` as it came: its key, Zenoh encoding and
    /// payload (recorders).
    pub fn subscribe_raw<F>(&self, key: &str, handler: F) -> Result<Served, BusError>
    where
        F: Fn(&str, &str, &[u8]) + Send + Sync + 'static,
    {
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |sample| {
                if sample.kind() == SampleKind::Put {
                    let encoding = sample.encoding().to_string();
                    handler(
                        sample.key_expr().as_str(),
                        &encoding,
                        &sample.payload().to_bytes(),
                    );
                }
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(Served(Box::new(sub)))
    }

    /// A queryable answering each well-formed `Req` with `handler`'s `Rep` (or its error as a
    /// reply error). A malformed query is counted and answered with an error naming the problem.
    pub fn serve<Req, Rep, F>(
        &self,
        key: &str,
        req: WireEncoding,
        rep: WireEncoding,
        handler: F,
    ) -> Result<Served, BusError>
    where
        Req: DeserializeOwned + 'static,
        Rep: Serialize + 'static,
        F: Fn(Req) -> Result<Rep, String> + Send + Sync + 'static,
    {
        self.serve_deferred(key, req, rep, move |request: Req, pending| {
            pending.reply(handler(request))
        })
    }

    /// Like [`Bus::serve`], but the handler gets a [`Pending`] to answer when it is ready.
    pub fn serve_deferred<Req, F>(
        &self,
        key: &str,
        req: WireEncoding,
        rep: WireEncoding,
        handler: F,
    ) -> Result<Served, BusError>
    where
        Req: DeserializeOwned + 'static,
        F: Fn(Req, Pending) + Send + Sync + 'static,
    {
        let (declared, rejects) = (key.to_string(), self.rejects.clone());
        let own_key =
            zenoh::key_expr::KeyExpr::try_from(key.to_string()).map_err(|e| zenoh_error(key, e))?;
        let q = self
            .session
            .declare_queryable(key)
            .callback(move |query: Query| {
                let key = query.key_expr().as_str().to_string();
                let decoded = match (query.payload(), query.encoding()) {
                    (Some(p), Some(e)) => codec::decode::<Req>(&p.to_bytes(), &e.to_string(), req),
                    (Some(p), None) => codec::decode::<Req>(&p.to_bytes(), "", req),
                    (None, _) => Err(DecodeError::Payload {
                        what: "request",
                        reason: "the query has no payload".into(),
                    }),
                };
                match decoded {
                    Ok(r) => {
                        let reply_key = reply_key(&own_key, query.key_expr());
                        handler(
                            r,
                            Pending {
                                query,
                                encoding: rep,
                                reply_key,
                            },
                        )
                    }
                    Err(e) => {
                        rejects.count(&declared, &key, &e.to_string());
                        let _ = query.reply_err(format!("{key}: {e}")).wait();
                    }
                }
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(Served(Box::new(q)))
    }

    /// A queryable for readers (status, metrics): no request payload; `handler` gets the query's
    /// key expression and returns JSON replies, each on its own key (None: as [`reply_key`]).
    pub fn serve_json<F>(&self, key: &str, handler: F) -> Result<Served, BusError>
    where
        F: Fn(&str) -> Vec<(Option<String>, Vec<u8>)> + Send + Sync + 'static,
    {
        let own_key =
            zenoh::key_expr::KeyExpr::try_from(key.to_string()).map_err(|e| zenoh_error(key, e))?;
        let q = self
            .session
            .declare_queryable(key)
            .callback(move |query: Query| {
                let asked = query.key_expr().clone();
                for (k, bytes) in handler(asked.as_str()) {
                    let k = k.unwrap_or_else(|| reply_key(&own_key, &asked).to_string());
                    // Zenoh refuses a reply outside the queried key expression.
                    match zenoh::key_expr::KeyExpr::try_from(k.as_str()) {
                        Ok(ke) if ke.intersects(&asked) => {}
                        _ => continue,
                    }
                    if let Err(e) = query
                        .reply(k.clone(), bytes)
                        .encoding(Encoding::APPLICATION_JSON)
                        .wait()
                    {
                        tracing::warn!("{k}: could not reply: {e}");
                    }
                }
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(Served(Box::new(q)))
    }

    /// Sends `request` to the one best-matching queryable on `key` and decodes its reply.
    pub fn query<Req, Rep>(
        &self,
        key: &str,
        request: &Req,
        req: WireEncoding,
        rep: WireEncoding,
    ) -> Result<Rep, BusError>
    where
        Req: Serialize,
        Rep: DeserializeOwned,
    {
        self.query_encoded(key, codec::encode(request, req), req, rep)
    }

    /// [`Bus::query`] again every `every` until an answer decodes: for a service that starts
    /// before what it serves exists (logging why it waits, every ten tries). None once
    /// `shutdown` is requested.
    pub fn query_until<Req, Rep>(
        &self,
        key: &str,
        request: &Req,
        (req, rep): (WireEncoding, WireEncoding),
        every: Duration,
        shutdown: &crate::Shutdown,
    ) -> Option<Rep>
    where
        Req: Serialize,
        Rep: DeserializeOwned,
    {
        let payload = codec::encode(request, req);
        for attempt in 0u64.. {
            match self.query_encoded(key, payload.clone(), req, rep) {
                Ok(r) => return Some(r),
                Err(e) if attempt % 10 == 0 => tracing::info!("waiting for {key}: {e}"),
                Err(_) => {}
            }
            if shutdown.sleep(every) {
                break;
            }
        }
        None
    }

    /// Training run `run`'s checkpoint of `stage` (`sft`, `value`), asked of its trainer until it
    /// hands it out; None once `shutdown` is requested.
    pub fn checkpoint_of(
        &self,
        run: &str,
        stage: &str,
        shutdown: &crate::Shutdown,
    ) -> Option<openvln_schemas::CheckpointFiles> {
        let key = openvln_schemas::keys::train_checkpoint(run, stage);
        tracing::info!("waiting for the {stage} checkpoint of run {run} on {key}");
        self.query_until(
            &key,
            &openvln_schemas::CheckpointRequest {},
            (WireEncoding::Cbor, WireEncoding::Cbor),
            Duration::from_millis(500),
            shutdown,
        )
    }

    /// [`Bus::query`] with a request already encoded as `req` (to send one payload again).
    pub fn query_encoded<Rep: DeserializeOwned>(
        &self,
        key: &str,
        payload: Vec<u8>,
        req: WireEncoding,
        rep: WireEncoding,
    ) -> Result<Rep, BusError> {
        self.query_start(key, payload, req)?.wait(rep)
    }

    /// Sends an encoded request without waiting: the reply is taken later with
    /// [`InFlight::wait`], so a client can have several queries on the way at once.
    pub fn query_start(
        &self,
        key: &str,
        payload: Vec<u8>,
        req: WireEncoding,
    ) -> Result<InFlight, BusError> {
        let replies = self
            .session
            .get(key)
            .payload(payload)
            .encoding(encoding(req))
            .target(QueryTarget::BestMatching)
            .consolidation(ConsolidationMode::None)
            .timeout(self.timeout)
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(InFlight {
            replies,
            key: key.to_string(),
            timeout_ms: self.timeout.as_millis(),
        })
    }

    /// Every reply to a payload-less query on `selector` (status, metrics), from every answerer.
    pub fn query_all(
        &self,
        selector: &str,
        timeout: Option<Duration>,
    ) -> Result<Vec<Reply>, BusError> {
        let replies = self
            .session
            .get(selector)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout.unwrap_or(self.timeout))
            .wait()
            .map_err(|e| zenoh_error(selector, e))?;
        Ok(collect_replies(&replies, selector))
    }

    /// A raw query that does not wait: `on_reply` gets each reply (`Ok` or the answerer's
    /// error), and `done` is dropped once the query is over (all replies in, or timed out).
    pub fn query_detached<D: Send + Sync + 'static>(
        &self,
        key: &str,
        bytes: Vec<u8>,
        mime: &str,
        timeout: Duration,
        on_reply: impl Fn(bool) + Send + Sync + 'static,
        done: D,
    ) -> Result<(), BusError> {
        self.session
            .get(key)
            .payload(bytes)
            .encoding(Encoding::from(mime.to_string()))
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .callback(move |reply| {
                let _held = &done;
                on_reply(reply.result().is_ok())
            })
            .wait()
            .map_err(|e| zenoh_error(key, e))
    }

    /// A raw query with any payload and encoding (tools and tests); returns every reply.
    pub fn query_bytes(
        &self,
        key: &str,
        bytes: Vec<u8>,
        mime: &str,
        timeout: Duration,
    ) -> Result<Vec<Reply>, BusError> {
        let replies = self
            .session
            .get(key)
            .payload(bytes)
            .encoding(Encoding::from(mime.to_string()))
            .consolidation(ConsolidationMode::None)
            .timeout(timeout)
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        Ok(collect_replies(&replies, key))
    }

    pub fn token(&self, key: &str) -> Result<zenoh::liveliness::LivelinessToken, BusError> {
        self.session
            .liveliness()
            .declare_token(key)
            .wait()
            .map_err(|e| zenoh_error(key, e))
    }

    /// The liveliness tokens alive now under `pattern`.
    pub fn alive(&self, pattern: &str, timeout: Duration) -> Result<Vec<String>, BusError> {
        let replies = self
            .session
            .liveliness()
            .get(pattern)
            .timeout(timeout)
            .wait()
            .map_err(|e| zenoh_error(pattern, e))?;
        let mut out = Vec::new();
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                out.push(s.key_expr().to_string());
            }
        }
        out.sort();
        Ok(out)
    }

    /// Calls `handler(key, alive)` when a token under `pattern` appears (true, also for those
    /// already there) or disappears (false).
    pub fn watch_alive<F>(&self, pattern: &str, handler: F) -> Result<Served, BusError>
    where
        F: Fn(&str, bool) + Send + Sync + 'static,
    {
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(pattern)
            .history(true)
            .callback(move |s| handler(s.key_expr().as_str(), s.kind() == SampleKind::Put))
            .wait()
            .map_err(|e| zenoh_error(pattern, e))?;
        Ok(Served(Box::new(sub)))
    }
}
