//! After construction the receding-horizon path allocates nothing: plan, reference update and
//! resampling, counted by a global allocator (this test binary only). Banded solver (the
//! default): Clarabel allocates inside its own solve.

mod common;

use common::{orca_limits, shipped_track};
use racecars_planner::{
    GeometryWeights, GlobalPlanner, HorizonPlanner, HorizonStart, PlannerConfig, Reference,
};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

#[test]
fn the_horizon_step_does_not_allocate() {
    let track = shipped_track("default.csv");
    let config = PlannerConfig::default();
    let limits = orca_limits(&config);
    let mut global = GlobalPlanner::new(&config, &limits);
    let plan = global.plan_track(&track).expect("global");
    let weights = GeometryWeights::for_track(&track, 0.5, config.geometry.spacing_m).unwrap();
    let mut hp = HorizonPlanner::new(&track, &config, &limits, weights).expect("horizon");
    let mut reference = Reference::new(&plan, 0.05).expect("reference");
    let mut points = Vec::with_capacity(64);
    let car_at = |s: f64, a: f64| {
        let p = track.point_at(s, a);
        let t = track.tangent(s);
        HorizonStart {
            x: p.x,
            y: p.y,
            phi: t.y.atan2(t.x),
            vx: 1.0,
        }
    };
    // Warm-up: the first call sizes every buffer.
    for k in 0..3 {
        let car = car_at(0.1 * k as f64, 0.4);
        let h = hp.plan(&track, &plan, &car, &[]).expect("plan");
        reference.update(h, 0.05).expect("update");
        reference
            .sample_into(h.points[0].s, 0.0, 0.01, 40, &mut points)
            .expect("sample");
    }
    racecars_testkit::start();
    for k in 0..50 {
        let car = car_at(0.3 + 0.17 * k as f64, 0.3 + 0.01 * k as f64);
        let h = hp.plan(&track, &plan, &car, &[]).expect("plan");
        reference.update(h, 0.05).expect("update");
        reference
            .sample_into(h.points[0].s, 0.01 * k as f64, 0.01, 40, &mut points)
            .expect("sample");
    }
    let allocations = racecars_testkit::stop();
    assert_eq!(allocations, 0, "allocations in 50 horizon steps");
}
