//! `--web ADDR`: a live view of the VCU in the browser, with an emergency stop.
//!
//! **Off the control thread.** The HTTP and WebSocket server (axum) runs on a thread of its
//! own with its own tokio runtime; the control step only ever touches a [`Publisher`]: it
//! copies its step into a latest-wins [`Snapshot`] behind a mutex it *tries* to lock (never
//! waits; busy: this step is not shown, counted as `skipped`), with vectors sized at start (no
//! allocation), and reads the e-stop flag (an atomic). Each viewer's task polls the snapshot's
//! version every 20 ms; the first to see a new version copies the snapshot under the lock and
//! serialises it after releasing it, once for all viewers; each sends it: a slow viewer sends
//! less often and skips versions, nothing else waits. The server's thread runs at nice 10.
//!
//! **The page** (`page.html`, embedded in the binary: no build step, no CDN): the track with
//! its borders and the planned line; the car's box with its heading, the reference and the
//! NMPC's prediction over the horizon, the obstacles, the occupied grid nodes and narrowed
//! borders; speed against plan; the lap table; the step's phase times against the Ts budget;
//! overruns, watchdog stops and datagram counters; the connection state, reconnecting by
//! itself. `window.racecars` holds what the page drew and its frame counter (the tests read it).
//!
//! **The emergency stop.** `POST /estop` with `{"token": "..."}` latches it: every step then
//! sends D = 0 with the steering held (the controller does not run) until `POST /release` with
//! the token, or the line `release` typed on the VCU's terminal (stdin). The token is drawn at
//! start and printed on stderr (`vcu: web view on http://ADDR/ (e-stop token T)`): no token, no
//! stop; a wrong token is refused (403) and counted. The first stop command after the latch is
//! timed from the request's arrival (`estop_latency_ms` in the report).
//!
//! Routes: `GET /` the page, `GET /ws` the stream (first a `track` message, then `state`
//! messages), `GET /state` the latest snapshot as JSON, `POST /estop`, `POST /release`.

use anyhow::{Context, Result};
use axum::extract::State;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::StatusCode;
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use racecars_control::LapRecord;
use racecars_telemetry::vcu::{TrackScene, VcuRecord};
use serde::Serialize;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const PAGE: &str = include_str!("page.html");

/// Laps the page's table shows (the first ones; the services keep 64).
pub const MAX_LAPS: usize = 64;

/// How often a viewer looks for a new snapshot.
pub const POLL: Duration = Duration::from_millis(20);

/// The counters the page shows.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Counters {
    /// Steps whose work exceeded Ts.
    pub overruns: u64,
    /// Watchdog stops (stale or lost estimates).
    pub watchdog_stops: u64,
    /// Steps that sent D = 0 (watchdog, no estimate yet, or the e-stop).
    pub stopped_steps: u64,
    /// Estimates accepted.
    pub datagrams_accepted: u64,
    /// Datagrams refused (bad, duplicate, stale, unauthenticated).
    pub datagrams_refused: u64,
    /// Commands sent to the car link.
    pub commands_sent: u64,
    /// Commands the link dropped.
    pub commands_dropped: u64,
    /// Steps with the e-stop latched.
    pub estop_steps: u64,
    /// E-stop requests refused (no or wrong token).
    pub estop_refused: u64,
    /// Steps not shown (the snapshot was being read).
    pub skipped: u64,
}

/// What the control step publishes.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// Publication number.
    pub seq: u64,
    /// The step (as recorded).
    pub record: VcuRecord,
    /// Completed laps.
    pub laps: Vec<LapRecord>,
    /// Counters.
    pub counters: Counters,
}

struct Shared {
    snap: Mutex<Snapshot>,
    version: AtomicU64,
    estop: AtomicBool,
    epoch: Instant,
    latched_ns: AtomicU64,
    refused: AtomicU64,
    token: String,
    track: String,
    /// The latest snapshot's JSON and its version: built once for all viewers.
    json: Mutex<(u64, Arc<String>)>,
}

impl Shared {
    /// The JSON of version `v` (the current one), built by the first viewer that asks.
    fn json(&self, v: u64) -> Arc<String> {
        if let Ok(c) = self.json.lock()
            && c.0 == v
        {
            return c.1.clone();
        }
        let s = self.snap.lock().unwrap_or_else(|p| p.into_inner()).clone();
        let text = Arc::new(state_json(&s, self.estop.load(Ordering::Acquire)));
        if let Ok(mut c) = self.json.lock() {
            *c = (v, text.clone());
        }
        text
    }
}

/// The control step's end: publish, read the e-stop.
pub struct Publisher {
    shared: Arc<Shared>,
    skipped: u64,
    was_latched: bool,
    latency: Option<f64>,
}

impl Publisher {
    /// Whether the e-stop is latched.
    pub fn estop(&self) -> bool {
        self.shared.estop.load(Ordering::Acquire)
    }

    /// Note that a stop command went out with the e-stop latched; the first after a latch
    /// is timed from the request's arrival. Allocates nothing.
    pub fn stop_sent(&mut self) {
        if !self.was_latched {
            let at = self.shared.latched_ns.load(Ordering::Acquire);
            let now = self.shared.epoch.elapsed().as_nanos() as u64;
            let ms = now.saturating_sub(at) as f64 * 1e-6;
            self.latency = Some(self.latency.map_or(ms, |l: f64| l.max(ms)));
            self.was_latched = true;
        }
    }

    /// The e-stop was seen released.
    pub fn released(&mut self) {
        self.was_latched = false;
    }

    /// The longest request-to-stop-command time, ms, over the latches so far.
    pub fn estop_latency_ms(&self) -> Option<f64> {
        self.latency
    }

    /// Requests refused (no or a wrong token).
    pub fn refused(&self) -> u64 {
        self.shared.refused.load(Ordering::Relaxed)
    }

    /// Steps not shown.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Fill the snapshot when it is free (never waits, allocates nothing when `fill` does
    /// not).
    pub fn publish(&mut self, fill: impl FnOnce(&mut Snapshot)) {
        match self.shared.snap.try_lock() {
            Ok(mut s) => {
                fill(&mut s);
                s.seq += 1;
                s.counters.skipped = self.skipped;
                s.counters.estop_refused = self.shared.refused.load(Ordering::Relaxed);
                drop(s);
                self.shared.version.fetch_add(1, Ordering::Release);
            }
            Err(_) => self.skipped += 1,
        }
    }
}

/// The running server.
pub struct WebView {
    /// Where it listens.
    pub addr: SocketAddr,
    /// The e-stop token.
    pub token: String,
}

/// The static part of the view.
#[derive(Debug, Clone, Serialize)]
struct TrackMessage<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    left: &'a [[f64; 2]],
    right: &'a [[f64; 2]],
    plan: &'a [[f64; 2]],
    car: CarSize,
    ts_ms: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct CarSize {
    length: f64,
    width: f64,
}

/// The page's `state` message, built from a snapshot (in the server's thread).
#[derive(Debug, Serialize)]
struct StateMessage<'a> {
    #[serde(rename = "type")]
    kind: &'static str,
    seq: u64,
    t: f64,
    car: CarView,
    driving: bool,
    estop: bool,
    v_ref: f64,
    reference: Vec<[f64; 2]>,
    predicted: Vec<[f64; 2]>,
    obstacles: Vec<[f64; 5]>,
    nodes_occupied: Vec<[f64; 2]>,
    border_left: &'a [[f64; 2]],
    border_right: &'a [[f64; 2]],
    phases: Phases,
    laps: &'a [LapRecord],
    counters: Counters,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct CarView {
    x: f64,
    y: f64,
    yaw: f64,
    vx: f64,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct Phases {
    step: f64,
    feedback: f64,
    prepare: f64,
    reference: f64,
    avoid: f64,
}

fn state_json(s: &Snapshot, estop: bool) -> String {
    let r = &s.record;
    let st = &r.step;
    let (left, right): (&[[f64; 2]], &[[f64; 2]]) = if r.has_grid {
        (
            r.grid.border_left.as_slice(),
            r.grid.border_right.as_slice(),
        )
    } else {
        (&[], &[])
    };
    let p = &st.phases_ms;
    let m = StateMessage {
        kind: "state",
        seq: s.seq,
        t: st.t_s,
        car: CarView {
            x: st.state[0],
            y: st.state[1],
            yaw: st.state[2],
            vx: st.state[3],
        },
        driving: st.driving,
        estop,
        v_ref: st.v_ref_mps,
        reference: st.reference.iter().map(|q| [q[0], q[1]]).collect(),
        predicted: st.predicted.iter().map(|q| [q[0], q[1]]).collect(),
        obstacles: st
            .obstacles
            .iter()
            .map(|o| [o.x, o.y, o.yaw, o.length, o.width])
            .collect(),
        nodes_occupied: if r.has_grid {
            r.grid
                .nodes
                .iter()
                .filter(|n| n[2] == 0.0)
                .map(|n| [n[0], n[1]])
                .collect()
        } else {
            Vec::new()
        },
        border_left: left,
        border_right: right,
        phases: Phases {
            step: p.step,
            feedback: p.feedback,
            prepare: p.prepare,
            reference: p.reference,
            avoid: p.avoid + p.plan,
        },
        laps: &s.laps,
        counters: s.counters,
    };
    serde_json::to_string(&m).unwrap_or_default()
}

fn random_token() -> String {
    (0..16)
        .map(|_| format!("{:02x}", rand::random::<u8>()))
        .collect()
}

/// Equal in time whatever the first difference (the token is a secret).
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

#[derive(serde::Deserialize)]
struct TokenBody {
    token: Option<String>,
}

async fn page() -> Html<&'static str> {
    Html(PAGE)
}

async fn state(State(sh): State<Arc<Shared>>) -> Response {
    let s = sh.snap.lock().unwrap_or_else(|p| p.into_inner()).clone();
    (
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        state_json(&s, sh.estop.load(Ordering::Acquire)),
    )
        .into_response()
}

fn check_token(sh: &Shared, body: &[u8]) -> Result<(), (StatusCode, &'static str)> {
    let token = serde_json::from_slice::<TokenBody>(body)
        .ok()
        .and_then(|b| b.token)
        .unwrap_or_default();
    if token.is_empty() || !same(&token, &sh.token) {
        sh.refused.fetch_add(1, Ordering::Relaxed);
        tracing::warn!("web view: an e-stop request with a wrong or no token, refused");
        return Err((StatusCode::FORBIDDEN, "wrong or missing token"));
    }
    Ok(())
}

async fn estop(State(sh): State<Arc<Shared>>, body: axum::body::Bytes) -> Response {
    if let Err(e) = check_token(&sh, &body) {
        return e.into_response();
    }
    if !sh.estop.load(Ordering::Acquire) {
        sh.latched_ns
            .store(sh.epoch.elapsed().as_nanos() as u64, Ordering::Release);
        sh.estop.store(true, Ordering::Release);
        tracing::warn!("web view: EMERGENCY STOP latched (D = 0, steering held) until released");
    }
    (StatusCode::OK, "stopped").into_response()
}

async fn release(State(sh): State<Arc<Shared>>, body: axum::body::Bytes) -> Response {
    if let Err(e) = check_token(&sh, &body) {
        return e.into_response();
    }
    if sh.estop.swap(false, Ordering::AcqRel) {
        tracing::info!("web view: e-stop released from the page");
    }
    (StatusCode::OK, "released").into_response()
}

async fn ws(ws: WebSocketUpgrade, State(sh): State<Arc<Shared>>) -> Response {
    ws.on_upgrade(move |socket| viewer(socket, sh))
}

async fn viewer(mut socket: WebSocket, sh: Arc<Shared>) {
    if socket
        .send(Message::Text(sh.track.clone().into()))
        .await
        .is_err()
    {
        return;
    }
    let mut seen = u64::MAX;
    let mut tick = tokio::time::interval(POLL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tick.tick().await;
        let v = sh.version.load(Ordering::Acquire);
        if v == seen {
            continue;
        }
        seen = v;
        let text = sh.json(v);
        if socket
            .send(Message::Text(text.as_str().to_owned().into()))
            .await
            .is_err()
        {
            return;
        }
    }
}

/// Start the server on `addr` (bound before this returns, so a bad address is an error here)
/// with the track drawn from `track`; the publisher for the control step (`make` sizes the
/// snapshot's record as the step's).
pub fn start(
    addr: SocketAddr,
    track: &TrackScene,
    car: [f64; 2],
    ts_s: f64,
    make: impl Fn() -> VcuRecord,
) -> Result<(WebView, Publisher)> {
    let listener =
        std::net::TcpListener::bind(addr).with_context(|| format!("--web {addr}: binding"))?;
    listener.set_nonblocking(true)?;
    let local = listener.local_addr()?;
    let track_json = serde_json::to_string(&TrackMessage {
        kind: "track",
        left: &track.left,
        right: &track.right,
        plan: &track.plan,
        car: CarSize {
            length: car[0],
            width: car[1],
        },
        ts_ms: ts_s * 1e3,
    })?;
    let token = random_token();
    let shared = Arc::new(Shared {
        snap: Mutex::new(Snapshot {
            seq: 0,
            record: make(),
            laps: Vec::with_capacity(MAX_LAPS),
            counters: Counters::default(),
        }),
        version: AtomicU64::new(0),
        estop: AtomicBool::new(false),
        epoch: Instant::now(),
        latched_ns: AtomicU64::new(0),
        refused: AtomicU64::new(0),
        token: token.clone(),
        track: track_json,
        json: Mutex::new((u64::MAX, Arc::new(String::new()))),
    });
    let app = axum::Router::new()
        .route("/", get(page))
        .route("/ws", get(ws))
        .route("/state", get(state))
        .route("/estop", post(estop))
        .route("/release", post(release))
        .with_state(shared.clone());
    std::thread::Builder::new()
        .name("web view".into())
        .spawn(move || {
            // Below the control thread and the simulator when cores are short (nice 10); the
            // e-stop's handler needs microseconds of it.
            // SAFETY: setpriority on this thread's id; no memory is passed.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                let _ = libc::setpriority(libc::PRIO_PROCESS, tid, 10);
            }
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    tracing::error!("web view: no runtime: {e}");
                    return;
                }
            };
            rt.block_on(async move {
                match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => {
                        if let Err(e) = axum::serve(l, app).await {
                            tracing::error!("web view: {e}");
                        }
                    }
                    Err(e) => tracing::error!("web view: {e}"),
                }
            });
        })
        .context("starting the web view's thread")?;
    // Released at the terminal: the line `release` on stdin.
    let sh = shared.clone();
    let _ = std::thread::Builder::new()
        .name("web view stdin".into())
        .spawn(move || {
            let stdin = std::io::stdin();
            let mut line = String::new();
            while stdin.read_line(&mut line).is_ok_and(|n| n > 0) {
                if line.trim() == "release" && sh.estop.swap(false, Ordering::AcqRel) {
                    tracing::info!("web view: e-stop released at the terminal");
                }
                line.clear();
            }
        });
    Ok((
        WebView { addr: local, token },
        Publisher {
            shared,
            skipped: 0,
            was_latched: false,
            latency: None,
        },
    ))
}

/// Counters from the service's figures.
#[allow(clippy::too_many_arguments)]
pub fn counters(
    overruns: u64,
    watchdog_stops: u64,
    stopped_steps: u64,
    accepted: u64,
    refused: u64,
    sent: u64,
    dropped: u64,
    estop_steps: u64,
) -> Counters {
    Counters {
        overruns,
        watchdog_stops,
        stopped_steps,
        datagrams_accepted: accepted,
        datagrams_refused: refused,
        commands_sent: sent,
        commands_dropped: dropped,
        estop_steps,
        estop_refused: 0,
        skipped: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> TrackScene {
        TrackScene {
            left: vec![[0.0, 1.0], [1.0, 1.0]],
            right: vec![[0.0, 0.0], [1.0, 0.0]],
            centre: vec![[0.0, 0.5], [1.0, 0.5]],
            plan: vec![[0.0, 0.5], [1.0, 0.5]],
        }
    }

    fn record() -> VcuRecord {
        VcuRecord::with_capacity(41, 16, 560, 40)
    }

    #[test]
    fn the_token_compare_needs_the_whole_token() {
        assert!(same("abc123", "abc123"));
        assert!(!same("abc123", "abc124"));
        assert!(!same("abc12", "abc123"));
        assert!(!same("", "abc123"));
        assert_eq!(random_token().len(), 32);
        assert_ne!(random_token(), random_token());
    }

    #[test]
    fn publishing_allocates_nothing_and_a_busy_snapshot_is_skipped_not_waited_for() {
        let (view, mut p) = start(
            "127.0.0.1:0".parse().unwrap(),
            &scene(),
            [0.1, 0.05],
            0.01,
            record,
        )
        .unwrap();
        let mut step = record();
        for k in 0..41 {
            step.step.reference.push([k as f64, 0.0, 0.0, 1.0]);
            step.step.predicted.push([k as f64, 0.1, 0.0, 1.0]);
        }
        step.has_grid = true;
        step.grid
            .nodes
            .extend((0..560).map(|k| [k as f64, 0.0, 0.0]));
        let laps = [LapRecord {
            time_s: 3.6,
            err_mean_m: 0.001,
            err_max_m: 0.004,
        }];
        let (n, ()) = racecars_testkit::allocations(|| {
            for _ in 0..100 {
                p.publish(|s| {
                    s.record.copy_from(&step);
                    s.laps.clear();
                    s.laps.extend_from_slice(&laps);
                });
            }
        });
        assert_eq!(n, 0, "publishing allocated");
        // Held by a reader: the step skips, it does not wait.
        let shared = p.shared.clone();
        let guard = shared.snap.lock().unwrap();
        let t = Instant::now();
        p.publish(|_| unreachable!("the snapshot is held"));
        assert!(t.elapsed() < Duration::from_millis(5));
        drop(guard);
        assert_eq!(p.skipped(), 1);
        // What a viewer gets: the step's lines and the lap.
        let (status, body) = http(&view.addr.to_string(), "GET", "/state", "");
        assert_eq!(status, 200);
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["seq"], 100);
        assert_eq!(v["reference"].as_array().unwrap().len(), 41);
        assert_eq!(v["nodes_occupied"].as_array().unwrap().len(), 560);
        assert_eq!(v["laps"][0]["time_s"], 3.6);
    }

    #[test]
    fn the_stop_needs_the_token_and_latches_until_released() {
        let (view, mut p) = start(
            "127.0.0.1:0".parse().unwrap(),
            &scene(),
            [0.1, 0.05],
            0.01,
            record,
        )
        .unwrap();
        let a = view.addr.to_string();
        assert_eq!(http(&a, "POST", "/estop", "{}").0, 403);
        assert_eq!(http(&a, "POST", "/estop", r#"{"token":"wrong"}"#).0, 403);
        assert!(!p.estop());
        assert_eq!(p.refused(), 2);
        let body = format!(r#"{{"token":"{}"}}"#, view.token);
        assert_eq!(http(&a, "POST", "/estop", &body).0, 200);
        assert!(p.estop());
        p.stop_sent();
        assert!(
            p.estop_latency_ms()
                .is_some_and(|l| (0.0..1000.0).contains(&l))
        );
        // Latched: still on a step later.
        assert!(p.estop());
        assert_eq!(http(&a, "POST", "/release", r#"{"token":"x"}"#).0, 403);
        assert!(p.estop());
        assert_eq!(http(&a, "POST", "/release", &body).0, 200);
        assert!(!p.estop());
        // The page is served.
        let (status, page) = http(&a, "GET", "/", "");
        assert_eq!(status, 200);
        assert!(page.contains("window.racecars") && page.contains("/estop"));
    }

    /// A blocking HTTP/1.1 request: status and body.
    fn http(addr: &str, method: &str, path: &str, body: &str) -> (u16, String) {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        write!(
            s,
            "{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        let status = out.split_whitespace().nth(1).unwrap().parse().unwrap();
        let body = out.split("\r\n\r\n").nth(1).unwrap_or("").to_string();
        (status, body)
    }
}
