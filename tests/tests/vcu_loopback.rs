//! `vcu run` and `racecars-sim` as separate processes over loopback sockets (ephemeral ports).

use racecars_integration::{Service, repo_file, write_vcu_config};
use racecars_protocol::{Command, Message, Receiver};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> std::path::PathBuf {
    racecars_integration::temp_dir("vcu", name)
}

/// A `vcu run` config on ephemeral ports; `link` is the `[link.sim]` body.
fn vcu_config(dir: &std::path::Path, extra: &str, link: &str) -> String {
    write_vcu_config(dir, extra, "127.0.0.1:0", &format!("\n[link.sim]\n{link}"))
}

fn sim(send_to: &str) -> Service {
    sim_with(send_to, &[])
}

/// The simulator in real time as a fake VPU sending to `send_to`, for at most 120 s, with
/// `extra` arguments.
fn sim_with(send_to: &str, extra: &[&str]) -> Service {
    let mut args = vec!["--duration", "120"];
    args.extend_from_slice(extra);
    racecars_integration::start_fake_vpu(send_to, &args)
}

fn terminate(s: &Service) {
    s.terminate();
}

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out).unwrap_or_else(|e| panic!("JSON summary: {e}: {out}"))
}

/// Two laps of the default track through real sockets, no step off the track.
#[test]
fn vcu_and_sim_complete_two_laps_over_loopback() {
    let dir = temp_dir("laps");
    let cfg = vcu_config(&dir, "laps = 2", "reply_to_sender = true");
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json"]);
    let vcu_addr = vcu.listening_addr().to_string();
    let sim = sim(&vcu_addr);
    let _ = sim.listening_addr();
    // constant_mid at 1.0 m/s: about 8.5 s a lap, plus planning at start.
    let report = json(&vcu.finish(Duration::from_secs(60)));
    terminate(&sim);
    let s = json(&sim.finish(Duration::from_secs(10)));
    assert_eq!(report["completed_laps"], 2, "{report}");
    assert_eq!(report["off_track_steps"], 0, "{report}");
    let laps = s["lap_times_s"].as_array().expect("lap_times_s");
    assert!(laps.len() >= 2, "{s}");
    for l in laps.iter().take(2) {
        let t = l.as_f64().expect("lap time");
        // 8.0 s is the thesis's sim lap for this preset (Tables 4.19-4.20), 8.5 s the ORCA
        // car's here; the first lap starts from rest: within 7.5-10 s.
        assert!((7.5..10.0).contains(&t), "lap {t} s: {s}");
    }
    assert_eq!(
        s["off_track_steps"], 0,
        "the simulator saw the body over a border: {s}"
    );
    assert_eq!(report["datagrams"]["bad_magic"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Obstacle avoidance in the service: the simulator's fake VPU sends the Figure 5.2 scene's
/// two parked cars with every estimate, `vcu run` avoids them (its `avoid` phase is timed), and
/// the simulator sees no contact and no step off the track in a lap.
#[test]
fn vcu_run_avoids_the_obstacles_the_estimates_carry() {
    let dir = temp_dir("avoid");
    let cfg = vcu_config(&dir, "laps = 1", "reply_to_sender = true");
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json"]);
    let vcu_addr = vcu.listening_addr().to_string();
    let scene = repo_file("configs/obstacles/figure_5_2.toml");
    let sim = sim_with(&vcu_addr, &["--obstacles", scene.to_str().expect("utf-8")]);
    let _ = sim.listening_addr();
    let report = json(&vcu.finish(Duration::from_secs(60)));
    terminate(&sim);
    let s = json(&sim.finish(Duration::from_secs(10)));
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(report["completed_laps"], 1, "{report}");
    assert!(
        report["avoidance"]["avoidance_steps"]
            .as_u64()
            .expect("avoidance_steps")
            > 50,
        "{report}"
    );
    assert!(
        report["phases_ms"]["avoid"]["p99"]
            .as_f64()
            .expect("avoid phase")
            > 0.0
    );
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["off_track_steps"], 0, "{s}");
    let gap = s["min_gap_m"].as_f64().expect("min_gap_m");
    assert!(gap > 0.01, "closest {gap} m: {s}");
}

/// The test sits between the simulator and the VCU: estimates sim -> `vpu` -> VCU, commands
/// VCU -> `car` -> sim. It can withhold estimates and inject datagrams.
struct Proxy {
    vpu: UdpSocket,
    car: UdpSocket,
    vcu: SocketAddr,
    sim: SocketAddr,
    rx: Receiver,
    history: Vec<Vec<u8>>,
}

/// `inject(k, datagram, history)`: the extra datagrams to send after the k-th estimate.
type Inject<'a> = dyn FnMut(usize, &[u8], &[Vec<u8>]) -> Vec<Vec<u8>> + 'a;

/// One command as the car saw it, with its wall time of arrival.
struct Seen {
    at: Instant,
    cmd: Command,
}

impl Proxy {
    fn sockets() -> (UdpSocket, UdpSocket) {
        let a = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let b = UdpSocket::bind("127.0.0.1:0").expect("bind");
        a.set_nonblocking(true).expect("nonblocking");
        b.set_nonblocking(true).expect("nonblocking");
        (a, b)
    }

    /// Forward for `d`; estimates only when `pass`; `inject(k, datagram, history)` returns the
    /// extra datagrams to send after the k-th estimate.
    fn run(&mut self, d: Duration, pass: bool, seen: &mut Vec<Seen>, inject: &mut Inject<'_>) {
        // It stands in for the network and times the stop: ahead of ordinary work.
        racecars_integration::prefer_this_thread();
        let until = Instant::now() + d;
        let mut b = [0u8; 2048];
        while Instant::now() < until {
            let mut idle = true;
            while let Ok((n, _)) = self.vpu.recv_from(&mut b) {
                idle = false;
                if pass {
                    let _ = self.vpu.send_to(&b[..n], self.vcu);
                    for extra in inject(self.history.len(), &b[..n], &self.history) {
                        let _ = self.vpu.send_to(&extra, self.vcu);
                    }
                    self.history.push(b[..n].to_vec());
                }
            }
            while let Ok((n, _)) = self.car.recv_from(&mut b) {
                idle = false;
                let at = Instant::now();
                let _ = self.car.send_to(&b[..n], self.sim);
                if let Some((_, Message::Command(cmd))) = self.rx.receive(&b[..n]) {
                    seen.push(Seen { at, cmd });
                }
            }
            if idle {
                std::thread::sleep(Duration::from_micros(500));
            }
        }
    }
}

fn start_proxied(dir: &std::path::Path, stale: &str) -> (Service, Service, Proxy) {
    let (vpu, car) = Proxy::sockets();
    let car_addr = car.local_addr().expect("addr");
    let cfg = vcu_config(
        dir,
        &format!("stale_after_s = {stale}"),
        &format!("send_to = \"{car_addr}\""),
    );
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json"]);
    let vcu_addr = vcu.listening_addr();
    let sim = sim(&vpu.local_addr().expect("addr").to_string());
    let sim_addr = sim.listening_addr();
    let proxy = Proxy {
        vpu,
        car,
        vcu: vcu_addr,
        sim: sim_addr,
        rx: Receiver::new(None, 4),
        history: Vec::new(),
    };
    (vcu, sim, proxy)
}

/// Estimates stop -> D = 0 within 100 ms of wall time; control resumes when they return;
/// SIGTERM brakes the car to a standstill along its line, then sends D = 0 before the exit.
#[test]
fn vcu_stops_the_car_when_estimates_stop_and_resumes() {
    let dir = temp_dir("watchdog");
    // stale_after 50 ms: the stop must reach the car within 100 ms of the last estimate, and
    // the step that notices runs up to Ts = 10 ms later, the datagram takes well under 1 ms.
    let (vcu, sim, mut proxy) = start_proxied(&dir, "0.05");
    let mut seen = Vec::new();
    let mut none = |_: usize, _: &[u8], _: &[Vec<u8>]| Vec::new();
    proxy.run(Duration::from_millis(2500), true, &mut seen, &mut none);
    assert!(
        seen.iter().rev().take(20).all(|s| s.cmd.duty_cycle > 0.0),
        "driving before the stop"
    );
    let cut = Instant::now();
    let before = seen.len();
    proxy.run(Duration::from_millis(400), false, &mut seen, &mut none);
    let stop = seen[before..]
        .iter()
        .find(|s| s.cmd.duty_cycle == 0.0)
        .expect("a D = 0 command after the estimates stopped");
    let after = stop.at.duration_since(cut);
    assert!(after < Duration::from_millis(100), "D = 0 after {after:?}");
    let held = seen[before..]
        .iter()
        .take_while(|s| s.cmd.duty_cycle != 0.0)
        .last()
        .map_or(seen[before - 1].cmd.steering, |s| s.cmd.steering);
    assert_eq!(stop.cmd.steering, held, "steering held at the stop");
    assert!(
        seen[before..]
            .iter()
            .rev()
            .take(10)
            .all(|s| s.cmd.duty_cycle == 0.0),
        "still stopped while no estimates come"
    );
    let resume = Instant::now();
    let before = seen.len();
    proxy.run(Duration::from_millis(1000), true, &mut seen, &mut none);
    let driving = seen[before..]
        .iter()
        .find(|s| s.cmd.duty_cycle > 0.0)
        .expect("control resumes");
    // The first estimate after the resume arrives within one 10 ms frame.
    assert!(driving.at.duration_since(resume) < Duration::from_millis(100));
    terminate(&vcu);
    let before = seen.len();
    // The braking from about 1 m/s takes about 1 s.
    proxy.run(Duration::from_millis(3000), true, &mut seen, &mut none);
    let report = json(&vcu.finish(Duration::from_secs(10)));
    assert_eq!(
        seen[before..].last().map(|s| s.cmd.duty_cycle),
        Some(0.0),
        "the last command before the exit is a stop"
    );
    assert_eq!(report["braking"]["end"], "stopped", "{report}");
    assert!(
        report["stale_stops"].as_u64().expect("stale_stops") >= 1,
        "{report}"
    );
    terminate(&sim);
    let _ = sim.finish(Duration::from_secs(10));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Garbage, duplicated and replayed datagrams are counted and the loop goes on driving.
#[test]
fn vcu_counts_garbage_duplicates_and_replays_and_goes_on() {
    let dir = temp_dir("garbage");
    let (vcu, sim, mut proxy) = start_proxied(&dir, "0.1");
    let mut seen = Vec::new();
    let (mut garbage, mut dups, mut replays) = (0u64, 0u64, 0u64);
    let mut inject = |k: usize, d: &[u8], h: &[Vec<u8>]| {
        let mut out = Vec::new();
        if k % 10 == 3 {
            out.push(b"hello".to_vec()); // truncated
            let mut bad = d.to_vec();
            bad[0] ^= 0xFF; // bad magic
            out.push(bad);
            let mut flipped = d.to_vec();
            let last = flipped.len() - 1;
            flipped[last] ^= 0x01; // bad checksum
            out.push(flipped);
            garbage += 3;
        }
        if k % 10 == 5 {
            out.push(d.to_vec());
            dups += 1;
        }
        if k % 10 == 7 && k >= 5 {
            out.push(h[k - 5].clone());
            replays += 1;
        }
        out
    };
    proxy.run(Duration::from_millis(3000), true, &mut seen, &mut inject);
    terminate(&vcu);
    // Estimates until the car has braked to a standstill and the service has ended.
    proxy.run(
        Duration::from_millis(3000),
        true,
        &mut seen,
        &mut |_, _, _| Vec::new(),
    );
    let report = json(&vcu.finish(Duration::from_secs(10)));
    terminate(&sim);
    let _ = sim.finish(Duration::from_secs(10));
    let d = &report["datagrams"];
    let n = |k: &str| d[k].as_u64().unwrap_or_else(|| panic!("{k} in {d}"));
    assert!(garbage >= 60 && dups >= 20 && replays >= 20);
    // Loopback loses nothing: every injected datagram is counted under its reason.
    assert_eq!(n("truncated"), garbage / 3, "{d}");
    assert_eq!(n("bad_magic"), garbage / 3, "{d}");
    assert_eq!(n("bad_checksum"), garbage / 3, "{d}");
    assert_eq!(n("duplicates"), dups, "{d}");
    assert_eq!(n("stale"), replays, "{d}");
    assert_eq!(report["stale_stops"], 0, "no stop: {report}");
    // The loop went on: commands over the whole 3 s, driving at the end.
    let t0 = seen.first().expect("commands").at;
    let last_driving = seen
        .iter()
        .rev()
        .find(|s| s.cmd.duty_cycle > 0.0)
        .expect("driving");
    assert!(last_driving.at.duration_since(t0) > Duration::from_millis(2500));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `vcu bench loop --laps 1 --json` starts both processes itself and reports the figures of
/// the benchmark from both summaries (no timing goal asserted: the machine is shared).
#[test]
fn bench_loop_reports_one_lap_from_both_summaries() {
    let bench = Service::start("vcu", &["bench", "loop", "--laps", "1", "--json"]);
    // About 8.5 s a lap, plus planning at start.
    let r = json(&bench.finish(Duration::from_secs(60)));
    let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
    assert_eq!(r["N"], 40, "the issue's benchmark is at N = 40");
    assert_eq!(r["vcu"]["completed_laps"], 1, "{r}");
    let sim_laps = r["lap_times_sim_s"].as_array().expect("lap_times_sim_s");
    assert!(!sim_laps.is_empty(), "the simulator counted the lap: {r}");
    assert_eq!(r["sim_off_track_steps"], 0, "{r}");
    let m = &r["estimate_in_to_command_out_ms"];
    let (p50, p99, max) = (
        m["p50"].as_f64().expect("p50"),
        m["p99"].as_f64().expect("p99"),
        m["max"].as_f64().expect("max"),
    );
    assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{m}");
    // The figures are the VCU's own, copied, and the goal flags follow from them.
    assert_eq!(
        p99,
        r["vcu"]["phases_ms"]["estimate_in_to_command_out"]["p99"]
            .as_f64()
            .expect("vcu p99")
    );
    assert_eq!(r["goal_p99_le_2ms"].as_bool(), Some(p99 <= 2.0));
    assert_eq!(r["overruns"], r["vcu"]["overruns"]);
    assert_eq!(r["goal_zero_overruns"].as_bool(), Some(r["overruns"] == 0));
    // Loopback loses nothing: every step but the first (before any estimate) had one.
    let accepted = r["datagrams"]["accepted"].as_u64().expect("accepted");
    assert!(accepted as f64 >= 0.9 * f("steps"), "{r}");
}

/// A real-time flag the system refuses ends the benchmark with the VCU's error.
#[test]
fn bench_loop_fails_cleanly_on_a_refused_realtime_flag() {
    let out = std::process::Command::new(racecars_integration::binary("vcu"))
        .args(["bench", "loop", "--laps", "1", "--cpu", "5000"])
        .current_dir(racecars_integration::repo_root())
        .output()
        .expect("vcu bench loop");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("realtime.cpu") && err.contains("EINVAL"),
        "{err}"
    );
}

/// Issue 13's soak, bounded for CI: `vcu bench soak --minutes 0.5 --sample-s 5` samples the
/// VCU's memory and its interval step times six times, with faults on both paths; the memory
/// must not grow by more than 1 MiB and the car must stay on the track. (The p99 drift is
/// reported, not asserted here: half a minute on a shared machine says little about it; the
/// 30-minute figure is in the README.)
#[test]
fn bench_soak_samples_memory_and_step_times_and_keeps_them_bounded() {
    let bench = Service::start(
        "vcu",
        &[
            "bench",
            "soak",
            "--minutes",
            "0.5",
            "--sample-s",
            "5",
            "--json",
        ],
    );
    let r = json(&bench.finish(Duration::from_secs(120)));
    let samples = r["samples"].as_array().expect("samples");
    assert_eq!(samples.len(), 6, "{r}");
    for s in samples {
        assert!(s["rss_kib"].as_u64().expect("rss") > 1000, "{s}");
        assert!(s["vcu"]["step_p99_ms"].as_f64().expect("p99") > 0.0, "{s}");
        assert!(s["vcu"]["steps"].as_u64().expect("steps") >= 400, "{s}");
    }
    // The faults were on: the proxies dropped and damaged datagrams, the VCU refused some.
    let last = &samples[5];
    assert!(
        last["estimates"]["lost"].as_u64().expect("lost") > 0,
        "{last}"
    );
    assert!(
        last["vcu"]["rejected"].as_u64().expect("rejected") > 0,
        "{last}"
    );
    let g = &r["goals"];
    assert_eq!(g["rss_growth_met"], true, "{g}");
    assert_eq!(g["off_track_steps"], 0, "{g}");
    assert!(
        g["p99_drift_ratio"].as_f64().expect("ratio").is_finite(),
        "{g}"
    );
}
