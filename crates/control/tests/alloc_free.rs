//! The control step allocates nothing after start-up: projection, reference sampling, the
//! receding-horizon replanner, the NMPC's two phases, the clamping and the run statistics, in
//! closed loop with the simulator. A counting allocator (thread-local, armed only around the
//! measured steps) shows it. One test in this file, so no other test thread allocates meanwhile.

use racecars_control::{CarMeasurement, Controller, NmpcTracker, Replanner, RunStats, controller};
use racecars_model::CarParams;
use racecars_nmpc::{Preset, SlipNmpc};
use racecars_planner::{
    GeometryWeights, GlobalPlanner, HorizonPlanner, PlannerConfig, Reference, SpeedMode,
    VehicleLimits,
};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::{SimConfig, World};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

fn file(rel: &str) -> String {
    format!("{}/../../{rel}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn control_steps_allocate_nothing() {
    let car = CarParams::orca();
    let track = racecars_track::from_file(file("configs/tracks/default.csv"))
        .unwrap()
        .track;
    let preset = Preset::from_file(file("configs/controllers/constant_mid.toml")).unwrap();
    let mut pcfg = PlannerConfig::default();
    pcfg.speed.mode = SpeedMode::Constant;
    let limits = VehicleLimits::new(&car, &pcfg.speed).unwrap();
    let plan = GlobalPlanner::new(&pcfg, &limits)
        .plan_track(&track)
        .unwrap();
    let reference = Reference::new(&plan, pcfg.speed.v_min_mps).unwrap();
    for replan in [false, true] {
        let tracker = NmpcTracker::new(SlipNmpc::new(&car, &preset).unwrap());
        let mut ctl = Controller::new(tracker, reference.clone(), &car);
        if replan {
            let w = GeometryWeights::for_track(&track, plan.lambda, pcfg.geometry.spacing_m);
            let hp = HorizonPlanner::new(&track, &pcfg, &limits, w.unwrap()).unwrap();
            ctl = ctl.with_replanner(Replanner::new(hp, plan.clone(), pcfg.speed.v_min_mps));
        }
        let mut world = World::new(&car, track.clone(), &SimConfig::default()).unwrap();
        let mut stats = RunStats::new(track.length(), 0.0, 0.0, 4);
        let mut allocations = 0;
        // 300 steps: the first 100 warm up (buffers reach their working size), the other
        // 200 (2 s of driving, through the start of the first U-turn) are counted.
        for k in 0..300 {
            let t = world.time();
            let c = world.car();
            let m = CarMeasurement {
                x: c.x,
                y: c.y,
                yaw: c.yaw,
                vx: c.vx,
                vy: c.vy,
                yaw_rate: c.yaw_rate,
                steering: c.steering,
                duty_cycle: c.duty_cycle,
            };
            let (n, out) = racecars_testkit::allocations(|| {
                let out = ctl.step(t, &m, &track);
                controller::record(&mut stats, t, &out, false, 0);
                out
            });
            if k >= 100 {
                allocations += n;
            }
            world.command(&Command {
                seq: k,
                steering: out.answer.steering,
                duty_cycle: out.answer.duty_cycle,
                estimate_seq: k,
                issue_time: Timestamp(0),
            });
            world.advance_to(t + 0.01);
        }
        assert_eq!(
            allocations, 0,
            "replan {replan}: allocations in 200 control steps"
        );
        assert!(world.car().vx > 0.5, "the car drives (replan {replan})");
        assert!(!world.is_off_track());
    }
}
