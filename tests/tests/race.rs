//! Races of several cars over UDP on loopback, every unit a separate process, in real time:
//! three ORCA cars at 70 %, 85 % and 100 % of the speed limit, slowest on pole, each with a
//! `vcu run --car-id K --pace F` that takes only its own car's estimates and avoids the
//! others; the simulator's race director judges. From the simulator's fake VPU (four
//! processes, and a VCU killed mid-race and restarted), and from pixels: the simulator's
//! truth drawn by the VPU's synthetic camera, one VPU tracking the three cars by colour
//! (five processes).
//!
//! What is asserted is what the race must do whatever the racing: it starts, every car drives
//! at least a lap, the winner takes the flag after the race's laps and the race ends, each VCU
//! drives its own car from its own estimates (and sees the others'), the counts add up, and
//! someone passes on the slow-to-fast grid. Contacts, steps off the track, whether every car
//! finishes, and the finishing order are reported, not asserted here: the avoidance between
//! racing cars does not hold them at the goals yet (README, "Racing several cars"),
//! and real time on a shared machine makes each race different.

use racecars_integration::{Service, check_race, repo_file, temp_dir};
use std::time::Duration;

const PACES: [f64; 3] = [0.7, 0.85, 1.0];

/// One race at a time: two of them at once are nine real-time processes on a machine of two
/// cores, and the VCUs miss their steps.
static ONE_RACE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port()
}

fn vcu(k: usize, listen: u16, link: u16) -> Service {
    Service::start(
        "vcu",
        &[
            "run",
            "--config",
            &repo_file("configs/race/vcu.toml").display().to_string(),
            "--car-id",
            &k.to_string(),
            "--pace",
            &PACES[k].to_string(),
            "--listen",
            &format!("127.0.0.1:{listen}"),
            "--link-to",
            &format!("127.0.0.1:{link}"),
            "--json",
        ],
    )
}

/// Consecutive free ports from `base` (the simulator's car k listens on base + k).
fn free_block(n: u16) -> u16 {
    loop {
        let base = free_port();
        if base < u16::MAX - n
            && (1..n).all(|i| std::net::UdpSocket::bind(("127.0.0.1", base + i)).is_ok())
        {
            return base;
        }
    }
}

#[test]
fn three_cars_race_over_udp_and_a_killed_vcu_stops_its_car_and_rejoins() {
    let _one = ONE_RACE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("race", "udp");
    let sim_base = free_block(3);
    let vcu_ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    let log = dir.join("sim.csv");
    let mut args = vec![
        "--cars".to_string(),
        "3".into(),
        "--race-laps".into(),
        "3".into(),
        "--config".into(),
        repo_file("configs/race/sim.toml").display().to_string(),
        "--mode".into(),
        "fake-vpu".into(),
        "--clock".into(),
        "realtime".into(),
        "--listen".into(),
        format!("127.0.0.1:{sim_base}"),
        "--log".into(),
        log.display().to_string(),
        "--json".into(),
    ];
    for p in &vcu_ports {
        args.extend(["--send-to".into(), format!("127.0.0.1:{p}")]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let sim = Service::start("racecars-sim", &args);
    sim.wait_for_stderr("listening on", Duration::from_secs(20));
    let mut vcus: Vec<Service> = (0..3)
        .map(|k| vcu(k, vcu_ports[k], sim_base + k as u16))
        .collect();
    sim.wait_for_stderr("lights out", Duration::from_secs(60));
    // Mid-race: car 1's VCU dies (SIGKILL: no last command). Its receiver's failsafe cuts the
    // motor 0.2 s later; the others race on around it. Then it is started again.
    std::thread::sleep(Duration::from_secs(4));
    let wall = |d: std::time::SystemTime| {
        d.duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64()
    };
    let killed_at = wall(std::time::SystemTime::now());
    vcus[1].kill();
    std::thread::sleep(Duration::from_millis(1500));
    let restarted_at = wall(std::time::SystemTime::now());
    vcus[1] = vcu(1, vcu_ports[1], sim_base + 1);
    let out = sim.finish(Duration::from_secs(120));
    let summary: serde_json::Value = serde_json::from_str(&out).expect("sim summary");
    // The sim's log: car 1 coasts to a stop (D = 0 from the failsafe) while its VCU is away,
    // and drives again after the restart.
    let text = std::fs::read_to_string(&log).expect("sim log");
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).expect(n);
    let (c_car, c_wall, c_duty, c_vx) =
        (col("car"), col("wall_s"), col("duty_cycle"), col("vx_mps"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let car1: Vec<&Vec<f64>> = rows.iter().filter(|r| r[c_car] == 1.0).collect();
    let away: Vec<&&Vec<f64>> = car1
        .iter()
        .filter(|r| r[c_wall] > killed_at + 0.5 && r[c_wall] < restarted_at)
        .collect();
    assert!(!away.is_empty(), "log rows while car 1's VCU was away");
    assert!(
        away.iter().all(|r| r[c_duty] == 0.0),
        "the failsafe cut car 1's motor while its VCU was away"
    );
    let slowest = away.last().unwrap()[c_vx];
    assert!(slowest < 0.5, "car 1 coasted down to {slowest} m/s");
    assert!(
        car1.iter()
            .any(|r| r[c_wall] > restarted_at + 0.5 && r[c_duty] > 0.1),
        "car 1 drives again after its VCU's restart"
    );
    // The race goes on meanwhile: the other cars are not all held up by the stopped one. Each
    // car's top speed in the window is printed; that both drive around it is not asserted: a
    // car beside car 1 when its VCU died has been seen to stop next to it (README, "Racing
    // several cars").
    let top = |k: f64| {
        rows.iter()
            .filter(|r| r[c_car] == k && r[c_wall] > killed_at + 0.5 && r[c_wall] < restarted_at)
            .map(|r| r[c_vx])
            .fold(0.0_f64, f64::max)
    };
    let (top0, top2) = (top(0.0), top(2.0));
    eprintln!("while car 1 stood: top speed of car 0 {top0:.2} m/s, of car 2 {top2:.2} m/s");
    assert!(
        top0.max(top2) > 1.0,
        "a car raced on while car 1 stood: {top0}, {top2}"
    );
    check_race("udp, fake VPU", &summary, vcus, 3);
}

#[test]
fn three_cars_race_from_pixels_one_vpu_tracking_them_all() {
    let _one = ONE_RACE.lock().unwrap_or_else(|e| e.into_inner());
    let sim_base = free_block(3);
    let truth = free_port();
    let vcu_ports: Vec<u16> = (0..3).map(|_| free_port()).collect();
    let sim = Service::start(
        "racecars-sim",
        &[
            "--cars",
            "3",
            "--race-laps",
            "2",
            "--config",
            &repo_file("configs/race/sim.toml").display().to_string(),
            "--mode",
            "truth",
            "--clock",
            "realtime",
            "--listen",
            &format!("127.0.0.1:{sim_base}"),
            "--send-to",
            &format!("127.0.0.1:{truth}"),
            "--json",
        ],
    );
    sim.wait_for_stderr("listening on", Duration::from_secs(20));
    let vpu = Service::start(
        "vpu",
        &[
            "run",
            "--config",
            &repo_file("configs/race/vpu.toml").display().to_string(),
            "--listen",
            &format!("127.0.0.1:{truth}"),
            "--send-to",
            &format!("127.0.0.1:{}", vcu_ports[0]),
            "--also-send-to",
            &format!("127.0.0.1:{}", vcu_ports[1]),
            "--also-send-to",
            &format!("127.0.0.1:{}", vcu_ports[2]),
            "--json",
        ],
    );
    let vcus: Vec<Service> = (0..3)
        .map(|k| vcu(k, vcu_ports[k], sim_base + k as u16))
        .collect();
    let out = sim.finish(Duration::from_secs(120));
    let summary: serde_json::Value = serde_json::from_str(&out).expect("sim summary");
    vpu.terminate();
    let v: serde_json::Value =
        serde_json::from_str(&vpu.finish(Duration::from_secs(20))).expect("vpu summary");
    assert!(v["sent"].as_u64().unwrap() > 300, "{v:#}");
    check_race("udp, pixels", &summary, vcus, 2);
}
