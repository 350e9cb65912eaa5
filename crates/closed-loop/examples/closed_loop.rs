//! A closed-loop run on the simulator, for tuning:
//! `cargo run --release -p racecars-closed-loop --example closed_loop -- CAR TRACK PRESET SPEED SECONDS [slip|kinematic] [N]`
//! e.g. `-- thesis.toml default.csv constant_low 0.5 20 slip` (PRESET: a name in
//! `configs/controllers/` or a path).

use racecars_closed_loop::{RunStats, car, preset, run, track, world_at};
use racecars_nmpc::{KinematicNmpc, SlipNmpc};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let get = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_string());
    let car = car(&get(1, "thesis.toml"));
    let trk = track(&get(2, "default.csv"));
    let name = get(3, "constant_low");
    let mut p = if name.contains('/') {
        racecars_nmpc::Preset::from_file(&name).unwrap()
    } else {
        preset(&name)
    };
    let speed: f64 = get(4, "0.5").parse().unwrap();
    let secs: f64 = get(5, "20").parse().unwrap();
    let model = get(6, "slip");
    if let Some(n) = a.get(7) {
        p.horizon = n.parse().unwrap();
    }
    let steps = (secs / p.sample_time_s).round() as usize;
    let mut world = world_at(&car, trk.clone(), 0.0, 0.0, 0.0, 0.0);
    let st = if model == "slip" {
        let mut nmpc = SlipNmpc::new(&car, &p).unwrap();
        run(&mut nmpc, &mut world, &trk, speed, steps, |_, _, _| {})
    } else {
        let mut nmpc = KinematicNmpc::new(&car, &p).unwrap();
        run(&mut nmpc, &mut world, &trk, speed, steps, |_, _, _| {})
    };
    let mut t = st.step_us.clone();
    t.sort_by(f64::total_cmp);
    let pct = |q: f64| t[((t.len() - 1) as f64 * q) as usize];
    let it: Vec<f64> = st.qp_iterations.iter().map(|&i| i as f64).collect();
    println!(
        "{model} N {} steps {}: E_rr mean {:.2} cm max {:.2} cm, |lateral| mean {:.2} cm max {:.2} cm, off-track steps {}, not solved {}, stopped {}",
        p.horizon,
        st.steps,
        100.0 * st.mean_err(),
        100.0 * RunStats::max_abs(&st.err),
        100.0 * RunStats::mean(&st.lateral.iter().map(|v| v.abs()).collect::<Vec<_>>()),
        100.0 * RunStats::max_abs(&st.lateral),
        st.off_track_steps,
        st.not_solved,
        st.stopped
    );
    println!(
        "laps {:?}, progress {:.3}, mean speed {:.3} m/s, QP iterations mean {:.1} max {} (square-root {}), step median {:.0} us p99 {:.0} us max {:.0} us",
        st.lap_times,
        st.progress,
        RunStats::mean(&st.speed),
        RunStats::mean(&it),
        st.qp_iterations.iter().max().unwrap(),
        st.square_root_iterations,
        pct(0.5),
        pct(0.99),
        t[t.len() - 1]
    );
}
