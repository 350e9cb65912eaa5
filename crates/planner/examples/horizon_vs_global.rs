//! Diagnostic: the receding-horizon plan from a car exactly on the global plan, against the
//! global plan (alpha and speed), along the lap. `cargo run --release -p racecars-planner
//! --example horizon_vs_global -- TRACK CAR PLANNER.toml`
use racecars_model::CarParams;
use racecars_planner::*;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let track = racecars_track::from_file(&a[1]).unwrap().track;
    let car = CarParams::from_file(&a[2]).unwrap();
    let mut cfg = PlannerConfig::from_file(std::path::Path::new(&a[3])).unwrap();
    cfg.speed.mode = SpeedMode::Limit;
    let limits = VehicleLimits::new(&car, &cfg.speed).unwrap();
    let plan = GlobalPlanner::new(&cfg, &limits)
        .plan_track(&track)
        .unwrap();
    let w = GeometryWeights::for_track(&track, plan.lambda, cfg.geometry.spacing_m).unwrap();
    let mut hp = HorizonPlanner::new(&track, &cfg, &limits, w).unwrap();
    let mut worst_da = 0.0f64;
    let mut worst_dv = 0.0f64;
    for i in (0..plan.points.len()).step_by(10) {
        let p = plan.points[i];
        let st = HorizonStart {
            x: p.x,
            y: p.y,
            phi: p.psi,
            vx: p.vx,
        };
        let h = hp.plan(&track, &plan, &st, &[]).unwrap();
        let mut da = 0.0f64;
        let mut dv = 0.0f64;
        for q in &h.points {
            da = da.max((q.alpha - plan.alpha_at(q.s)).abs() * track.width(q.s));
            dv = dv.max(q.vx - plan.speed_at(q.s));
        }
        worst_da = worst_da.max(da);
        worst_dv = worst_dv.max(dv);
        if i % 50 == 0 {
            println!(
                "s {:.2}: max |d offset| {:.4} m, max v excess {:.3} m/s (v {:.2})",
                p.s, da, dv, p.vx
            );
        }
    }
    println!("worst: {:.4} m, {:.3} m/s", worst_da, worst_dv);
}
