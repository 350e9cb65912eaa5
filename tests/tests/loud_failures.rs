//! Issue 13's failures that were silent, each refused or warned about while the service runs:
//! insecure exposure without a key, a serial port that cannot be opened, no estimate, a key
//! mismatch, and settings that used to get through (zero counts, negative durations, zero
//! frames, a start off the track).

use racecars_integration::{Service, write_vcu_config};
use racecars_protocol::{
    Encoder, Key, MAX_DATAGRAM_LEN, Message, ObstacleList, Pose, StateEstimate, Timestamp,
    TrackingStatus,
};
use std::net::UdpSocket;
use std::time::Duration;

fn temp_dir(name: &str) -> std::path::PathBuf {
    racecars_integration::temp_dir("loud", name)
}

fn refused(name: &str, args: &[&str]) -> String {
    let (status, out, err) = Service::start(name, args).outcome(Duration::from_secs(60));
    assert!(!status.success(), "{name} {args:?} ran: {out}");
    assert!(out.is_empty(), "nothing on stdout: {out}");
    err.join("\n")
}

#[test]
fn without_a_key_nothing_binds_or_sends_beyond_loopback() {
    let dir = temp_dir("exposure");
    let cfg = write_vcu_config(&dir, "duration_s = 0.3", "0.0.0.0:0", "");
    let err = refused("vcu", &["run", "--config", &cfg, "--json"]);
    assert!(
        err.contains("net.listen") && err.contains("--insecure") && err.contains("vcu.toml"),
        "{err}"
    );
    // With --insecure it runs, and says so once at start.
    let (status, out, err) =
        Service::start("vcu", &["run", "--config", &cfg, "--json", "--insecure"])
            .outcome(Duration::from_secs(60));
    assert!(status.success(), "{err:?}");
    assert!(out.contains("\"alarms\""), "{out}");
    let warned = err.iter().filter(|l| l.contains("--insecure")).count();
    assert_eq!(warned, 1, "{err:?}");
    // The simulator and the VPU refuse the same.
    let err = refused(
        "racecars-sim",
        &[
            "--listen",
            "0.0.0.0:0",
            "--send-to",
            "127.0.0.1:9",
            "--duration",
            "0.2",
        ],
    );
    assert!(
        err.contains("--listen") && err.contains("--insecure"),
        "{err}"
    );
    let err = refused(
        "vpu",
        &["run", "--send-to", "192.0.2.1:7702", "--frames", "1"],
    );
    assert!(
        err.contains("--send-to = 192.0.2.1:7702") && err.contains("--insecure"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_serial_port_that_cannot_be_opened_is_an_error_unless_reconnect() {
    let dir = temp_dir("serial");
    let missing = dir.join("no-such-tty");
    let link = format!(
        "[link]\nkind = \"serial\"\n[link.serial]\npath = {:?}\n",
        missing.display().to_string()
    );
    let cfg = write_vcu_config(&dir, "duration_s = 1.5", "127.0.0.1:0", &link);
    let err = refused("vcu", &["run", "--config", &cfg, "--json"]);
    assert!(
        err.contains("link.serial.path") && err.contains("no-such-tty"),
        "{err}"
    );
    // reconnect = true: it runs, warns while it runs, and the report names the drops.
    let cfg = write_vcu_config(
        &dir,
        "duration_s = 1.5",
        "127.0.0.1:0",
        &format!("{link}reconnect = true\n"),
    );
    let (status, out, err) = Service::start("vcu", &["run", "--config", &cfg, "--json"])
        .outcome(Duration::from_secs(60));
    assert!(status.success(), "{err:?}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let alarms = v["alarms"].as_array().expect("alarms");
    let dropped = alarms
        .iter()
        .find(|a| a["cause"] == "link_dropped")
        .unwrap_or_else(|| panic!("no link_dropped alarm: {v}"));
    assert_eq!(dropped["count"], v["link_stats"]["dropped"], "{v}");
    assert!(dropped["count"].as_u64().unwrap() > 100, "{v}");
    // 1.5 s of no estimate either: both named, and warned about while it ran (at most one
    // warning a second per cause: two or three in 1.5 s).
    assert!(alarms.iter().any(|a| a["cause"] == "no_estimate"), "{v}");
    let drops = err
        .iter()
        .filter(|l| l.contains("commands dropped"))
        .count();
    assert!((1..=3).contains(&drops), "{drops} warnings: {err:?}");
    assert!(err.iter().any(|l| l.contains("no estimate yet")), "{err:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn keyed_estimates_at_a_vcu_without_the_key_are_warned_about_while_it_runs() {
    let dir = temp_dir("key");
    let cfg = write_vcu_config(
        &dir,
        "duration_s = 2.0",
        "127.0.0.1:0",
        "[link]\nkind = \"dry-run\"\n",
    );
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json"]);
    let addr = vcu.listening_addr();
    let key = Key::from_hex("000102030405060708090a0b0c0d0e0f").unwrap();
    let mut tx = Encoder::with_random_sender(Some(key));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    for i in 0..50u64 {
        let e = Message::StateEstimate(StateEstimate {
            frame_seq: i,
            capture_time: Timestamp(i),
            send_time: Timestamp(i),
            pose: Pose::default(),
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            variances: [0.0; 6],
            status: TrackingStatus::Tracking,
            obstacles: ObstacleList::new(),
            confidence: 1.0,
            car_id: 0,
        });
        let n = tx.encode(&e, &mut buf).unwrap();
        sock.send_to(&buf[..n], addr).unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let (status, out, err) = vcu.outcome(Duration::from_secs(30));
    assert!(status.success(), "{err:?}");
    assert!(
        err.iter().any(|l| l.contains("rejected for their tag")),
        "{err:?}"
    );
    let v: serde_json::Value = serde_json::from_str(&out).expect("JSON");
    let a = v["alarms"]
        .as_array()
        .expect("alarms")
        .iter()
        .find(|a| a["cause"] == "rejected_key")
        .cloned()
        .unwrap_or_else(|| panic!("{v}"));
    assert_eq!(a["count"], 50, "{v}");
    assert_eq!(v["datagrams"]["no_key"], 50, "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn settings_that_used_to_get_through_are_refused() {
    let err = refused("racecars-sim", &["--duration=-1"]);
    assert!(err.contains("--duration"), "{err}");
    let err = refused("racecars-sim", &["--laps", "0"]);
    assert!(err.contains("--laps"), "{err}");
    let err = refused("vpu", &["run", "--frames", "0"]);
    assert!(err.contains("--frames"), "{err}");
    let dir = temp_dir("settings");
    let sim_cfg = dir.join("sim.toml");
    std::fs::write(&sim_cfg, "[start]\noffset_m = 5.0\n").unwrap();
    let err = refused(
        "racecars-sim",
        &["--config", sim_cfg.to_str().unwrap(), "--duration", "0.1"],
    );
    assert!(err.contains("start.offset_m"), "{err}");
    let cal =
        "[link]\nkind = \"dry-run\"\n[link.serial.calibration]\nsteering_counts_per_rad = 0\n";
    let cfg = write_vcu_config(&dir, "duration_s = 0.2", "127.0.0.1:0", cal);
    let err = refused("vcu", &["run", "--config", &cfg]);
    assert!(
        err.contains("link.serial.calibration.steering_counts_per_rad"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
