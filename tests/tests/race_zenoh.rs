//! The races of tests/tests/race.rs over Zenoh on loopback (`--transport zenoh`), every unit a
//! separate process, in real time: three ORCA cars at 70 %, 85 % and 100 % of the speed limit,
//! slowest on pole. From the simulator's fake VPU (four processes: the simulator puts the
//! estimates on `<prefix>/<track>/estimates`, each VCU puts its commands on
//! `.../car/<k>/command`), and from pixels (five: the simulator puts the truth on `.../truth`,
//! the VPU tracks the cars and puts the estimates).
//!
//! Compiled only with this crate's `zenoh` feature, and the binaries must have been built with
//! theirs (`scripts/zenoh` does both). The sessions are hermetic: multicast scouting off, the
//! simulator listening on a free tcp/127.0.0.1 port, the others connecting to it (and to each
//! other, as zenoh's gossip tells them), and a track name of the test's own.
//!
//! Asserted: what tests/tests/race.rs asserts of a race. Reported, not asserted: each VCU's
//! estimate-in-to-command-out p99 (the goal is <= 2 ms with 3 cars over Zenoh).
#![cfg(feature = "zenoh")]

use racecars_integration::{Service, check_race, repo_file, temp_dir};
use std::path::{Path, PathBuf};
use std::time::Duration;

const PACES: [f64; 3] = [0.7, 0.85, 1.0];

/// One race at a time (see tests/tests/race.rs).
static ONE_RACE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn free_tcp_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port()
}

/// The simulator's config (it listens) and everyone else's (they connect), in `dir`.
fn zenoh_configs(dir: &Path) -> (PathBuf, PathBuf) {
    let port = free_tcp_port();
    let hub = dir.join("zenoh-sim.toml");
    std::fs::write(
        &hub,
        format!(
            "mode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\nmulticast_scouting = false\n"
        ),
    )
    .expect("writing the simulator's zenoh config");
    let peer = dir.join("zenoh.toml");
    std::fs::write(
        &peer,
        format!(
            "mode = \"peer\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\n\
             listen = [\"tcp/127.0.0.1:0\"]\nmulticast_scouting = false\n"
        ),
    )
    .expect("writing the peers' zenoh config");
    (hub, peer)
}

fn zenoh_args(config: &Path, track: &str) -> Vec<String> {
    vec![
        "--transport".into(),
        "zenoh".into(),
        "--zenoh-config".into(),
        config.display().to_string(),
        "--zenoh-track".into(),
        track.into(),
    ]
}

fn start(name: &str, args: Vec<String>) -> Service {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    Service::start(name, &args)
}

fn vcu(k: usize, config: &Path, track: &str) -> Service {
    let mut args = vec![
        "run".to_string(),
        "--config".into(),
        repo_file("configs/race/vcu.toml").display().to_string(),
        "--car-id".into(),
        k.to_string(),
        "--pace".into(),
        PACES[k].to_string(),
        "--json".into(),
    ];
    args.extend(zenoh_args(config, track));
    start("vcu", args)
}

fn sim(mode: &str, config: &Path, track: &str) -> Service {
    let mut args = vec![
        "--cars".to_string(),
        "3".into(),
        "--race-laps".into(),
        "2".into(),
        "--config".into(),
        repo_file("configs/race/sim.toml").display().to_string(),
        "--mode".into(),
        mode.into(),
        "--clock".into(),
        "realtime".into(),
        "--json".into(),
    ];
    args.extend(zenoh_args(config, track));
    let s = start("racecars-sim", args);
    s.wait_for_stderr("publishing on zenoh", Duration::from_secs(30));
    s
}

#[test]
fn three_cars_race_over_zenoh_from_the_fake_vpu() {
    let _one = ONE_RACE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("race", "zenoh-fake");
    let (hub, peer) = zenoh_configs(&dir);
    let track = format!("test-fake-{}", std::process::id());
    let sim = sim("fake-vpu", &hub, &track);
    let vcus: Vec<Service> = (0..3).map(|k| vcu(k, &peer, &track)).collect();
    let out = sim.finish(Duration::from_secs(120));
    let summary: serde_json::Value = serde_json::from_str(&out).expect("sim summary");
    check_race("zenoh, fake VPU", &summary, vcus, 2);
}

#[test]
fn three_cars_race_over_zenoh_from_pixels() {
    let _one = ONE_RACE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("race", "zenoh-pixels");
    let (hub, peer) = zenoh_configs(&dir);
    let track = format!("test-pixels-{}", std::process::id());
    let sim = sim("truth", &hub, &track);
    let mut args = vec![
        "run".to_string(),
        "--config".into(),
        repo_file("configs/race/vpu.toml").display().to_string(),
        "--json".into(),
    ];
    args.extend(zenoh_args(&peer, &track));
    let vpu = start("vpu", args);
    let vcus: Vec<Service> = (0..3).map(|k| vcu(k, &peer, &track)).collect();
    let out = sim.finish(Duration::from_secs(120));
    let summary: serde_json::Value = serde_json::from_str(&out).expect("sim summary");
    vpu.terminate();
    let v: serde_json::Value =
        serde_json::from_str(&vpu.finish(Duration::from_secs(20))).expect("vpu summary");
    assert!(v["sent"].as_u64().unwrap() > 300, "{v:#}");
    check_race("zenoh, pixels", &summary, vcus, 2);
}
