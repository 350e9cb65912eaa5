//! The Zenoh endpoint: a publisher on one key expression and a subscriber on another, over a
//! session that several endpoints share.
//!
//! # How a datagram travels
//!
//! [`Transport::send`] puts the datagram's bytes, unchanged, on the endpoint's publish key
//! (express: no batching, for latency; congestion control "drop": a congested link loses the
//! put rather than blocking the sender, as a full UDP buffer would). Every put carries the
//! sender's endpoint id ([`ReplyTo`], 8 bytes big-endian) as its attachment.
//!
//! The subscriber's callback, on one of zenoh's own threads, copies the payload into the
//! endpoint's bounded queue and wakes whoever waits ([`Transport::recv_timeout`] or the task
//! of [`Transport::poll_readable`]). When the queue is full the *oldest* datagram is dropped
//! and counted ([`ZenohEndpoint::overflowed`]): a service wants the freshest estimate or
//! command, and what it already took from the queue is never touched. A put without an
//! endpoint id (not made by this crate) cannot be answered and is dropped and counted too
//! ([`ZenohEndpoint::foreign`]). [`Transport::dropped`] is the sum.
//!
//! # Replies
//!
//! Every endpoint also subscribes to its own reply key, `<prefix>/<track>/reply/<id>`
//! ([`Keys::reply`]), into the same queue. [`Transport::reply`] puts to the reply key of the
//! id a received datagram named: the protocol's challenges reach the endpoint that sent the
//! refused datagram, and only it.
//!
//! # Several endpoints, one session
//!
//! A [`ZenohSession`] is opened once per process and declares any number of endpoints, each
//! with its own queue and id: the simulator with N cars declares one endpoint per car (each
//! subscribed to its car's command key), so the endpoint a command came from says which car
//! it is for, exactly as with one UDP socket per car.
//!
//! # Threads and runtimes
//!
//! zenoh runs its own tokio runtimes on its own threads (network IO, the subscriber
//! callbacks); the caller's runtime, if any, is not used. zenoh's blocking calls
//! (opening, declaring, closing) refuse to run inside a current-thread tokio runtime, so this
//! module runs them on a short-lived helper thread when the caller is inside a runtime: an
//! endpoint can be made, used and dropped from the VCU's current-thread loop.
//!
//! # Allocation
//!
//! Receiving allocates nothing on the caller's thread (the callback copies into buffers the
//! queue reuses, on zenoh's thread). Sending does: zenoh copies the payload into a buffer of
//! its own (2 allocations per put on the sender's thread with zenoh 1.10, see
//! `tests/alloc.rs`), unlike UDP, which allocates nothing either way.

use std::collections::VecDeque;
use std::fmt;
use std::io;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::{Keys, Peer, ReplyTo, Transport, ZenohConfig};

/// Run `f` where zenoh's blocking calls may run: on this thread if it is not inside a tokio
/// runtime, else on a helper thread (zenoh panics if blocked on inside a current-thread one).
fn off_runtime<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if tokio::runtime::Handle::try_current().is_err() {
        return f();
    }
    std::thread::scope(|s| match s.spawn(f).join() {
        Ok(r) => r,
        Err(panic) => std::panic::resume_unwind(panic),
    })
}

/// A zenoh session whose drop (which closes it when it is the last clone, blocking on zenoh's
/// runtime) happens off a current-thread tokio runtime.
struct SessionHandle(Option<zenoh::Session>);

impl SessionHandle {
    fn get(&self) -> &zenoh::Session {
        self.0.as_ref().expect("taken only by drop")
    }
}

impl Clone for SessionHandle {
    fn clone(&self) -> Self {
        SessionHandle(self.0.clone())
    }
}

impl Drop for SessionHandle {
    fn drop(&mut self) {
        if let Some(s) = self.0.take() {
            off_runtime(move || drop(s));
        }
    }
}

fn invalid(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// `s` as a JSON5 string literal.
fn json_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The zenoh configuration for `cfg`; errors name the key and the value.
fn zenoh_config(cfg: &ZenohConfig) -> io::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, what: &str, json: String| {
        c.insert_json5(key, &json)
            .map_err(|e| invalid(format!("zenoh config `{what}` = {json}: {e}")))
    };
    set(&mut c, "mode", "mode", json_string(cfg.mode.as_str()))?;
    for (what, key, list) in [
        ("connect", "connect/endpoints", &cfg.connect),
        ("listen", "listen/endpoints", &cfg.listen),
    ] {
        // One at a time first, so that an error names the endpoint at fault.
        for e in list {
            set(&mut c, key, what, format!("[{}]", json_string(e)))?;
        }
        if !list.is_empty() {
            let all: Vec<String> = list.iter().map(|e| json_string(e)).collect();
            set(&mut c, key, what, format!("[{}]", all.join(",")))?;
        }
    }
    set(
        &mut c,
        "scouting/multicast/enabled",
        "multicast_scouting",
        cfg.multicast_scouting.to_string(),
    )?;
    Ok(c)
}

/// A Zenoh session, opened once per process, from which endpoints are declared. Cloning it
/// is cheap and shares the session; it closes when the last clone and endpoint are dropped.
#[derive(Clone)]
pub struct ZenohSession {
    session: SessionHandle,
    prefix: String,
    queue: usize,
}

impl fmt::Debug for ZenohSession {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ZenohSession")
            .field("zid", &self.session.get().zid())
            .field("prefix", &self.prefix)
            .field("queue", &self.queue)
            .finish()
    }
}

impl ZenohSession {
    /// Open a session as `cfg` says. Errors name the configuration key at fault, or the
    /// mode and endpoints of a session that could not open (a client whose router is down).
    pub fn open(cfg: &ZenohConfig) -> io::Result<Self> {
        if cfg.queue == 0 {
            return Err(invalid(
                "zenoh config `queue` = 0: an endpoint must queue at least one datagram".into(),
            ));
        }
        // Validates the prefix (with any track) before anything is opened.
        Keys::new(&cfg.prefix, "t").map_err(|e| invalid(format!("zenoh config `prefix`: {e}")))?;
        let zcfg = zenoh_config(cfg)?;
        let session = off_runtime(|| zenoh::open(zcfg).wait()).map_err(|e| {
            io::Error::other(format!(
                "opening the Zenoh session (mode {}, connect {:?}, listen {:?}): {e}",
                cfg.mode.as_str(),
                cfg.connect,
                cfg.listen
            ))
        })?;
        Ok(ZenohSession {
            session: SessionHandle(Some(session)),
            prefix: cfg.prefix.clone(),
            queue: cfg.queue,
        })
    }

    /// The key expressions of `track` under this session's prefix; refuses a track name
    /// that is not one key chunk.
    pub fn keys(&self, track: &str) -> Result<Keys, crate::KeyError> {
        Keys::new(&self.prefix, track)
    }

    /// Declare an endpoint of `track`'s keys (from [`ZenohSession::keys`]) that puts on
    /// `publish` (if any) and receives what is put on `subscribe` (if any), plus the replies
    /// to its own reply key. For example, a VCU of car 2: `publish = keys.command(2)`,
    /// `subscribe = keys.estimates()`; the simulator's endpoint for car 2: `publish = None`
    /// (or its estimates), `subscribe = keys.command(2)`.
    pub fn endpoint(
        &self,
        keys: &Keys,
        publish: Option<&str>,
        subscribe: Option<&str>,
    ) -> io::Result<ZenohEndpoint> {
        let id = ReplyTo(rand::random::<u64>());
        let reply_key = keys.reply(id);
        let shared = Arc::new(Shared {
            inner: Mutex::new(Inner {
                queue: VecDeque::with_capacity(self.queue),
                spare: Vec::with_capacity(self.queue),
                waker: None,
            }),
            arrived: Condvar::new(),
            capacity: self.queue,
            overflowed: AtomicU64::new(0),
            foreign: AtomicU64::new(0),
            received: AtomicU64::new(0),
        });
        let session = self.session.get();
        let declared = off_runtime(|| -> io::Result<_> {
            let publisher = match publish {
                Some(key) => Some(
                    session
                        .declare_publisher(key.to_string())
                        .express(true)
                        .congestion_control(CongestionControl::Drop)
                        .wait()
                        .map_err(|e| invalid(format!("Zenoh publisher on {key:?}: {e}")))?,
                ),
                None => None,
            };
            let mut subscribers = Vec::new();
            for key in subscribe.into_iter().chain([reply_key.as_str()]) {
                let shared = shared.clone();
                let sub = session
                    .declare_subscriber(key.to_string())
                    .callback(move |sample: Sample| shared.deliver(&sample, id))
                    .wait()
                    .map_err(|e| invalid(format!("Zenoh subscriber on {key:?}: {e}")))?;
                subscribers.push(sub);
            }
            Ok((publisher, subscribers))
        })?;
        let (publisher, subscribers) = declared;
        Ok(ZenohEndpoint {
            session: self.session.clone(),
            keys: keys.clone(),
            id,
            attachment: ZBytes::from(id.0.to_be_bytes().to_vec()),
            publish: publish.map(str::to_string),
            subscribe: subscribe.map(str::to_string),
            publisher,
            subscribers,
            shared,
        })
    }

    /// The zenoh session, for what this crate does not wrap.
    pub fn session(&self) -> &zenoh::Session {
        self.session.get()
    }

    /// Close the session now (endpoints declared from it stop working), rather than when
    /// the last clone is dropped.
    pub fn close(&self) -> io::Result<()> {
        off_runtime(|| self.session.get().close().wait())
            .map_err(|e| io::Error::other(format!("closing the Zenoh session: {e}")))
    }
}

/// What the subscriber callbacks and the receiving side share.
struct Shared {
    inner: Mutex<Inner>,
    /// Signalled per queued datagram, for `recv_timeout`.
    arrived: Condvar,
    capacity: usize,
    overflowed: AtomicU64,
    foreign: AtomicU64,
    received: AtomicU64,
}

struct Inner {
    /// Received datagrams and their senders, oldest first; at most `capacity`.
    queue: VecDeque<(Vec<u8>, ReplyTo)>,
    /// Buffers of datagrams taken or dropped, reused by the callback.
    spare: Vec<Vec<u8>>,
    /// The task of the latest `poll_readable` that returned `Pending`.
    waker: Option<Waker>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves the queue consistent (pushes and pops only).
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The subscriber callback: queue the sample's payload, dropping the oldest if full.
    fn deliver(&self, sample: &Sample, own: ReplyTo) {
        let from = sample.attachment().and_then(|a| {
            let bytes = a.to_bytes();
            <[u8; 8]>::try_from(&bytes[..])
                .ok()
                .map(|b| ReplyTo(u64::from_be_bytes(b)))
        });
        let Some(from) = from else {
            self.foreign.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if from == own {
            // Our own put, looped back by a session that also subscribes to its key.
            return;
        }
        let waker = {
            let mut g = self.lock();
            let mut buf = g.spare.pop().unwrap_or_default();
            buf.clear();
            for slice in sample.payload().slices() {
                buf.extend_from_slice(slice);
            }
            if g.queue.len() >= self.capacity {
                if let Some((old, _)) = g.queue.pop_front() {
                    g.spare.push(old);
                }
                self.overflowed.fetch_add(1, Ordering::Relaxed);
            }
            g.queue.push_back((buf, from));
            self.received.fetch_add(1, Ordering::Relaxed);
            g.waker.take()
        };
        self.arrived.notify_one();
        if let Some(w) = waker {
            w.wake();
        }
    }

    /// Take the oldest queued datagram into `buf` (truncated to it, as UDP does).
    fn take(&self, g: &mut Inner, buf: &mut [u8]) -> Option<(usize, Peer)> {
        let (data, from) = g.queue.pop_front()?;
        let n = data.len().min(buf.len());
        buf[..n].copy_from_slice(&data[..n]);
        if g.spare.len() < self.capacity {
            g.spare.push(data);
        }
        Some((n, Peer::Zenoh(from)))
    }
}

/// A Zenoh endpoint, declared from a [`ZenohSession`]: puts on its publish key, receives what
/// is put on its subscribe key and its reply key. See the module documentation for the
/// queue, the replies and the threads.
pub struct ZenohEndpoint {
    session: SessionHandle,
    keys: Keys,
    id: ReplyTo,
    /// The id, 8 bytes big-endian, made once: a clone is a reference count, not a copy.
    attachment: ZBytes,
    publish: Option<String>,
    subscribe: Option<String>,
    publisher: Option<Publisher<'static>>,
    /// The data subscription (if any) and the reply subscription; undeclared on drop.
    subscribers: Vec<Subscriber<()>>,
    shared: Arc<Shared>,
}

impl fmt::Debug for ZenohEndpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ZenohEndpoint")
            .field("id", &self.id)
            .field("publish", &self.publish)
            .field("subscribe", &self.subscribe)
            .finish()
    }
}

impl ZenohEndpoint {
    /// This endpoint's id: its puts name it, and its reply key ends with it.
    pub fn id(&self) -> ReplyTo {
        self.id
    }

    /// The key expression [`Transport::send`] puts on, if any.
    pub fn publish_key(&self) -> Option<&str> {
        self.publish.as_deref()
    }

    /// The key expression received from, if any (besides the reply key).
    pub fn subscribe_key(&self) -> Option<&str> {
        self.subscribe.as_deref()
    }

    /// The key expression replies to this endpoint are put on.
    pub fn reply_key(&self) -> String {
        self.keys.reply(self.id)
    }

    /// Whether a subscriber anywhere matches the publish key (false without one): zenoh
    /// learns of remote subscribers some time after the sessions connect, and a put made
    /// before that reaches nobody. A sender that must not lose its first datagrams (a test,
    /// a benchmark) waits for this; a service just goes on publishing.
    pub fn has_subscribers(&self) -> io::Result<bool> {
        let Some(publisher) = &self.publisher else {
            return Ok(false);
        };
        // Blocks on zenoh's runtime (which a current-thread runtime must not do).
        off_runtime(|| publisher.matching_status().wait())
            .map(|m| m.matching())
            .map_err(|e| {
                io::Error::other(format!(
                    "Zenoh endpoint {}: matching status of {:?}: {e}",
                    self.id,
                    publisher.key_expr().as_str()
                ))
            })
    }

    /// Datagrams queued since the endpoint was made (including those dropped later).
    pub fn received(&self) -> u64 {
        self.shared.received.load(Ordering::Relaxed)
    }

    /// Datagrams dropped because the queue was full (the oldest one each time).
    pub fn overflowed(&self) -> u64 {
        self.shared.overflowed.load(Ordering::Relaxed)
    }

    /// Puts dropped because they named no endpoint id (not made by this crate: nobody to
    /// answer).
    pub fn foreign(&self) -> u64 {
        self.shared.foreign.load(Ordering::Relaxed)
    }

    /// Datagrams waiting in the queue.
    pub fn queued(&self) -> usize {
        self.shared.lock().queue.len()
    }
}

impl Transport for ZenohEndpoint {
    fn send(&self, datagram: &[u8]) -> io::Result<()> {
        let Some(publisher) = &self.publisher else {
            return Err(io::Error::new(
                io::ErrorKind::NotConnected,
                format!(
                    "Zenoh endpoint {} has no publish key (a receive-only endpoint): nothing \
                     to send to",
                    self.id
                ),
            ));
        };
        publisher
            .put(datagram)
            .attachment(self.attachment.clone())
            .wait()
            .map_err(|e| {
                io::Error::other(format!(
                    "Zenoh endpoint {}: put on {:?}: {e}",
                    self.id,
                    publisher.key_expr().as_str()
                ))
            })
    }

    fn reply(&self, to: &Peer, datagram: &[u8]) -> io::Result<()> {
        let Peer::Zenoh(to) = to else {
            return Err(invalid(format!(
                "Zenoh endpoint {} cannot reply to {to}: not a Zenoh endpoint",
                self.id
            )));
        };
        let key = self.keys.reply(*to);
        self.session
            .get()
            .put(&key, datagram)
            .attachment(self.attachment.clone())
            .express(true)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| {
                io::Error::other(format!("Zenoh endpoint {}: reply on {key:?}: {e}", self.id))
            })
    }

    fn try_recv(&self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>> {
        let mut g = self.shared.lock();
        Ok(self.shared.take(&mut g, buf))
    }

    fn recv_timeout(&self, buf: &mut [u8], timeout: Duration) -> io::Result<Option<(usize, Peer)>> {
        let deadline = Instant::now().checked_add(timeout);
        let mut g = self.shared.lock();
        loop {
            if let Some(got) = self.shared.take(&mut g, buf) {
                return Ok(Some(got));
            }
            let left = match deadline {
                Some(d) => d.saturating_duration_since(Instant::now()),
                None => timeout,
            };
            if left.is_zero() {
                return Ok(None);
            }
            g = self
                .shared
                .arrived
                .wait_timeout(g, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn poll_readable(&self, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let mut g = self.shared.lock();
        if !g.queue.is_empty() {
            return Poll::Ready(Ok(()));
        }
        match &mut g.waker {
            Some(w) if w.will_wake(cx.waker()) => {}
            slot => *slot = Some(cx.waker().clone()),
        }
        Poll::Pending
    }

    fn dropped(&self) -> u64 {
        self.overflowed() + self.foreign()
    }
}

impl Drop for ZenohEndpoint {
    fn drop(&mut self) {
        // Undeclaring blocks on zenoh's runtime: keep it off a current-thread runtime.
        let publisher = self.publisher.take();
        let subscribers = std::mem::take(&mut self.subscribers);
        off_runtime(move || {
            if let Some(p) = publisher {
                let _ = p.undeclare().wait();
            }
            for s in subscribers {
                let _ = s.undeclare().wait();
            }
        });
    }
}
