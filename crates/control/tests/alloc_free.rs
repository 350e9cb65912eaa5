//! The control step allocates nothing after start-up: projection, reference sampling, the
//! receding-horizon replanner, obstacle avoidance with its horizon plan in narrowed borders,
//! the NMPC's two phases, the clamping, the run statistics and the braking of finish mode, in
//! closed loop with the simulator. A counting allocator (thread-local, armed only around the
//! measured steps) shows it. One test in this file, so no other test thread allocates meanwhile.

use racecars_avoid::{AvoidConfig, Avoider, HorizonSpec};
use racecars_control::{
    Avoidance, CarMeasurement, Controller, NmpcTracker, Replanner, RunStats, controller,
    obstacles_into,
};
use racecars_model::CarParams;
use racecars_nmpc::{Preset, SlipNmpc};
use racecars_planner::{
    GeometryWeights, GlobalPlanner, HorizonPlanner, PlannerConfig, Reference, SpeedMode,
    VehicleLimits,
};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::{SceneConfig, SimConfig, World};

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
    // Three parked cars in the first 2 s of driving: on the start straight and in the U-turn.
    let scene = SceneConfig::from_toml_str(
        "[[obstacles]]\ns_m = 0.8\noffset_m = 0.05\n\
         [[obstacles]]\ns_m = 1.6\noffset_m = -0.05\n\
         [[obstacles]]\ns_m = 2.6\noffset_m = 0.06\n",
        "scene",
    )
    .unwrap();
    let mut obstacles = Vec::with_capacity(racecars_avoid::MAX_OBSTACLES);
    for (replan, avoid) in [(false, false), (true, false), (false, true)] {
        let tracker = NmpcTracker::new(SlipNmpc::new(&car, &preset).unwrap());
        let mut ctl = Controller::new(tracker, reference.clone(), &car);
        let horizon = |track: &racecars_track::Track| {
            let w = GeometryWeights::for_track(track, plan.lambda, pcfg.geometry.spacing_m);
            HorizonPlanner::new(track, &pcfg, &limits, w.unwrap()).unwrap()
        };
        if replan {
            ctl = ctl.with_replanner(Replanner::new(
                horizon(&track),
                plan.clone(),
                pcfg.speed.v_min_mps,
            ));
        }
        let mut sim = SimConfig::default();
        if avoid {
            let spec = HorizonSpec {
                samples: pcfg.horizon.samples,
                spacing_m: pcfg.horizon.spacing_m,
            };
            let margin = 0.5 * car.body.width_m + pcfg.geometry.safety_margin_m;
            let avoider = Avoider::new(
                &AvoidConfig::default(),
                car.body.length_m,
                car.body.width_m,
                margin,
                limits.a_y_max,
                spec.samples,
            );
            ctl = ctl.with_avoidance(Avoidance::new(
                avoider,
                horizon(&track),
                spec,
                plan.clone(),
                &car,
                pcfg.speed.v_min_mps,
            ));
            sim.obstacles = scene.obstacles.clone();
        }
        let mut world = World::new(&car, track.clone(), &sim).unwrap();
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
                obstacles_into(world.obstacle_list(), &mut obstacles);
                let out = ctl.step(t, &m, &track, &obstacles);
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
            "replan {replan}, avoid {avoid}: allocations in 200 control steps"
        );
        assert!(world.car().vx > 0.5, "the car drives (replan {replan})");
        assert!(!world.is_off_track());
        if avoid {
            let stats = ctl.avoidance().expect("avoidance").stats();
            assert!(stats.avoidance_steps > 50, "{stats:?}");
            assert_eq!(world.stats().collisions, 0);
        }
        // Then the run ends: finish mode's steps (the path taken at the first, the braking
        // profile) allocate nothing either.
        let mut allocations = 0;
        ctl.finish();
        stats.begin_braking(world.time(), world.car().vx);
        for k in 300..400 {
            let t = world.time();
            let m = world.car();
            let (n, out) = racecars_testkit::allocations(|| {
                obstacles_into(world.obstacle_list(), &mut obstacles);
                let out = ctl.step(t, &m, &track, &obstacles);
                controller::record(&mut stats, t, &out, false, 0);
                out
            });
            allocations += n;
            assert_ne!(out.finish, racecars_control::FinishPhase::Off);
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
            "replan {replan}, avoid {avoid}: allocations in 100 braking steps"
        );
        assert!(world.car().vx < 0.5, "the car brakes: {}", world.car().vx);
    }
}
