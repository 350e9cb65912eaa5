//! Helpers for the integration tests: the binaries that `cargo test --workspace` built, started
//! as separate processes on loopback with ephemeral ports.

pub mod browser;
pub mod faults;
pub mod http;
/// The fault proxy (its own crate, shared with `vcu bench soak`).
pub use racecars_faultproxy as proxy;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh directory `racecars-<kind>-<name>-<pid>` in the system's temp dir (emptied first).
pub fn temp_dir(kind: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("racecars-{kind}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// A file of the repository, by its path from the root.
pub fn repo_file(rel: &str) -> PathBuf {
    repo_root().join(rel)
}

/// Writes `dir/vcu.toml`, a `vcu run` config on the default track with the ORCA car and
/// `constant_mid`: `extra` at the top level, `[net] listen = listen`, then `tail` (more
/// sections); returns its path.
pub fn write_vcu_config(dir: &std::path::Path, extra: &str, listen: &str, tail: &str) -> String {
    let p = dir.join("vcu.toml");
    let text = format!(
        "track = {:?}\ncar = {:?}\npreset = \"constant_mid\"\n{extra}\n[net]\nlisten = \"{listen}\"\n{tail}\n",
        repo_file("configs/tracks/default.csv")
            .display()
            .to_string(),
        repo_file("configs/cars/orca.toml").display().to_string(),
    );
    std::fs::write(&p, text).expect("write config");
    p.display().to_string()
}

/// A test thread that stands in for the network or times the services (a proxy, a clock)
/// runs ahead of ordinary work where the system allows it, as the services do
/// (`racecars_transport::priority`): on a busy machine its own delays must not be what the test
/// measures.
pub fn prefer_this_thread() {
    let _ = racecars_transport::priority::set_this_thread_nice(
        racecars_transport::priority::SERVICE_NICE,
    );
}

/// Path of a workspace binary in the target directory the tests were built into. Cargo does
/// not build other packages' binaries for a test, so `scripts/test` runs
/// `cargo build --workspace --bins --tests` first; do the same when running these tests by hand.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current test executable");
    // target/<profile>/deps/<test> -> target/<profile>/<name>; a binary such as
    // racecars-faults is in target/<profile> itself.
    let mut dir = exe.parent().expect("target directory");
    if dir.ends_with("deps") {
        dir = dir.parent().expect("target directory");
    }
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not found: run `cargo build --workspace --bins --tests` first (scripts/test does)",
        path.display()
    );
    path
}

/// `racecars-sim` in real time as a fake VPU: estimates to `send_to`, commands taken on an
/// ephemeral port (`listening_addr`), the JSON summary at exit; `extra` arguments appended.
pub fn start_fake_vpu(send_to: &str, extra: &[&str]) -> Service {
    let mut args = vec![
        "--clock",
        "realtime",
        "--mode",
        "fake-vpu",
        "--listen",
        "127.0.0.1:0",
        "--send-to",
        send_to,
        "--json",
    ];
    args.extend_from_slice(extra);
    Service::start("racecars-sim", &args)
}

/// A child process that is killed when dropped (a failing test leaves nothing running).
pub struct Service {
    /// The process.
    pub child: Child,
    /// Lines it printed on stderr so far (read by a thread).
    pub stderr: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Service {
    /// Start `binary(name)` with `args` from the repository root, stdout piped.
    pub fn start(name: &str, args: &[&str]) -> Service {
        let mut child = Command::new(binary(name))
            .args(args)
            .current_dir(repo_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        let stderr = child.stderr.take().expect("stderr piped");
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                sink.lock().expect("stderr lines").push(line);
            }
        });
        Service {
            child,
            stderr: lines,
        }
    }

    /// Wait (up to `timeout`) for a stderr line containing `marker`, and return the text after
    /// the marker up to the next comma or the end of the line.
    pub fn wait_for_stderr(&self, marker: &str, timeout: Duration) -> String {
        let until = Instant::now() + timeout;
        loop {
            if let Some(v) = self
                .stderr
                .lock()
                .expect("stderr lines")
                .iter()
                .find_map(|l| {
                    l.find(marker).map(|i| {
                        let rest = &l[i + marker.len()..];
                        rest.split(',').next().unwrap_or("").trim().to_string()
                    })
                })
            {
                return v;
            }
            assert!(
                Instant::now() < until,
                "no stderr line with {marker:?}: {:?}",
                self.stderr
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// SIGTERM: the services end cleanly on it (a stop to the car, the report on stdout).
    pub fn terminate(&self) {
        // SAFETY: kill(2) on our own child's pid with a signal number touches no memory.
        let r = unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        assert_eq!(r, 0, "SIGTERM to {}", self.child.id());
    }

    /// SIGKILL and wait: the process ends with no chance to clean up (a crash, `kill -9`).
    pub fn kill(&mut self) {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
    }

    /// The address the simulator (or another service) printed as `listening on ADDR`.
    pub fn listening_addr(&self) -> SocketAddr {
        self.wait_for_stderr("listening on ", Duration::from_secs(20))
            .parse()
            .expect("a socket address after `listening on`")
    }

    /// Wait for exit (up to `timeout`) and return stdout; panics on a non-zero exit.
    pub fn finish(self, timeout: Duration) -> String {
        let (status, out, err) = self.outcome(timeout);
        assert!(status.success(), "exit {status}; stderr: {err:?}");
        out
    }

    /// Wait for exit (up to `timeout`): the status, stdout and the stderr lines, whatever the
    /// status (for tests of refusals).
    pub fn outcome(mut self, timeout: Duration) -> (std::process::ExitStatus, String, Vec<String>) {
        let until = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("waiting") {
                let mut out = String::new();
                if let Some(mut s) = self.child.stdout.take() {
                    use std::io::Read;
                    let _ = s.read_to_string(&mut out);
                }
                // The reader thread may still hold the last lines: give it a moment.
                std::thread::sleep(Duration::from_millis(50));
                let err = self.stderr.lock().expect("stderr lines").clone();
                return (status, out, err);
            }
            assert!(
                Instant::now() < until,
                "process did not finish in {timeout:?}; stderr: {:?}",
                self.stderr
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// The checks of every race test (tests/tests/race.rs, race_zenoh.rs): what a race must do
/// whatever the racing (the module docs of race.rs say which and why), then each VCU stopped
/// and its report checked; each car's figures and each VCU's estimate-in-to-command-out
/// latency printed under `what`.
pub fn check_race(what: &str, summary: &serde_json::Value, vcus: Vec<Service>, laps: u64) {
    let race = &summary["race"];
    assert_eq!(race["phase"], "finished", "{race:#}");
    let cars = race["cars"].as_array().expect("cars");
    assert_eq!(cars.len(), 3);
    for c in cars {
        // Every car left the grid and drove a lap (one that left the track for good after a
        // contact does not finish: that is the racing's figure, reported, not asserted).
        assert!(!c["laps"].as_array().expect("laps").is_empty(), "{c:#}");
        eprintln!(
            "{what}: car {}: position {}, laps {}, contacts {}, off-track steps {}, overtakes {}",
            c["id"],
            c["finish_position"],
            c["laps"],
            c["contacts"],
            c["off_track_steps"],
            c["overtakes"]
        );
    }
    let sum = |k: &str| cars.iter().map(|c| c[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!(sum("overtakes"), sum("overtaken"));
    // The winner took the flag after the race's laps, and on a slow-to-fast grid someone
    // passed.
    assert_eq!(cars[0]["finished"], true, "{race:#}");
    assert_eq!(
        cars[0]["laps"].as_array().unwrap().len() as u64,
        laps,
        "{race:#}"
    );
    assert!(sum("overtakes") >= 1, "{race:#}");
    for (k, v) in vcus.into_iter().enumerate() {
        v.terminate();
        let out = v.finish(Duration::from_secs(20));
        let r: serde_json::Value = serde_json::from_str(&out).expect("vcu report");
        assert_eq!(r["car_id"].as_u64(), Some(k as u64));
        assert!(
            r["other_car_estimates"].as_u64().unwrap() > 100,
            "car {k}'s VCU saw the other cars' estimates: {}",
            r["other_car_estimates"]
        );
        assert!(r["commands"].as_u64().unwrap() > 100, "{r:#}");
        let p = &r["phases_ms"]["estimate_in_to_command_out"];
        eprintln!(
            "{what}: VCU {k} estimate in to command out: median {} ms, p99 {} ms, \
             max {} ms",
            p["median"], p["p99"], p["max"]
        );
    }
}
