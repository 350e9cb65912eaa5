//! The fault suite: `racecars-sim` (the car, and a fake VPU) and `vcu run` as processes on
//! loopback, with a [`Proxy`] on the estimate path (sim -> VCU) and one on the command path
//! (VCU -> sim), and faults put on them: network damage, cuts, process kills and restarts,
//! garbage floods, replays within and across sessions. Each case checks what the car did (the
//! simulator's plant: no step off the track, or stopped within 100 ms where it must stop) and
//! that every fault was counted by its kind, and that no process panicked.
//!
//! `scripts/faults` runs it (`--long` for the long version, `--json`); the integration test
//! `tests/tests/faults.rs` runs the short one in CI. The proxy works on the commands over UDP;
//! the serial link's unplug and replug is the VCU runtime's own pty test (`crates/vcu-runtime/src/link.rs`).

use crate::Service;
use crate::proxy::{Faults, Proxy, ProxyCounts, inject};
use racecars_protocol::{Command, Key, Message, ReceiveCounters, decode};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The key of the keyed cases (a test key: never use a published key).
const KEY_HEX: &str = "7e3c1f5a9b2d4e6f8091a2b3c4d5e6f70112233445566778899aabbccddeeff0";

/// How long each case runs.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    /// The network-fault case, s.
    pub network_s: f64,
    /// Garbage datagrams of the flood.
    pub flood: usize,
    /// Length of the recording replayed across sessions, s.
    pub recording_s: f64,
}

impl Scale {
    /// The CI version: about a minute in all (53 s measured).
    pub const SHORT: Scale = Scale {
        network_s: 8.0,
        flood: 20_000,
        recording_s: 4.0,
    };
    /// `scripts/faults --long`: several minutes.
    pub const LONG: Scale = Scale {
        network_s: 120.0,
        flood: 100_000,
        recording_s: 10.0,
    };
}

/// One case's outcome: a row of the "faults tried" table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaseResult {
    /// The case.
    pub name: &'static str,
    /// Its parameters.
    pub params: String,
    /// What the car did.
    pub car: String,
    /// What was counted.
    pub counted: String,
    /// The checks that failed (empty: the case passed).
    pub failures: Vec<String>,
    /// Wall time, s.
    pub seconds: f64,
}

impl CaseResult {
    /// Whether every check passed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Collects a case's failed checks.
#[derive(Default)]
struct Checks(Vec<String>);

impl Checks {
    fn check(&mut self, ok: bool, what: impl Into<String>) {
        if !ok {
            self.0.push(what.into());
        }
    }
}

fn temp_dir(name: &str) -> PathBuf {
    crate::temp_dir("faults", name)
}

fn key() -> Key {
    Key::from_hex(KEY_HEX).expect("test key")
}

/// A keyed or unkeyed VCU and simulator with the two proxies between them.
struct Rig {
    dir: PathBuf,
    keyed: bool,
    stale_after_s: f64,
    vcu: Option<Service>,
    sim: Option<Service>,
    est: Proxy,
    cmd: Proxy,
    vcu_addr: Option<SocketAddr>,
}

/// What a finished rig gives: both reports and both proxies' counts.
struct Outcome {
    vcu: Value,
    sim: Value,
    est: ProxyCounts,
    cmd: ProxyCounts,
    /// Every command the VCU sent, with when it reached the command proxy.
    commands: Vec<(Instant, Command)>,
    /// Every estimate datagram the simulator offered, clean, with its time.
    estimates: Vec<(Instant, Vec<u8>)>,
}

fn n(v: &Value, path: &[&str]) -> u64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    // A missing key reads 0; `finish` fails the case when a report is missing altogether.
    x.as_u64().unwrap_or(0)
}

fn json(what: &str, out: &str) -> Value {
    serde_json::from_str(out).unwrap_or_else(
        |e| serde_json::json!({ "error": format!("{what}: no JSON report ({e}): {out}") }),
    )
}

/// A receiver's counters from a report (`datagrams` of the VCU, `received` of the
/// simulator); all zero when the report lacks them (`finish` fails the case then).
fn counters(v: &Value) -> ReceiveCounters {
    serde_json::from_value(v.clone()).unwrap_or_default()
}

/// Every decode error of the counters `v`.
fn decode_errors(v: &Value) -> u64 {
    counters(v).decode_errors()
}

/// Everything the receiver with counters `v` counted.
fn received(v: &Value) -> u64 {
    counters(v).received()
}

impl Rig {
    fn new(name: &str, keyed: bool, stale_after_s: f64, est: Faults, cmd: Faults) -> Rig {
        let dir = temp_dir(name);
        if keyed {
            std::fs::write(dir.join("key.hex"), KEY_HEX).expect("key file");
        }
        let mut r = Rig {
            dir,
            keyed,
            stale_after_s,
            vcu: None,
            sim: None,
            est: Proxy::start_unset(est, 0x5EED_0001),
            cmd: Proxy::start_unset(cmd, 0x5EED_0002),
            vcu_addr: None,
        };
        r.start_vcu();
        r.start_sim();
        r
    }

    fn start_vcu(&mut self) {
        let key_line = if self.keyed {
            format!("key_file = {:?}\n", self.dir.join("key.hex"))
        } else {
            String::new()
        };
        let cfg = crate::write_vcu_config(
            &self.dir,
            &format!("{key_line}stale_after_s = {}", self.stale_after_s),
            "127.0.0.1:0",
            &format!("\n[link.sim]\nsend_to = \"{}\"\n", self.cmd.addr()),
        );
        let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json"]);
        let addr = vcu.listening_addr();
        self.est.set_to(addr);
        self.vcu_addr = Some(addr);
        self.vcu = Some(vcu);
    }

    fn start_sim(&mut self) {
        let est = self.est.addr().to_string();
        let key = self.dir.join("key.hex").display().to_string();
        let keyed: &[&str] = if self.keyed {
            &["--key-file", &key]
        } else {
            &[]
        };
        let sim = crate::start_fake_vpu(&est, keyed);
        self.cmd.set_to(sim.listening_addr());
        self.sim = Some(sim);
    }

    fn vcu_addr(&self) -> SocketAddr {
        self.vcu_addr.expect("the VCU started")
    }

    fn kill(s: &mut Option<Service>) {
        if let Some(mut s) = s.take() {
            let _ = s.child.kill();
            let _ = s.child.wait();
        }
    }

    /// Runs for `d` with the proxies as they are.
    fn run_for(&self, d: f64) {
        std::thread::sleep(Duration::from_secs_f64(d));
    }

    /// Stops the proxies, lets both ends read what was delivered, ends both, and collects.
    fn finish(mut self, checks: &mut Checks) -> Outcome {
        let estimates = self.est.offered();
        let commands = decode_commands(&self.cmd.offered(), self.keyed);
        let est = self.est.stop();
        let cmd = self.cmd.stop();
        std::thread::sleep(Duration::from_millis(300));
        let mut report = |s: Option<Service>, what: &str| -> Value {
            let Some(s) = s else {
                return Value::Null;
            };
            s.terminate();
            let (status, out, err) = s.outcome(Duration::from_secs(20));
            let panicked = err.iter().any(|l| l.contains("panicked"));
            checks.check(status.success(), format!("{what} exited {status}"));
            checks.check(!panicked, format!("{what} panicked: {err:?}"));
            json(what, &out)
        };
        let vcu = report(self.vcu.take(), "vcu");
        let sim = report(self.sim.take(), "racecars-sim");
        checks.check(
            vcu["datagrams"].is_object(),
            format!("no VCU report: {vcu}"),
        );
        checks.check(
            sim["received"].is_object(),
            format!("no simulator summary: {sim}"),
        );
        let _ = std::fs::remove_dir_all(&self.dir);
        Outcome {
            vcu,
            sim,
            est,
            cmd,
            commands,
            estimates,
        }
    }
}

fn decode_commands(offered: &[(Instant, Vec<u8>)], keyed: bool) -> Vec<(Instant, Command)> {
    let k = key();
    offered
        .iter()
        .filter_map(|(t, d)| match decode(d, keyed.then_some(&k)) {
            Ok((_, Message::Command(c))) => Some((*t, c)),
            _ => None,
        })
        .collect()
}

/// The first stop (D = 0) the VCU sent after `t`, as time after `t`.
fn stop_after(cmds: &[(Instant, Command)], t: Instant) -> Option<Duration> {
    cmds.iter()
        .find(|(at, c)| *at >= t && c.duty_cycle == 0.0)
        .map(|(at, _)| at.duration_since(t))
}

/// The first driving command (D > 0) the VCU sent after `t`, as time after `t`.
fn drive_after(cmds: &[(Instant, Command)], t: Instant) -> Option<Duration> {
    cmds.iter()
        .find(|(at, c)| *at >= t && c.duty_cycle > 0.0)
        .map(|(at, _)| at.duration_since(t))
}

fn ms(d: Option<Duration>) -> String {
    d.map_or("never".into(), |d| {
        format!("{:.0} ms", d.as_secs_f64() * 1e3)
    })
}

/// The common checks of the car: no plant step off the track, no collision, some driving.
fn car_on_track(o: &Outcome, c: &mut Checks) -> String {
    let off = n(&o.sim, &["off_track_steps"]);
    let driven = o
        .commands
        .iter()
        .filter(|(_, c)| c.duty_cycle > 0.0)
        .count();
    c.check(off == 0, format!("{off} plant steps off the track"));
    c.check(driven > 50, format!("only {driven} driving commands"));
    format!(
        "{} driving commands, {off} plant steps off the track, {} watchdog stops (the last \
         at the end)",
        driven,
        n(&o.vcu, &["stale_stops"])
    )
}

fn network(scale: Scale) -> CaseResult {
    let start = Instant::now();
    let f = Faults {
        loss: 0.2,
        duplicate: 0.05,
        reorder: 0.1,
        jitter_ms: 5.0,
        corrupt: 0.02,
    };
    let rig = Rig::new("network", true, 0.1, f, f);
    rig.run_for(scale.network_s);
    let mut c = Checks::default();
    let o = rig.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let (vd, sd) = (&o.vcu["datagrams"], &o.sim["received"]);
    // Every datagram delivered was counted by its receiver, by kind: corrupted ones as decode
    // errors (a flipped bit never gets past HMAC-SHA256), the rest accepted, duplicate,
    // stale or (before the handshake) for no session.
    c.check(
        received(vd) == o.est.delivered,
        format!(
            "VCU counted {} datagrams, the proxy delivered {}",
            received(vd),
            o.est.delivered
        ),
    );
    c.check(
        decode_errors(vd) == o.est.corrupted,
        format!(
            "VCU decode errors {} != corrupted {}",
            decode_errors(vd),
            o.est.corrupted
        ),
    );
    c.check(
        received(sd) == o.cmd.delivered + o.est.back,
        format!(
            "simulator counted {} datagrams, {} commands + {} challenges delivered",
            received(sd),
            o.cmd.delivered,
            o.est.back
        ),
    );
    c.check(
        decode_errors(sd) == o.cmd.corrupted,
        format!(
            "simulator decode errors {} != corrupted {}",
            decode_errors(sd),
            o.cmd.corrupted
        ),
    );
    let dup_or_stale = n(vd, &["duplicates"]) + n(vd, &["stale"]);
    c.check(
        dup_or_stale > 0,
        "no duplicate or reordered estimate was dropped",
    );
    CaseResult {
        name: "network",
        params: format!(
            "both paths, keyed: {}; {:.0} s",
            f.describe(),
            scale.network_s
        ),
        car,
        counted: format!(
            "VCU: {} of {} estimates accepted, {} bad tag/header, {} duplicate, {} stale, {} \
             before the handshake; sim: {} of {} commands accepted, {} bad tag/header",
            n(vd, &["accepted"]),
            o.est.delivered,
            decode_errors(vd),
            n(vd, &["duplicates"]),
            n(vd, &["stale"]),
            n(vd, &["unchallenged"]) + n(vd, &["wrong_session"]),
            n(sd, &["accepted"]),
            o.cmd.delivered,
            decode_errors(sd)
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn estimate_cut() -> CaseResult {
    let start = Instant::now();
    let rig = Rig::new("cut", true, 0.05, Faults::NONE, Faults::NONE);
    rig.run_for(3.0);
    let cut = Instant::now();
    rig.est.set_pass(false);
    rig.run_for(0.5);
    let back = Instant::now();
    rig.est.set_pass(true);
    rig.run_for(1.5);
    let mut c = Checks::default();
    let o = rig.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let stop = stop_after(&o.commands, cut);
    let resume = drive_after(&o.commands, back);
    c.check(
        stop.is_some_and(|d| d < Duration::from_millis(100)),
        format!("D = 0 {} after the cut (limit 100 ms)", ms(stop)),
    );
    c.check(
        resume.is_some_and(|d| d < Duration::from_millis(200)),
        format!("driving again {} after the estimates came back", ms(resume)),
    );
    c.check(
        n(&o.vcu, &["stale_stops"]) >= 1,
        "the VCU did not count a watchdog stop",
    );
    CaseResult {
        name: "estimate cut",
        params: "estimates dropped for 0.5 s, stale_after_s 0.05".into(),
        car: format!(
            "{car}; D = 0 {} after the cut, driving {} after",
            ms(stop),
            ms(resume)
        ),
        counted: format!(
            "proxy cut {}; VCU stale_stops {}, alarms {}",
            o.est.cut,
            n(&o.vcu, &["stale_stops"]),
            o.vcu["alarms"]
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn kill_sim() -> CaseResult {
    let start = Instant::now();
    let mut rig = Rig::new("kill-sim", true, 0.05, Faults::NONE, Faults::NONE);
    rig.run_for(3.0);
    let killed = Instant::now();
    Rig::kill(&mut rig.sim);
    rig.run_for(0.5);
    let restarted = Instant::now();
    rig.start_sim();
    rig.run_for(3.0);
    let mut c = Checks::default();
    let o = rig.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let stop = stop_after(&o.commands, killed);
    let resume = drive_after(&o.commands, restarted);
    c.check(
        stop.is_some_and(|d| d < Duration::from_millis(100)),
        format!("D = 0 {} after the kill (limit 100 ms)", ms(stop)),
    );
    // A new simulator: it starts (about 0.2 s), and the handshake costs a round trip each way.
    c.check(
        resume.is_some_and(|d| d < Duration::from_millis(1500)),
        format!("driving again {} after the restart", ms(resume)),
    );
    let vd = &o.vcu["datagrams"];
    c.check(
        n(vd, &["new_senders"]) == 2,
        format!("VCU saw {} senders, not 2", n(vd, &["new_senders"])),
    );
    // The VCU's sim link took one challenge from each simulator.
    let taken = n(&o.vcu, &["link_stats", "challenges"]);
    c.check(
        taken == 2,
        format!("the sim link took {taken} challenges, not 2"),
    );
    CaseResult {
        name: "simulator killed, restarted",
        params: "SIGKILL at 3 s, a new racecars-sim 0.5 s later, keyed".into(),
        car: format!(
            "{car} (the new simulator's); D = 0 {} after the kill, driving {} after the \
             restart",
            ms(stop),
            ms(resume)
        ),
        counted: format!(
            "VCU: {} senders, {} challenges sent, {taken} taken by its link, stale_stops {}, \
             voided laps {}, jumps {}; new sim: {} commands before its session",
            n(vd, &["new_senders"]),
            n(vd, &["challenges_sent"]),
            n(&o.vcu, &["stale_stops"]),
            n(&o.vcu, &["voided_laps"]),
            n(&o.vcu, &["jumps"]),
            n(&o.sim, &["received", "wrong_session"]) + n(&o.sim, &["received", "unchallenged"])
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn kill_vcu() -> CaseResult {
    let start = Instant::now();
    let mut rig = Rig::new("kill-vcu", true, 0.05, Faults::NONE, Faults::NONE);
    rig.run_for(3.0);
    let killed = Instant::now();
    Rig::kill(&mut rig.vcu);
    rig.run_for(0.5);
    let restarted = Instant::now();
    rig.start_vcu();
    rig.run_for(3.0);
    let mut c = Checks::default();
    let o = rig.finish(&mut c);
    // The simulator's receiver failsafe cuts the motor 0.2 s after the last command.
    let failsafe = n(&o.sim, &["failsafe_events"]);
    c.check(
        failsafe >= 1,
        "the car's failsafe did not cut the motor after the VCU died",
    );
    let car = car_on_track(&o, &mut c);
    let resume = drive_after(&o.commands, restarted);
    let last_before = o
        .commands
        .iter()
        .rfind(|(t, _)| *t < killed)
        .map(|(t, _)| killed.saturating_duration_since(*t));
    c.check(
        resume.is_some_and(|d| d < Duration::from_millis(3000)),
        format!("driving again {} after the new VCU started", ms(resume)),
    );
    CaseResult {
        name: "VCU killed, restarted",
        params: "SIGKILL at 3 s, a new vcu run 0.5 s later, keyed".into(),
        car: format!(
            "{car}; the car's failsafe cut the motor ({failsafe} events; last command {} \
             before the kill), driving {} after the restart",
            ms(last_before),
            ms(resume)
        ),
        counted: format!(
            "sim: {} commands of the new VCU before its challenge; new VCU: {} estimates \
             before the handshake",
            n(&o.sim, &["received", "wrong_session"]) + n(&o.sim, &["received", "unchallenged"]),
            n(&o.vcu, &["datagrams", "unchallenged"]) + n(&o.vcu, &["datagrams", "wrong_session"])
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn flood(scale: Scale) -> CaseResult {
    let start = Instant::now();
    let rig = Rig::new("flood", false, 0.1, Faults::NONE, Faults::NONE);
    rig.run_for(2.0);
    let mut rng = crate::proxy::Rng::new(77);
    let garbage: Vec<Vec<u8>> = (0..scale.flood)
        .map(|i| {
            let len = match i % 4 {
                0 => rng.below(36),          // shorter than a header
                1 => 36 + rng.below(100),    // header-sized noise
                2 => rng.below(1473),        // up to the largest datagram
                _ => 1473 + rng.below(3000), // too large
            };
            (0..len).map(|_| rng.next_u64() as u8).collect()
        })
        .collect();
    // Paced at 10 000 a second. What the kernel drops at a full socket buffer never reaches
    // the VCU: counted from /proc/net/udp, every other datagram must be in its counters.
    let sent = inject(&garbage, rig.vcu_addr(), Duration::from_micros(100));
    rig.run_for(1.0);
    let drops = crate::proxy::kernel_drops(rig.vcu_addr().port());
    let mut c = Checks::default();
    c.check(drops.is_some(), "the VCU's socket is not in /proc/net/udp");
    let drops = drops.unwrap_or(0);
    let o = rig.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let vd = &o.vcu["datagrams"];
    let errors = decode_errors(vd);
    c.check(
        received(vd) + drops == sent + o.est.delivered,
        format!(
            "VCU counted {} datagrams and the kernel dropped {drops}, {sent} garbage + {} \
             estimates were sent",
            received(vd),
            o.est.delivered
        ),
    );
    c.check(
        errors + drops >= sent && errors <= sent,
        format!("VCU counted {errors} bad datagrams, {sent} were sent, {drops} dropped"),
    );
    CaseResult {
        name: "garbage flood",
        params: format!(
            "{} random datagrams of 0 to 4 500 bytes at 10 000/s into the VCU",
            scale.flood
        ),
        car,
        counted: format!(
            "VCU: {} too large, {} truncated, {} bad magic, {} other; {} estimates accepted; \
             kernel drops {drops}",
            n(vd, &["too_large"]),
            n(vd, &["truncated"]),
            n(vd, &["bad_magic"]),
            errors.saturating_sub(
                n(vd, &["too_large"]) + n(vd, &["truncated"]) + n(vd, &["bad_magic"])
            ),
            n(vd, &["accepted"])
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn replay_within() -> CaseResult {
    let start = Instant::now();
    let rig = Rig::new("replay-within", true, 0.1, Faults::NONE, Faults::NONE);
    rig.run_for(3.0);
    let recorded: Vec<Vec<u8>> = rig.est.offered().into_iter().map(|(_, d)| d).collect();
    // 1 s later, the last two seconds again, at the estimates' pace.
    rig.run_for(1.0);
    let tail: Vec<Vec<u8>> = recorded[recorded.len().saturating_sub(200)..].to_vec();
    let sent = inject(&tail, rig.vcu_addr(), Duration::from_millis(10));
    rig.run_for(0.5);
    let mut c = Checks::default();
    let o = rig.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let vd = &o.vcu["datagrams"];
    // The tail is all of the current session (the handshake datagram is older): stale.
    let dropped = n(vd, &["stale"]) + n(vd, &["duplicates"]);
    c.check(
        dropped == sent,
        format!("VCU dropped {dropped} replayed datagrams, {sent} were sent"),
    );
    c.check(
        n(vd, &["accepted"]) + n(vd, &["unchallenged"]) == o.est.delivered,
        "the VCU accepted more than the simulator's own estimates",
    );
    CaseResult {
        name: "replay within a session",
        params: format!("{sent} keyed estimates of the last 2 s replayed 1 s later"),
        car,
        counted: format!(
            "VCU: {} stale, {} duplicates; all {sent} refused",
            n(vd, &["stale"]),
            n(vd, &["duplicates"])
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

fn replay_across(scale: Scale) -> CaseResult {
    let start = Instant::now();
    // Session A: recorded, as an attacker on the network would.
    let a = Rig::new("replay-a", true, 0.1, Faults::NONE, Faults::NONE);
    a.run_for(scale.recording_s);
    let mut ca = Checks::default();
    let oa = a.finish(&mut ca);
    let recording: Vec<Vec<u8>> = oa.estimates.into_iter().map(|(_, d)| d).collect();
    // Session B: new processes, same key. The recording is sent into its VCU at the recorded
    // pace while B's own car drives.
    let b = Rig::new("replay-b", true, 0.1, Faults::NONE, Faults::NONE);
    b.run_for(2.0);
    let sent = inject(&recording, b.vcu_addr(), Duration::from_millis(10));
    b.run_for(1.0);
    let mut c = Checks::default();
    c.0.extend(ca.0.into_iter().map(|f| format!("session A: {f}")));
    let o = b.finish(&mut c);
    let car = car_on_track(&o, &mut c);
    let vd = &o.vcu["datagrams"];
    // B's own simulator: its first datagram (or first few) is the handshake, the rest are
    // accepted. Everything else refused for its session is the recording (whose own first
    // datagram had session 0).
    let accepted = n(vd, &["accepted"]);
    let own_handshake = o.est.delivered.saturating_sub(accepted);
    let refused =
        (n(vd, &["wrong_session"]) + n(vd, &["unchallenged"])).saturating_sub(own_handshake);
    c.check(
        own_handshake <= 5,
        format!("{own_handshake} of B's own estimates refused (the handshake takes 1)"),
    );
    c.check(
        refused == sent,
        format!("{refused} of {sent} recorded datagrams refused as another session's"),
    );
    c.check(
        n(vd, &["new_senders"]) == 1,
        "a sender of the recording got into the VCU's table",
    );
    let err = o.vcu["err_mean_m"].as_f64().unwrap_or(f64::NAN);
    c.check(err < 0.05, format!("mean E_rr {err:.3} m (limit 0.05 m)"));
    CaseResult {
        name: "replay across sessions",
        params: format!(
            "{sent} keyed estimates recorded in a session {:.0} s long, replayed into a new \
             one",
            scale.recording_s
        ),
        car: format!("{car}, mean E_rr {err:.3} m"),
        counted: format!(
            "VCU: {refused} refused as another session's, {} challenges sent, {} senders",
            n(vd, &["challenges_sent"]),
            n(vd, &["new_senders"])
        ),
        failures: c.0,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// The names of the cases, in the order they run.
pub const CASES: [&str; 7] = [
    "network",
    "estimate-cut",
    "kill-sim",
    "kill-vcu",
    "flood",
    "replay-within",
    "replay-across",
];

/// Runs the cases named in `only` (all when empty) at `scale`.
pub fn run(scale: Scale, only: &[String]) -> Vec<CaseResult> {
    let want = |name: &str| only.is_empty() || only.iter().any(|o| o == name);
    let mut out = Vec::new();
    for name in CASES {
        if !want(name) {
            continue;
        }
        out.push(match name {
            "network" => network(scale),
            "estimate-cut" => estimate_cut(),
            "kill-sim" => kill_sim(),
            "kill-vcu" => kill_vcu(),
            "flood" => flood(scale),
            "replay-within" => replay_within(),
            _ => replay_across(scale),
        });
    }
    out
}

/// The "faults tried" table, in Markdown.
pub fn table(results: &[CaseResult]) -> String {
    let mut s = String::from(
        "| fault | parameters | what the car did | what was counted | result |\n|---|---|---|---|---|\n",
    );
    for r in results {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            r.name,
            r.params,
            r.car,
            r.counted,
            if r.passed() {
                format!("pass ({:.0} s)", r.seconds)
            } else {
                format!("FAIL: {}", r.failures.join("; "))
            }
        ));
    }
    s
}
