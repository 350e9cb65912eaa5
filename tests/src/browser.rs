//! The web view in a real browser: headless Chromium driven over W3C WebDriver
//! (Debian's `chromium` and `chromium-driver`), against `vcu simulate --web` and `vcu run
//! --web` with `racecars-sim` as processes. `scripts/browser` runs it (the `racecars-browser`
//! binary); CI runs the bounded version through `tests/tests/browser.rs`.
//!
//! What is checked, each a row of the report:
//! - the page loads and its stream connects;
//! - the car's drawn position follows the VCU's estimate (the page's own record of what it
//!   drew against `/state`), and moves;
//! - the lap table gains a row after a lap; the phase chart keeps receiving samples;
//! - the page draws at >= 30 frames/s (its own frame counter);
//! - a dropped connection is shown, and recovered when the VCU is back on the same address;
//! - the stop button without the token (a wrong one) changes nothing and is refused (403);
//! - with the token, the simulator's log shows D = 0 within 50 ms of the click, and stays at
//!   0 until the release; released, the car drives again;
//! - with `loop_s > 0`: the step p99 of `vcu run` with two WebSocket viewers connected against
//!   the same run without (the goal: within 5 %).

use crate::http::{Viewer, WebDriver, request};
use crate::{Service, write_vcu_config};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One check.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    /// What.
    pub name: &'static str,
    /// Passed.
    pub ok: bool,
    /// The figures behind it.
    pub detail: String,
}

/// The loop's step p99 with and without viewers.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LoopImpact {
    /// Seconds per run.
    pub seconds: f64,
    /// Step p99 without the web view, ms.
    pub plain_p99_ms: f64,
    /// Step p99 with the web view and two viewers, ms.
    pub viewers_p99_ms: f64,
    /// viewers / plain.
    pub ratio: f64,
    /// Messages each viewer received per second.
    pub viewer_rate_hz: Vec<f64>,
}

/// The suite's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// The checks, in order.
    pub checks: Vec<Check>,
    /// The page's frame rate, frames/s.
    pub fps: f64,
    /// Click to D = 0 in the simulator's log, ms.
    pub estop_latency_ms: Option<f64>,
    /// The VCU's own request-to-stop-command time, ms.
    pub vcu_estop_latency_ms: Option<f64>,
    /// Where the screenshot went.
    pub screenshot: Option<String>,
    /// With `loop_s > 0`.
    pub loop_impact: Option<LoopImpact>,
}

impl Report {
    /// The report of a suite that could not start (its failed check says why).
    fn not_started(checks: Vec<Check>) -> Report {
        Report {
            checks,
            fps: 0.0,
            estop_latency_ms: None,
            vcu_estop_latency_ms: None,
            screenshot: None,
            loop_impact: None,
        }
    }

    /// Every check passed.
    pub fn ok(&self) -> bool {
        !self.checks.is_empty() && self.checks.iter().all(|c| c.ok)
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// chromedriver on a free port; killed when dropped.
struct Driver {
    child: std::process::Child,
    addr: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn which(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    names.iter().find_map(|n| {
        std::env::split_paths(&path)
            .map(|d| d.join(n))
            .find(|p| p.is_file())
    })
}

fn start_driver() -> Result<Driver, String> {
    let exe = which(&["chromedriver"]).ok_or(
        "chromedriver not found: install Debian's chromium and chromium-driver (scripts/browser does)",
    )?;
    let port = free_port();
    let child = std::process::Command::new(exe)
        .arg(format!("--port={port}"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .map_err(|e| format!("starting chromedriver: {e}"))?;
    let addr = format!("127.0.0.1:{port}");
    let until = Instant::now() + Duration::from_secs(20);
    while Instant::now() < until {
        if request(&addr, "GET", "/status", None).is_ok_and(|(s, _)| s == 200) {
            return Ok(Driver { child, addr });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Err("chromedriver did not answer /status in 20 s".into())
}

/// The address and token a `--web` service printed.
pub fn web_of(s: &Service) -> (String, String) {
    let rest = s.wait_for_stderr("web view on http://", Duration::from_secs(90));
    let addr = rest.split('/').next().unwrap_or_default().to_string();
    let token = rest
        .split("token ")
        .nth(1)
        .and_then(|t| t.split(')').next())
        .unwrap_or_default()
        .to_string();
    (addr, token)
}

fn poll<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let until = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn page(wd: &WebDriver) -> serde_json::Value {
    wd.eval("return window.racecars;").unwrap_or_default()
}

fn state(addr: &str) -> serde_json::Value {
    request(addr, "GET", "/state", None)
        .ok()
        .and_then(|(_, b)| serde_json::from_str(&b).ok())
        .unwrap_or_default()
}

struct Suite {
    checks: Vec<Check>,
}

impl Suite {
    fn check(&mut self, name: &'static str, ok: bool, detail: String) {
        eprintln!("  {} {name}: {detail}", if ok { "ok  " } else { "FAIL" });
        self.checks.push(Check { name, ok, detail });
    }
}

fn simulate(port: u16) -> Service {
    let web = format!("127.0.0.1:{port}");
    Service::start(
        "vcu",
        &[
            "simulate", "--preset", "race", "--laps", "6", "--web", &web, "--json",
        ],
    )
}

/// Part A: `vcu simulate --web`: loads, follows, laps, phases, frame rate, a dropped
/// connection; the screenshot.
fn simulate_part(s: &mut Suite, wd: &WebDriver, out: &Path) -> (f64, Option<String>) {
    let port = free_port();
    let mut vcu = simulate(port);
    let (addr, _) = web_of(&vcu);
    let _ = wd.goto(&format!("http://{addr}/"));
    let connected = poll(Duration::from_secs(20), || {
        let p = page(wd);
        (p["connected"] == true && p["messages"].as_u64().unwrap_or(0) >= 3).then_some(p)
    });
    s.check(
        "page loads and connects",
        connected.is_some(),
        format!("{}", connected.clone().unwrap_or_default()),
    );
    // Follows: what the page drew against the service's latest, a few times. Both carry the
    // snapshot's number (one per 10 ms step), so the page's lag is known: it must be under
    // 150 ms, and the gap no more than the car can travel in that lag at 3.6 m/s (the ORCA
    // car's top speed at `race`) plus 1 cm. The service's number is read after the page's, so
    // the lag measured includes the WebDriver round trip, which on a loaded 2-core machine can
    // reach 100 ms on its own: a sample counts only when the service moved at most 5 steps
    // between a read just before the page's and the one just after (the page's lag known to
    // 50 ms, the strict bound used), retried up to 10 times; a sample never bracketed that
    // tightly is missing, and a missing sample fails the check.
    let (mut worst_lag, mut worst_excess) = (0i64, f64::NEG_INFINITY);
    let mut first: Option<(f64, f64)> = None;
    let mut moved: f64 = 0.0;
    let (mut samples, mut widest) = (0, 0i64);
    for _ in 0..10 {
        for _try in 0..10 {
            let before = state(&addr)["seq"].as_i64();
            let d = page(wd)["drawn"].clone();
            let st = state(&addr);
            let (Some(b), Some(dx), Some(dy), Some(ds), Some(sx), Some(sy), Some(ss)) = (
                before,
                d["x"].as_f64(),
                d["y"].as_f64(),
                d["seq"].as_i64(),
                st["car"]["x"].as_f64(),
                st["car"]["y"].as_f64(),
                st["seq"].as_i64(),
            ) else {
                continue;
            };
            if ss - b > 5 {
                widest = widest.max(ss - b);
                continue;
            }
            let lag = ss - ds;
            let allowed = 3.6 * lag.max(0) as f64 * 0.01 + 0.01;
            worst_lag = worst_lag.max(lag);
            worst_excess = worst_excess.max((dx - sx).hypot(dy - sy) - allowed);
            let f = *first.get_or_insert((dx, dy));
            moved = moved.max((dx - f.0).hypot(dy - f.1));
            samples += 1;
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    s.check(
        "the drawn car follows the estimate",
        samples == 10 && worst_lag < 15 && worst_excess <= 0.0 && moved > 0.2,
        format!(
            "{samples} samples; page behind the service by at most {worst_lag} steps; gap \
             beyond what the lag allows {:.3} m (<= 0 passes); moved {moved:.2} m in 1 s; \
             widest bracket retried {widest} steps",
            worst_excess
        ),
    );
    // A viewer that never reads (its socket buffers fill): it must slow nobody else.
    let stalled = crate::http::stalled_viewer(&addr, "/ws");
    std::thread::sleep(Duration::from_secs(2));
    let before = page(wd)["phaseSamples"].as_u64().unwrap_or(0);
    std::thread::sleep(Duration::from_secs(1));
    let after = page(wd)["phaseSamples"].as_u64().unwrap_or(0);
    s.check(
        "the phase chart updates, a stalled viewer beside it",
        stalled.is_ok() && after >= before + 25,
        format!(
            "{} samples in 1 s; stalled viewer connected: {}",
            after.saturating_sub(before),
            stalled.is_ok()
        ),
    );
    drop(stalled);
    let rows = poll(Duration::from_secs(20), || {
        let n = wd
            .eval("return document.querySelectorAll('#laps tr').length;")
            .ok()?
            .as_u64()?;
        (n >= 2).then_some(n)
    });
    s.check(
        "the lap table gains a row after a lap",
        rows.is_some(),
        format!("{} rows (header included)", rows.unwrap_or(0)),
    );
    let fps = page(wd)["fps"].as_f64().unwrap_or(0.0);
    s.check(
        "the page renders at >= 30 frames/s",
        fps >= 30.0,
        format!("{fps:.1} frames/s (the page's own counter)"),
    );
    let shot = wd.screenshot().ok().and_then(|png| {
        let p = out.join("web_view.png");
        std::fs::create_dir_all(out).ok()?;
        std::fs::write(&p, png).ok()?;
        Some(p.display().to_string())
    });
    // Drop the connection: the VCU goes away, the page says so; back on the same port, the
    // page reconnects by itself.
    vcu.kill();
    let down = poll(Duration::from_secs(5), || {
        let p = page(wd);
        let text = wd
            .eval("return document.getElementById('conn').textContent;")
            .ok()?;
        (p["connected"] == false && text.as_str()?.contains("disconnected")).then_some(text)
    });
    s.check(
        "a dropped connection is shown",
        down.is_some(),
        format!("{}", down.unwrap_or_default()),
    );
    let seen = page(wd)["messages"].as_u64().unwrap_or(0);
    let vcu2 = simulate(port);
    let _ = web_of(&vcu2);
    let up = poll(Duration::from_secs(30), || {
        let p = page(wd);
        (p["connected"] == true && p["messages"].as_u64().unwrap_or(0) > seen + 3).then_some(p)
    });
    s.check(
        "it reconnects by itself",
        up.is_some(),
        format!(
            "reconnects {}",
            up.map_or(serde_json::Value::Null, |p| p["reconnects"].clone())
        ),
    );
    drop(vcu2);
    (fps, shot)
}

/// The simulator log's rows: wall time and duty cycle.
fn log_rows(path: &Path) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let (Some(w), Some(d)) = (
        head.iter().position(|h| *h == "wall_s"),
        head.iter().position(|h| *h == "duty_cycle"),
    ) else {
        return Vec::new();
    };
    lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(w)?.parse().ok()?, f.get(d)?.parse().ok()?))
        })
        .collect()
}

/// Part B: `vcu run --web` with the simulator: the e-stop.
fn estop_part(s: &mut Suite, wd: &WebDriver, dir: &Path) -> (Option<f64>, Option<f64>) {
    let cfg = write_vcu_config(
        dir,
        "",
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let vcu = Service::start(
        "vcu",
        &["run", "--config", &cfg, "--json", "--web", "127.0.0.1:0"],
    );
    let (addr, token) = web_of(&vcu);
    let vcu_addr = vcu.listening_addr().to_string();
    let log = dir.join("sim_log.csv");
    let l = log.display().to_string();
    let sim = crate::start_fake_vpu(&vcu_addr, &["--duration", "120", "--log", &l]);
    let _ = sim.listening_addr();
    let _ = wd.goto(&format!("http://{addr}/"));
    let driving = poll(Duration::from_secs(30), || {
        let st = state(&addr);
        (st["driving"] == true && st["car"]["vx"].as_f64()? > 0.5).then_some(())
    });
    s.check(
        "vcu run's view connects while driving",
        driving.is_some(),
        String::new(),
    );
    // A wrong token: refused, nothing happens.
    let _ = wd.type_into("#token", "not-the-token");
    let _ = wd.click("#stop");
    let refused = poll(Duration::from_secs(3), || {
        (page(wd)["lastPost"]["status"].as_u64()? == 403).then_some(())
    });
    std::thread::sleep(Duration::from_millis(500));
    let st = state(&addr);
    s.check(
        "without the token the stop is refused and nothing happens",
        refused.is_some() && st["estop"] == false && st["driving"] == true,
        format!(
            "403 {}, estop {}, driving {}, refused counted {}",
            refused.is_some(),
            st["estop"],
            st["driving"],
            st["counters"]["estop_refused"]
        ),
    );
    // The token: D = 0 within 50 ms of the click, latched until released.
    let _ = wd.type_into("#token", &token);
    let _ = wd.click("#stop");
    std::thread::sleep(Duration::from_millis(1500));
    // The click's time as the page's handler saw it (the same clock as the simulator's log).
    let clicked = page(wd)["clickedAt"]["t"].as_f64().unwrap_or(f64::NAN);
    let rows = log_rows(&log);
    let first_zero = rows
        .iter()
        .find(|(w, d)| *w >= clicked && *d == 0.0)
        .map(|(w, _)| *w);
    let latency = first_zero.map(|w| (w - clicked) * 1e3);
    let held = first_zero.is_some_and(|z| {
        rows.iter()
            .filter(|(w, _)| *w >= z && *w <= clicked + 1.4)
            .all(|(_, d)| *d == 0.0)
    });
    s.check(
        "with the token the simulator shows D = 0 within 50 ms, latched",
        latency.is_some_and(|l| l <= 50.0) && held,
        format!(
            "click -> D = 0 in the simulator's log {}; held at 0 until the release: {held}",
            latency.map_or("never".into(), |l| format!("{l:.1} ms"))
        ),
    );
    let _ = wd.click("#release");
    let again = poll(Duration::from_secs(5), || {
        let st = state(&addr);
        (st["estop"] == false && st["driving"] == true && st["car"]["vx"].as_f64()? > 0.3)
            .then_some(())
    });
    s.check(
        "released, the car drives again",
        again.is_some(),
        String::new(),
    );
    vcu.terminate();
    let report: serde_json::Value =
        serde_json::from_str(&vcu.finish(Duration::from_secs(20))).unwrap_or_default();
    let vcu_ms = report["estop_latency_ms"].as_f64();
    s.check(
        "the VCU reports the stop: its latency, the latched steps, the refused request",
        vcu_ms.is_some_and(|l| l <= 50.0)
            && report["estop_steps"].as_u64().unwrap_or(0) > 0
            && report["estop_refused"].as_u64() == Some(1),
        format!(
            "request -> stop command {} ms, {} steps latched, {} refused",
            report["estop_latency_ms"], report["estop_steps"], report["estop_refused"]
        ),
    );
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    (latency, vcu_ms)
}

/// `vcu run` for `seconds` with the fake VPU, with the web view and `viewers` viewers when
/// `web`; its step p99 and each viewer's message rate.
fn loop_run(dir: &Path, seconds: f64, web: bool, viewers: usize) -> (f64, Vec<f64>) {
    let cfg = write_vcu_config(
        dir,
        "",
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let d = seconds.to_string();
    let mut args = vec!["run", "--config", &cfg, "--json", "--duration", &d];
    if web {
        args.extend(["--web", "127.0.0.1:0"]);
    }
    let vcu = Service::start("vcu", &args);
    let addr = web.then(|| web_of(&vcu).0);
    let vcu_addr = vcu.listening_addr().to_string();
    let sim = crate::start_fake_vpu(&vcu_addr, &["--duration", &(seconds + 60.0).to_string()]);
    let _ = sim.listening_addr();
    let start = Instant::now();
    let vs: Vec<Viewer> = addr
        .iter()
        .flat_map(|a| (0..viewers).filter_map(|_| Viewer::connect(a, "/ws").ok()))
        .collect();
    let report: serde_json::Value =
        serde_json::from_str(&vcu.finish(Duration::from_secs_f64(seconds + 90.0)))
            .unwrap_or_default();
    let elapsed = start.elapsed().as_secs_f64();
    let rates = vs
        .iter()
        .map(|v| v.messages.load(std::sync::atomic::Ordering::Relaxed) as f64 / elapsed)
        .collect();
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    (
        report["phases_ms"]["step"]["p99"]
            .as_f64()
            .unwrap_or(f64::NAN),
        rates,
    )
}

/// Run the suite; `loop_s` seconds per run of the loop-impact measurement (0: skip it),
/// `out` for the screenshot.
pub fn run(loop_s: f64, out: &Path) -> Report {
    let mut s = Suite { checks: Vec::new() };
    let dir = crate::temp_dir("browser", "suite");
    let driver = match start_driver() {
        Ok(d) => d,
        Err(e) => {
            s.check("chromedriver starts", false, e);
            return Report::not_started(s.checks);
        }
    };
    let chromium = which(&["chromium", "chromium-browser"])
        .map_or("/usr/bin/chromium".to_string(), |p| p.display().to_string());
    let wd = match WebDriver::new(&driver.addr, &chromium) {
        Ok(w) => w,
        Err(e) => {
            s.check("headless Chromium starts", false, e);
            return Report::not_started(s.checks);
        }
    };
    let (fps, screenshot) = simulate_part(&mut s, &wd, out);
    let (estop, vcu_estop) = estop_part(&mut s, &wd, &dir);
    drop(wd);
    drop(driver);
    let loop_impact = (loop_s > 0.0).then(|| {
        let (plain, _) = loop_run(&dir, loop_s, false, 0);
        let (viewed, rates) = loop_run(&dir, loop_s, true, 2);
        LoopImpact {
            seconds: loop_s,
            plain_p99_ms: plain,
            viewers_p99_ms: viewed,
            ratio: viewed / plain,
            viewer_rate_hz: rates,
        }
    });
    if let Some(l) = &loop_impact {
        let rates_ok = l.viewer_rate_hz.len() == 2 && l.viewer_rate_hz.iter().all(|r| *r >= 30.0);
        s.check(
            "two viewers get >= 30 updates/s each",
            rates_ok,
            format!("{:?} messages/s", l.viewer_rate_hz),
        );
        eprintln!(
            "  loop impact: step p99 {:.3} ms plain, {:.3} ms with two viewers (x{:.3})",
            l.plain_p99_ms, l.viewers_p99_ms, l.ratio
        );
    }
    Report {
        checks: s.checks,
        fps,
        estop_latency_ms: estop,
        vcu_estop_latency_ms: vcu_estop,
        screenshot,
        loop_impact,
    }
}
