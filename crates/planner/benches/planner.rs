//! `cargo bench -p racecars-planner`: the planner's timing figures, as a table (median, p99,
//! max per case, against the targets). `PLANNER_BENCH_JSON=1` (or `-- --json`) also prints
//! them as JSON. A plain timing loop: warm-up, then at least 200 timed calls, sorted.

use std::hint::black_box;
use std::time::Instant;

use racecars_model::CarParams;
use racecars_planner::geometry::{
    Corridor, GeometryOptimizer, GeometryWeights, HorizonEnds, IterationSettings,
};
use racecars_planner::qp::{QpSolver, SolverKind};
use racecars_planner::speed::SpeedProfiler;
use racecars_planner::{
    GlobalPlanner, HorizonPlanner, HorizonStart, Plan, PlannerConfig, VehicleLimits,
};
use racecars_track::{Track, Vec2};

struct Row {
    case: String,
    samples: usize,
    median_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    target: &'static str,
}

fn time(
    case: String,
    warmup: usize,
    runs: usize,
    target: &'static str,
    mut f: impl FnMut(usize),
) -> Row {
    for k in 0..warmup {
        f(k);
    }
    let mut t: Vec<f64> = (0..runs)
        .map(|k| {
            let t0 = Instant::now();
            f(k);
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    let pick = |q: f64| t[((q * (runs - 1) as f64).round() as usize).min(runs - 1)];
    Row {
        case,
        samples: runs,
        median_ms: pick(0.5),
        p99_ms: pick(0.99),
        max_ms: t[runs - 1],
        target,
    }
}

fn cars(track: &Track, n: usize) -> Vec<HorizonStart> {
    (0..n)
        .map(|k| {
            let s = track.length() * k as f64 / n as f64;
            let alpha = 0.3 + 0.4 * ((k * 7) % 11) as f64 / 10.0;
            let p = track.point_at(s, alpha);
            let t = track.tangent(s);
            HorizonStart {
                x: p.x,
                y: p.y,
                phi: t.y.atan2(t.x) + 0.1 * (((k * 3) % 5) as f64 - 2.0) / 2.0,
                vx: 0.8 + 0.1 * (k % 10) as f64,
            }
        })
        .collect()
}

fn main() {
    let json =
        std::env::var("PLANNER_BENCH_JSON").is_ok() || std::env::args().any(|a| a == "--json");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/tracks/");
    let track = racecars_track::from_file(format!("{root}default.csv"))
        .expect("default track")
        .track;
    let config = PlannerConfig::default();
    let car = CarParams::orca();
    let limits = VehicleLimits::new(&car, &config.speed).expect("limits");
    let mut rows = Vec::new();

    // 1. Global plan of the default track (9.25 m) at 2 cm: geometry (coarse start + full
    //    QPs, Clarabel) and the closed velocity QP (Clarabel), from scratch each time.
    let mut global = GlobalPlanner::new(&config, &limits);
    let corridor = global.corridor(&track).expect("corridor");
    let mut last: Option<Plan> = None;
    rows.push(time(
        format!(
            "global plan, default.csv 9.25 m, {} samples, lambda 0.5 (Clarabel)",
            corridor.len()
        ),
        5,
        200,
        "<= 50 ms",
        |_| {
            last = Some(black_box(
                global.plan(&track, &corridor, 0.5, None).expect("plan"),
            ))
        },
    ));
    let plan = last.expect("a plan");
    let weights = GeometryWeights::for_track(&track, 0.5, config.geometry.spacing_m).expect("w");

    // 2. One receding-horizon geometry QP (evaluate, assemble, solve, evaluate), M samples.
    let states = cars(&track, 64);
    for m in [25, 50, 100] {
        for solver in [SolverKind::Banded, SolverKind::Clarabel] {
            let mut opt = GeometryOptimizer::new(QpSolver::new(solver), m, false);
            let settings = IterationSettings {
                max_qps: 1,
                step_tolerance: 0.0,
                objective_tolerance: 0.0,
            };
            // Pre-built corridors and starts (the planner builds them the same way).
            let margin = 0.5 * limits.car_width + config.geometry.safety_margin_m;
            let setups: Vec<(Corridor, HorizonEnds, Vec<f64>)> = states
                .iter()
                .map(|c| {
                    let pr = track.project(Vec2::new(c.x, c.y), None);
                    let corr = Corridor::open(&track, pr.s, 0.02, m, margin).expect("corridor");
                    let a0 = track.alpha_of_offset(pr.s, pr.offset);
                    let s = corr.arc_lengths();
                    let end =
                        |k: usize| plan.alpha_at(s[k]).clamp(corr.lower()[k], corr.upper()[k]);
                    let ends = HorizonEnds {
                        alpha_start: a0,
                        heading: Vec2::new(c.phi.cos(), c.phi.sin()),
                        heading_weight: 1.0,
                        alpha_end: [end(m - 2), end(m - 1)],
                    };
                    let init = (0..m)
                        .map(|k| plan.alpha_at(s[k]).clamp(corr.lower()[k], corr.upper()[k]))
                        .collect();
                    (corr, ends, init)
                })
                .collect();
            let mut alpha = Vec::with_capacity(m);
            rows.push(time(
                format!("horizon geometry QP, {m} samples ({solver:?})"),
                50,
                2000,
                if m == 100 {
                    "median <= 0.5 ms, p99 <= 1 ms"
                } else {
                    ""
                },
                |k| {
                    let (c, e, init) = &setups[k % setups.len()];
                    alpha.clear();
                    alpha.extend_from_slice(init);
                    black_box(
                        opt.optimize(c, &weights, Some(e), &settings, &mut alpha)
                            .expect("qp"),
                    );
                },
            ));
        }
    }

    // 3. The velocity QP of eq 3.29 over a 100-sample horizon.
    let mut horizon = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let horizons: Vec<Plan> = states
        .iter()
        .map(|c| {
            horizon
                .plan(&track, &plan, c, &[])
                .expect("horizon")
                .clone()
        })
        .collect();
    for (m, solver) in [
        (50, SolverKind::Banded),
        (100, SolverKind::Banded),
        (100, SolverKind::Clarabel),
    ] {
        let mut profiler = SpeedProfiler::new(QpSolver::new(solver), m, false);
        let mut v = Vec::with_capacity(100);
        let data: Vec<(Vec<f64>, Vec<f64>, f64, f64)> = horizons
            .iter()
            .zip(&states)
            .map(|(h, c)| {
                let k: Vec<f64> = h.points[..m].iter().map(|p| p.kappa).collect();
                let dl: Vec<f64> = (0..m - 1).map(|i| h.segment_length(i)).collect();
                let end = plan.speed_at(h.points[m - 1].s);
                (k, dl, c.vx, end)
            })
            .collect();
        rows.push(time(
            format!("horizon velocity QP, {m} samples ({solver:?})"),
            50,
            2000,
            if m == 100 { "median <= 0.2 ms" } else { "" },
            |i| {
                let (k, dl, v0, end) = &data[i % data.len()];
                black_box(
                    profiler
                        .qp_profile(
                            &limits,
                            &config.speed,
                            k,
                            dl,
                            false,
                            Some(*v0),
                            Some(*end),
                            &mut v,
                        )
                        .expect("speed QP"),
                );
            },
        ));
    }

    // 4. A whole horizon step (2 geometry QPs + the velocity QP + the path), 100 samples.
    for solver in [SolverKind::Banded, SolverKind::Clarabel] {
        horizon.set_solver(solver);
        rows.push(time(
            format!("horizon plan step, 100 samples, 2 geometry QPs + speed ({solver:?})"),
            50,
            1000,
            "",
            |k| {
                black_box(
                    horizon
                        .plan(&track, &plan, &states[k % states.len()], &[])
                        .expect("plan"),
                );
            },
        ));
    }

    println!(
        "{:<72} {:>7} {:>10} {:>10} {:>10}  target",
        "case", "runs", "median ms", "p99 ms", "max ms"
    );
    for r in &rows {
        println!(
            "{:<72} {:>7} {:>10.4} {:>10.4} {:>10.4}  {}",
            r.case, r.samples, r.median_ms, r.p99_ms, r.max_ms, r.target
        );
    }
    if json {
        let items: Vec<String> = rows
            .iter()
            .map(|r| {
                format!(
                    "{{\"case\":{:?},\"runs\":{},\"median_ms\":{:.6},\"p99_ms\":{:.6},\"max_ms\":{:.6},\"target\":{:?}}}",
                    r.case, r.samples, r.median_ms, r.p99_ms, r.max_ms, r.target
                )
            })
            .collect();
        println!("[{}]", items.join(","));
    }
}
