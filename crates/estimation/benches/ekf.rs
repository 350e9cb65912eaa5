//! `cargo bench -p racecars-estimation [-- --json]`: what the EKF costs a control step, as a
//! table (median, p99, max): fusing a pose in order, three frames arriving newest first
//! (each late one fused in place and the newer ones again), and a frame fused with the state predicted 10 and 30 ms ahead (a
//! control step's whole cost at 100 and at 30 frames/s). A plain timing loop: warm-up, then 5000 timed calls, sorted.

use racecars_estimation::{Ekf, EkfConfig, Pose};
use racecars_model::CarParams;
use std::hint::black_box;
use std::time::Instant;

fn pose(k: usize) -> Pose {
    let th = k as f64 * 0.02;
    Pose {
        x: 0.5 * th.sin(),
        y: 0.5 * (1.0 - th.cos()),
        yaw: th,
    }
}

/// A filter with full buffers, the car on a 0.5 m circle at 1 m/s.
fn warmed() -> Ekf {
    let mut ekf = Ekf::new(&CarParams::orca(), EkfConfig::default());
    for k in 0..500 {
        let t = k as f64 * 0.01;
        ekf.on_command(t, 0.12, 0.3);
        ekf.on_pose(t, pose(k), Some([1.0, 0.0, 2.0]));
    }
    ekf
}

fn percentiles(mut t: Vec<f64>) -> (f64, f64, f64) {
    t.sort_by(f64::total_cmp);
    let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), t[t.len() - 1])
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let runs = 5000;
    let mut rows = Vec::new();
    let mut case = |name: &str, f: &mut dyn FnMut(&mut Ekf, usize)| {
        let mut ekf = warmed();
        let mut t = Vec::with_capacity(runs);
        for k in 0..runs + 200 {
            let t0 = Instant::now();
            f(&mut ekf, 500 + k);
            if k >= 200 {
                t.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let (median, p99, max) = percentiles(t);
        rows.push((name.to_string(), median, p99, max));
    };
    case("fuse a pose (in order)", &mut |e, k| {
        let t = k as f64 * 0.01;
        e.on_command(t, 0.12, 0.3);
        black_box(e.on_pose(t, pose(k), None));
    });
    case("3 frames arriving newest first", &mut |e, k| {
        // Frames 3k, 3k+1, 3k+2 arrive in reverse: the second and third are fused in place
        // and the newer ones again on top (1 + 2 + 3 updates).
        let j = 3 * k;
        let t = j as f64 * 0.01;
        for i in 0..3 {
            e.on_command(t + 0.01 * i as f64, 0.12, 0.3);
        }
        e.on_pose(t + 0.02, pose(j + 2), None);
        e.on_pose(t + 0.01, pose(j + 1), None);
        black_box(e.on_pose(t, pose(j), None));
    });
    case("a frame fused and the state 10 ms ahead", &mut |e, k| {
        let t = k as f64 * 0.01;
        e.on_command(t, 0.12, 0.3);
        e.on_pose(t, pose(k), None);
        black_box(e.state_at(t + 0.01));
    });
    case("a frame fused and the state 30 ms ahead", &mut |e, k| {
        let t = k as f64 * 0.01;
        e.on_command(t, 0.12, 0.3);
        e.on_pose(t, pose(k), None);
        black_box(e.state_at(t + 0.03));
    });
    if json {
        let v: Vec<_> = rows
            .iter()
            .map(|(c, m, p, x)| serde_json::json!({"case": c, "median_ms": m, "p99_ms": p, "max_ms": x}))
            .collect();
        println!("{}", serde_json::json!({ "rows": v }));
    } else {
        println!(
            "  {:<42} {:>10} {:>10} {:>10}",
            "case", "median ms", "p99 ms", "max ms"
        );
        for (c, m, p, x) in &rows {
            println!("  {c:<42} {m:>10.4} {p:>10.4} {x:>10.4}");
        }
    }
}
