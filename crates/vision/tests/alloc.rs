//! The VPU's per-frame work (detection, filters, the StateEstimate) makes no Rust heap
//! allocation after warm-up, in region-of-interest frames and in full-frame searches. A
//! counting allocator (armed on this thread only around the measured frames) shows it.
//! OpenCV's own C++ allocations (a `Mat` header per region, the contour vectors) do not go
//! through Rust's allocator and are not counted: the claim is about this code.

use opencv::core::Mat;
use racecars_protocol::{CarList, CarTruth, Pose, Timestamp, Truth};
use racecars_track::Track;
use racecars_vision::detect::{PipelineConfig, Role, TargetConfig};
use racecars_vision::kalman::KalmanConfig;
use racecars_vision::markers::calibrate_synthetic;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use racecars_vision::tracker::{Tracker, TrackerPhases};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

#[test]
fn frames_allocate_nothing_after_warm_up() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/tracks/default.csv"
    );
    let text = std::fs::read_to_string(path).expect("track");
    let track = Track::from_tum_csv(&text, "default.csv")
        .expect("valid")
        .track;
    let mut camera = SyntheticCamera::new(&SceneConfig::default(), &track).expect("scene");
    let cal = calibrate_synthetic(&camera, &track, 3.0)
        .expect("calibration")
        .calibration;
    let target = |name: &str, role, id, hue: (u8, u8)| TargetConfig {
        name: name.into(),
        role,
        id,
        hsv_min: [hue.0, 120, 30],
        hsv_max: [hue.1, 255, 255],
        length_m: 0.06,
        width_m: 0.03,
        size_tolerance: 0.45,
        roof_height_m: 0.03,
    };
    // The car and an obstacle colour with no obstacle on the table: its full-frame search
    // every 10th frame is measured too.
    let targets = vec![
        target("car", Role::Car, 0, (98, 118)),
        target("green", Role::Obstacle, 1, (50, 70)),
    ];
    let mut tracker = Tracker::new(
        PipelineConfig::default(),
        KalmanConfig::default(),
        targets,
        cal,
        track.clone(),
        1280,
        1024,
    )
    .expect("tracker");
    // 40 frames rendered beforehand (rendering is the simulator's side, not the VPU's).
    let frames: Vec<(Mat, f64)> = (0..40)
        .map(|k| {
            let t = k as f64 * 0.01;
            let s = track.wrap(0.3 + 2.0 * t);
            let (p, tan) = (track.position(s), track.tangent(s));
            let mut cars = CarList::new();
            cars.push(CarTruth {
                id: 0,
                pose: Pose {
                    x: p[0],
                    y: p[1],
                    yaw: tan[1].atan2(tan[0]),
                },
                vx: 2.0 * tan[0],
                vy: 2.0 * tan[1],
                yaw_rate: 2.0 * track.curvature(s),
                length: 0.06,
                width: 0.03,
            })
            .expect("one car");
            let mut m = Mat::default();
            camera
                .render(
                    &Truth {
                        sim_time: Timestamp::from_secs_f64(t),
                        cars,
                    },
                    &mut m,
                )
                .expect("render");
            (m, t)
        })
        .collect();
    let mut phases = TrackerPhases::default();
    // Warm-up: the first frames size the working images (full frame, then regions).
    for (m, t) in &frames[..10] {
        tracker.process(m, *t, &mut phases).expect("frame");
    }
    let mut full_frames = 0;
    let mut found = 0;
    racecars_testkit::start();
    for (k, (m, t)) in frames[10..].iter().enumerate() {
        let r = tracker.process(m, *t, &mut phases).expect("frame");
        found += r[0].detection.is_some() as usize;
        full_frames += phases.detect.full_frame as usize;
        let _ = tracker.state_estimate(
            k as u64,
            Timestamp::from_secs_f64(*t),
            Timestamp::from_secs_f64(*t),
        );
    }
    let n = racecars_testkit::stop();
    assert_eq!(found, 30, "the car is found in every measured frame");
    assert!(
        full_frames >= 3,
        "full-frame searches measured: {full_frames}"
    );
    assert_eq!(n, 0, "{n} Rust allocations in 30 frames");
}
