//! `racecars-sim` as a separate process over loopback: commands in, estimates or truth out.

use racecars_integration::{Service, repo_file};
use racecars_protocol::{Command, Encoder, Message, Receiver, StateEstimate, Timestamp, Truth};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn socket() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    s
}

fn sim_args<'a>(me: &'a str, extra: &[&'a str], car: &'a str, track: &'a str) -> Vec<&'a str> {
    let mut v = vec![
        "--car",
        car,
        "--track",
        track,
        "--listen",
        "127.0.0.1:0",
        "--send-to",
        me,
    ];
    v.extend_from_slice(extra);
    v
}

struct Peer {
    sock: UdpSocket,
    enc: Encoder,
    rx: Receiver,
    buf: Vec<u8>,
}

impl Peer {
    fn new() -> Peer {
        Peer {
            sock: socket(),
            enc: Encoder::with_random_sender(None),
            rx: Receiver::new(None, 4),
            buf: vec![0; racecars_protocol::MAX_DATAGRAM_LEN],
        }
    }
    fn addr(&self) -> String {
        self.sock.local_addr().expect("addr").to_string()
    }
    fn recv(&mut self) -> Option<Message> {
        let mut b = [0u8; 2048];
        let (n, _) = self.sock.recv_from(&mut b).ok()?;
        self.rx.receive(&b[..n]).map(|(_, m)| m)
    }
    fn command(&mut self, to: std::net::SocketAddr, steering: f64, duty: f64, answers: u64) {
        let cmd = Command {
            seq: self.enc.next_seq(),
            steering,
            duty_cycle: duty,
            estimate_seq: answers,
            issue_time: Timestamp(0),
        };
        let n = self
            .enc
            .encode(&Message::Command(cmd), &mut self.buf)
            .expect("encode");
        self.sock.send_to(&self.buf[..n], to).expect("send");
    }
}

fn car() -> String {
    repo_file("configs/cars/orca.toml").display().to_string()
}
fn track() -> String {
    repo_file("configs/tracks/default.csv")
        .display()
        .to_string()
}

/// Real time, fake VPU: commands drive the car forward; when they stop, the failsafe cuts the
/// motor and the car slows down.
#[test]
fn fake_vpu_in_real_time_follows_commands_and_fails_safe() {
    let mut peer = Peer::new();
    let (car, track) = (car(), track());
    let me = peer.addr();
    let sim = Service::start(
        "racecars-sim",
        &sim_args(&me, &["--duration", "3", "--json"], &car, &track),
    );
    let sim_addr = sim.listening_addr();
    let mut estimates: Vec<StateEstimate> = Vec::new();
    let wall = Instant::now();
    while wall.elapsed() < Duration::from_secs(10) {
        let Some(msg) = peer.recv() else {
            if estimates.len() > 10 {
                break; // the run ended
            }
            continue;
        };
        let Message::StateEstimate(e) = msg else {
            panic!("fake-vpu sent {msg:?}")
        };
        // Drive for the first 1.5 s of simulation time, then go silent.
        if e.capture_time.as_secs_f64() < 1.5 {
            peer.command(sim_addr, 0.0, 0.4, e.frame_seq);
        }
        estimates.push(e);
    }
    let out = sim.finish(Duration::from_secs(10));
    let summary: serde_json::Value = serde_json::from_str(&out).expect("JSON summary");
    assert!(
        estimates.len() > 100,
        "got {} estimates in 3 s at 100 Hz",
        estimates.len()
    );
    assert!(
        estimates
            .windows(2)
            .all(|w| w[1].frame_seq > w[0].frame_seq)
    );
    let at = |t: f64| {
        estimates
            .iter()
            .min_by(|a, b| {
                (a.capture_time.as_secs_f64() - t)
                    .abs()
                    .total_cmp(&(b.capture_time.as_secs_f64() - t).abs())
            })
            .expect("estimates")
    };
    let (e0, e1, e3) = (at(0.0), at(1.5), at(2.9));
    // D = 0.4 for 1.5 s: the ORCA car reaches well over 0.5 m/s (its top speed at D = 0.4 is
    // about 1.4 m/s) and travels forward along its start heading.
    assert!(e1.vx > 0.5, "speed after 1.5 s of D = 0.4: {}", e1.vx);
    let (dx, dy) = (e1.pose.x - e0.pose.x, e1.pose.y - e0.pose.y);
    let along = dx * e0.pose.yaw.cos() + dy * e0.pose.yaw.sin();
    assert!(along > 0.3, "moved {along} m forward");
    // Commands stopped at 1.5 s; 0.2 s later the failsafe cut the motor: slower at 2.9 s.
    assert!(
        e3.vx < e1.vx - 0.05,
        "failsafe: {} at 2.9 s vs {} at 1.5 s",
        e3.vx,
        e1.vx
    );
    assert!(
        summary["failsafe_events"]
            .as_u64()
            .expect("failsafe_events")
            >= 1
    );
    assert!(summary["commands"].as_u64().expect("commands") > 50);
    assert!((summary["sim_time_s"].as_f64().expect("sim_time_s") - 3.0).abs() < 0.01);
}

/// Lock-step: every estimate is answered, simulation time moves in exact 10 ms frames, and the
/// run ends at the set duration however slowly the controller answers.
#[test]
fn lockstep_waits_for_each_command() {
    let mut peer = Peer::new();
    let (car, track) = (car(), track());
    let me = peer.addr();
    let sim = Service::start(
        "racecars-sim",
        &sim_args(
            &me,
            &["--clock", "lockstep", "--duration", "2", "--json"],
            &car,
            &track,
        ),
    );
    let sim_addr = sim.listening_addr();
    let mut times = Vec::new();
    let wall = Instant::now();
    while times.len() < 200 && wall.elapsed() < Duration::from_secs(30) {
        match peer.recv() {
            Some(Message::StateEstimate(e)) => {
                times.push(e.capture_time.as_secs_f64());
                // A slow controller: lock-step must wait for it.
                if times.len() % 50 == 0 {
                    std::thread::sleep(Duration::from_millis(30));
                }
                peer.command(sim_addr, 0.1, 0.3, e.frame_seq);
            }
            Some(other) => panic!("unexpected {other:?}"),
            None => {}
        }
    }
    let summary: serde_json::Value =
        serde_json::from_str(&sim.finish(Duration::from_secs(10))).expect("JSON summary");
    assert_eq!(times.len(), 200, "one estimate per 10 ms frame over 2 s");
    for (k, t) in times.iter().enumerate() {
        assert!((t - k as f64 * 0.01).abs() < 1e-6, "frame {k} at {t}");
    }
    assert_eq!(summary["lockstep_timeouts"].as_u64(), Some(0));
    assert_eq!(summary["commands"].as_u64(), Some(200));
    assert_eq!(summary["failsafe_events"].as_u64(), Some(0));
}

/// Truth mode with obstacle cars: all cars are in every Truth, the moving one at its speed.
#[test]
fn truth_mode_carries_the_obstacles() {
    let mut peer = Peer::new();
    let dir = std::env::temp_dir().join(format!("racecars-sim-truth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let cfg = dir.join("sim.toml");
    std::fs::write(
        &cfg,
        "[[obstacles]]\ns_m = 1.0\nspeed_mps = 0.25\n\n[[obstacles]]\ns_m = 3.0\noffset_m = 0.1\n",
    )
    .expect("write config");
    let cfg = cfg.display().to_string();
    let (car, track) = (car(), track());
    let me = peer.addr();
    let sim = Service::start(
        "racecars-sim",
        &sim_args(
            &me,
            &[
                "--mode",
                "truth",
                "--truth-rate",
                "50",
                "--duration",
                "1",
                "--config",
                &cfg,
            ],
            &car,
            &track,
        ),
    );
    let mut truths: Vec<Truth> = Vec::new();
    let wall = Instant::now();
    while wall.elapsed() < Duration::from_secs(10) {
        match peer.recv() {
            Some(Message::Truth(t)) => truths.push(t),
            Some(other) => panic!("unexpected {other:?}"),
            None if truths.len() > 10 => break,
            None => {}
        }
    }
    sim.finish(Duration::from_secs(10));
    assert!(truths.len() >= 40, "50 Hz for 1 s: {} truths", truths.len());
    let first = &truths[0];
    let last = truths.last().expect("truths");
    assert_eq!(first.cars.len(), 3);
    assert_eq!(first.cars[0].id, 0);
    let moved = |i: usize| {
        let (a, b) = (first.cars[i].pose, last.cars[i].pose);
        ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt()
    };
    let dt = last.sim_time.seconds_since(first.sim_time);
    // The moving obstacle covers 0.25 m/s * dt along the centre line; the chord is a little
    // shorter on a bend: within 5 %.
    assert!(
        (moved(1) - 0.25 * dt).abs() < 0.05 * 0.25 * dt,
        "moved {} in {dt} s",
        moved(1)
    );
    assert!(moved(2) < 1e-9, "the parked obstacle stays");
    let _ = std::fs::remove_dir_all(&dir);
}
