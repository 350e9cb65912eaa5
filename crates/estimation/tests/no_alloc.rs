//! The EKF allocates nothing after start-up: fusing in order and out of order, refusing,
//! restarting, predicting and taking commands, with its history and command buffers full.

use racecars_estimation::{Ekf, EkfConfig, Pose};
use racecars_model::CarParams;

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

#[test]
fn the_filter_allocates_nothing_after_start_up() {
    let car = CarParams::orca();
    let mut ekf = Ekf::new(&car, EkfConfig::default());
    // A car on a circle of 0.5 m at 1 m/s: poses every 10 ms.
    let pose = |k: usize| {
        let th = k as f64 * 0.02;
        Pose {
            x: 0.5 * th.sin(),
            y: 0.5 * (1.0 - th.cos()),
            yaw: th,
        }
    };
    // Fill the history and the command buffer first (they are allocated at new()).
    for k in 0..400 {
        let t = k as f64 * 0.01;
        ekf.on_command(t, 0.12, 0.3);
        ekf.on_pose(t, pose(k), Some([1.0, 0.0, 2.0]));
    }
    let (n, ()) = racecars_testkit::allocations(|| {
        for k in 400..800 {
            let t = k as f64 * 0.01;
            ekf.on_command(t, 0.12, 0.3);
            if k % 7 == 0 {
                // Two frames late: fused in place, the later ones again.
                ekf.on_pose(t - 0.015, pose(k - 1), None);
            }
            if k % 11 == 0 {
                ekf.on_pose(
                    t,
                    Pose {
                        x: f64::NAN,
                        ..pose(k)
                    },
                    None,
                );
                ekf.on_pose(t - 10.0, pose(k), None);
            }
            ekf.on_pose(t, pose(k), None);
            let e = ekf.state_at(t + 0.02).expect("started");
            assert!(e.state.iter().all(|v| v.is_finite()));
        }
        // A restart (the car put elsewhere after a gap) and on.
        ekf.on_pose(20.0, pose(0), None);
        let _ = ekf.state_at(20.01);
    });
    assert_eq!(n, 0, "the filter allocated {n} times");
    assert!(ekf.counters().reordered > 0 && ekf.counters().too_old > 0);
}
