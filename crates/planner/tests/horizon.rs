//! The receding-horizon planner from the car's state: on the line, far off it, off the track,
//! with a narrowed corridor, with bad input; the banded solver against Clarabel.

mod common;

use common::{orca_limits, shipped_track};
use racecars_planner::{
    GeometryWeights, GlobalPlanner, HorizonPlanner, HorizonStart, Narrowing, Plan, PlanError,
    PlannerConfig, SolverKind,
};
use racecars_track::{Track, Vec2};

fn setup() -> (Track, PlannerConfig, Plan, GeometryWeights) {
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut global = GlobalPlanner::new(&config, &limits);
    let plan = global.plan_track(&track).expect("global plan");
    let weights = GeometryWeights::for_track(&track, 0.5, config.geometry.spacing_m).unwrap();
    (track, config, plan, weights)
}

/// The car on the global line at s, with its heading and speed.
fn car_on_line(track: &Track, plan: &Plan, s: f64) -> HorizonStart {
    let alpha = plan.alpha_at(s);
    let p = track.point_at(s, alpha);
    let i = plan
        .points
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let da = (a.1.x - p.x).hypot(a.1.y - p.y);
            let db = (b.1.x - p.x).hypot(b.1.y - p.y);
            da.total_cmp(&db)
        })
        .map(|(i, _)| i)
        .unwrap_or(0);
    HorizonStart {
        x: p.x,
        y: p.y,
        phi: plan.points[i].psi,
        vx: plan.points[i].vx,
    }
}

#[test]
fn on_the_line_the_horizon_follows_the_global_line() {
    let (track, config, global, weights) = setup();
    let limits = orca_limits(&config);
    let mut hp = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let mut worst = 0.0_f64;
    for s in [0.5, 3.2, 5.0, 9.0] {
        let car = car_on_line(&track, &global, s);
        let plan = hp.plan(&track, &global, &car, &[]).expect("plan");
        assert_eq!(plan.points.len(), config.horizon.samples);
        for p in &plan.points {
            let w = track.width(p.s);
            let d = (p.alpha - global.alpha_at(p.s)).abs() * w;
            // Not exactly the global line: the horizon has no curvature term at its first
            // vertex (the heading term stands in for it) and ends 2 m ahead, pinned; its own
            // optimum (the same with 1, 2 or 20 QPs) is up to 10.2 mm from the global line,
            // measured from s0 = 3.2 m, into the first U-turn. 15 mm is 30 % of the car's width.
            worst = worst.max(d);
            assert!(d < 0.015, "s0 {s}: {d} m off the global line at s {}", p.s);
        }
        // The speed starts at the car's speed.
        assert!((plan.points[0].vx - car.vx).abs() < 1e-9);
    }
    eprintln!(
        "horizon vs global line: at most {:.2} mm apart",
        worst * 1e3
    );
}

#[test]
fn far_off_the_line_and_off_the_track_the_plan_starts_at_the_car_and_rejoins() {
    let (track, config, global, weights) = setup();
    let limits = orca_limits(&config);
    let mut hp = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let margin = 0.5 * limits.car_width + config.geometry.safety_margin_m;
    for (alpha, dphi) in [(0.95, 0.4), (1.15, -0.3), (-0.2, 0.2), (0.5, 1.2)] {
        let s0 = 1.5;
        let p = track.point_at(s0, alpha);
        let car = HorizonStart {
            x: p.x,
            y: p.y,
            phi: track.tangent(s0).y.atan2(track.tangent(s0).x) + dphi,
            vx: 1.0,
        };
        let plan = hp.plan(&track, &global, &car, &[]).expect("plan").clone();
        let first = &plan.points[0];
        // The path starts where the car is (projection round trip: ~1e-9 m).
        assert!((first.x - p.x).hypot(first.y - p.y) < 1e-6, "alpha {alpha}");
        let n = plan.points.len();
        for (k, q) in plan.points.iter().enumerate() {
            assert!(q.kappa.is_finite() && q.x.is_finite());
            let t = track.sample(q.s);
            let e = (Vec2::new(q.x, q.y) - t.position).dot(&t.normal);
            // Past the re-entry distance the path is inside the shrunk corridor.
            if k as f64 * config.horizon.spacing_m >= config.horizon.reentry_m {
                assert!(
                    e <= t.width_right - margin + 1e-9 && e >= -t.width_left + margin - 1e-9,
                    "alpha {alpha}: sample {k} offset {e}"
                );
            }
        }
        // The end is on the global line.
        let last = &plan.points[n - 1];
        assert!((last.alpha - global.alpha_at(last.s)).abs() < 1e-6);
    }
}

#[test]
fn a_narrowed_horizon_is_respected_and_a_closed_one_is_an_error() {
    let (track, config, global, weights) = setup();
    let limits = orca_limits(&config);
    let mut hp = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let car = car_on_line(&track, &global, 0.5);
    // An obstacle on the right half from sample 30 to 60.
    let narrow: Vec<Narrowing> = (30..60)
        .map(|index| Narrowing {
            index,
            lo: 0.6,
            hi: 1.0,
        })
        .collect();
    let plan = hp.plan(&track, &global, &car, &narrow).expect("plan");
    for k in 30..60 {
        assert!(
            plan.points[k].alpha >= 0.6 - 1e-9,
            "sample {k}: {}",
            plan.points[k].alpha
        );
    }
    let closed = [
        Narrowing {
            index: 40,
            lo: 0.0,
            hi: 0.3,
        },
        Narrowing {
            index: 40,
            lo: 0.7,
            hi: 1.0,
        },
    ];
    assert!(matches!(
        hp.plan(&track, &global, &car, &closed),
        Err(PlanError::NoRoom { index: 40, .. })
    ));
    let bad = HorizonStart { x: f64::NAN, ..car };
    assert!(matches!(
        hp.plan(&track, &global, &bad, &[]),
        Err(PlanError::NotFinite { .. })
    ));
}

#[test]
fn banded_and_clarabel_horizons_agree() {
    let (track, config, global, weights) = setup();
    let limits = orca_limits(&config);
    let mut banded = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let mut clarabel = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    clarabel.set_solver(SolverKind::Clarabel);
    for (s, alpha) in [(0.3, 0.2), (2.9, 0.8), (6.1, 0.5)] {
        let p = track.point_at(s, alpha);
        let t = track.tangent(s);
        let car = HorizonStart {
            x: p.x,
            y: p.y,
            phi: t.y.atan2(t.x) + 0.1,
            vx: 1.2,
        };
        let a = banded
            .plan(&track, &global, &car, &[])
            .expect("banded")
            .clone();
        let b = clarabel.plan(&track, &global, &car, &[]).expect("clarabel");
        for (pa, pb) in a.points.iter().zip(&b.points) {
            // Same QPs, two solvers: 1e-6 in alpha (the brief's bar) and in speed.
            assert!(
                (pa.alpha - pb.alpha).abs() < 1e-6,
                "{} vs {}",
                pa.alpha,
                pb.alpha
            );
            assert!((pa.vx - pb.vx).abs() < 1e-6, "{} vs {}", pa.vx, pb.vx);
        }
    }
}

#[test]
fn a_car_far_slower_than_the_plan_gets_a_profile_it_can_catch() {
    let (track, config, global, weights) = setup();
    let limits = orca_limits(&config);
    let mut hp = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let catch_up = config.horizon.catch_up_mps;
    assert_eq!(catch_up, 0.1);
    let on_line = car_on_line(&track, &global, 0.5);
    // A few cm/s behind the plan: the profile starts at the plan's speed, and pulls it on.
    let lagging = HorizonStart {
        vx: on_line.vx - 0.5 * catch_up,
        ..on_line
    };
    let v0 = hp
        .plan(&track, &global, &lagging, &[])
        .expect("plan")
        .points[0]
        .vx;
    // (The plan's speed where the car projects, against its nearest vertex's: 1 mm/s.)
    assert!(
        (v0 - on_line.vx).abs() < 1e-3,
        "{v0} against {}",
        on_line.vx
    );
    // After a stop behind a blockage (0.3 m/s against the plan's): catch_up above the car.
    let slow = HorizonStart { vx: 0.3, ..on_line };
    assert!(on_line.vx > 1.0, "the plan's speed there: {}", on_line.vx);
    let v0 = hp.plan(&track, &global, &slow, &[]).expect("plan").points[0].vx;
    assert!((v0 - (0.3 + catch_up)).abs() < 1e-9, "{v0}");
}
