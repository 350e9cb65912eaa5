//! The pipeline on synthetic frames: calibration from a rendered marker image, a lap's
//! accuracy, occlusion -> Coasting -> recovery, distractors, frames of the wrong kind.

use opencv::core::{Mat, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use racecars_protocol::{CarList, CarTruth, Pose, Timestamp, Truth};
use racecars_vision::detect::PipelineConfig;
use racecars_vision::heading::wrap_angle;
use racecars_vision::kalman::{KalmanConfig, TrackStatus};
use racecars_vision::markers::calibrate_synthetic;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use racecars_vision::tracker::{Tracker, TrackerPhases};

mod common;

use common::{LENGTH, WIDTH, car_target, rig, track, truth_at};

#[test]
fn calibration_from_the_rendered_marker_image_is_sub_millimetre() {
    let track = track();
    let scene = SceneConfig::default();
    let camera = SyntheticCamera::new(&scene, &track).expect("scene");
    let cal = calibrate_synthetic(&camera, &track, 3.0).expect("calibration");
    // Every marker placed is found although each hint is 3 px off.
    assert!(cal.markers >= 30, "{} markers", cal.markers);
    assert_eq!(cal.found, cal.markers);
    let report = cal.calibration.report();
    // A marker's centroid is sub-pixel (~0.1 px ~ 0.3 mm); 1 mm RMS leaves room for noise.
    assert!(report.rms < 1e-3, "rms {} m", report.rms);
    // k1 is found near the lens's own -0.05 (the normalised coordinates differ only by
    // the estimate's conditioning; 0.01 is a fifth of the distortion itself).
    let k1 = cal.calibration.distortion.expect("lens").k1;
    assert!((k1 - scene.camera.k1).abs() < 0.01, "k1 {k1}");
    // Roof-height points map back through lens, homography and parallax within 1 mm.
    let cam = camera.camera();
    for (x, y) in [(0.0, 0.0), (0.8, -0.5), (-1.0, 0.6)] {
        let px = cam.project([x, y, 0.03]).expect("in view");
        let back = cal.calibration.pixel_to_track(px, 0.03).expect("maps");
        let e = (back[0] - x).hypot(back[1] - y);
        assert!(e < 1e-3, "({x}, {y}): {e} m");
    }
}

/// A lap at 2 m/s at 100 frames/s: position and heading errors of the filter against
/// the truth at each frame's capture time.
#[test]
fn a_lap_is_tracked_within_the_goals() {
    let mut r = rig(SceneConfig::default());
    let v = 2.0;
    let dt = 0.01;
    let frames = (r.track.length() / v / dt) as usize;
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    let (mut se_pos, mut se_head, mut n, mut flips, mut missed) = (0.0, 0.0, 0, 0, 0);
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for k in 0..frames {
        let t = k as f64 * dt;
        let truth = truth_at(&r.track, t, v);
        r.camera.render(&truth, &mut frame).expect("render");
        lo = lo.min(r.camera.flicker(t));
        hi = hi.max(r.camera.flicker(t));
        let res = r.tracker.process(&frame, t, &mut phases).expect("process")[0];
        if res.detection.is_none() {
            missed += 1;
        }
        if k < 5 {
            continue; // the filter's velocity settles from zero
        }
        let c = truth.cars.iter().next().expect("car");
        let e = res.estimate;
        let dh = wrap_angle(e.theta - c.pose.yaw);
        if dh.abs() > std::f64::consts::FRAC_PI_2 {
            flips += 1;
        }
        se_pos += (e.x - c.pose.x).powi(2) + (e.y - c.pose.y).powi(2);
        se_head += dh * dh;
        n += 1;
    }
    let pos_rms = (se_pos / n as f64).sqrt();
    let head_rms = (se_head / n as f64).sqrt().to_degrees();
    eprintln!(
        "lap: position rms {:.2} mm, heading rms {head_rms:.2} deg, missed {missed}",
        pos_rms * 1e3
    );
    // The goals: 3 mm, 1.5 deg, no flip; every frame found.
    assert!(pos_rms <= 3e-3, "position rms {pos_rms} m");
    assert!(head_rms <= 1.5, "heading rms {head_rms} deg");
    assert_eq!(flips, 0);
    assert_eq!(missed, 0);
    // The run saw the flicker's range (changing illumination, 1 +- 0.2).
    assert!(lo < 0.85 && hi > 1.15, "flicker {lo}..{hi}");
}

/// A hand over the car for 5 frames: Coasting 1..5, then Tracking again near the truth.
#[test]
fn occlusion_coasts_then_recovers() {
    let mut r = rig(SceneConfig::default());
    let (v, dt) = (1.5, 0.01);
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    let mut statuses = Vec::new();
    for k in 0..40 {
        let t = k as f64 * dt;
        let truth = truth_at(&r.track, t, v);
        r.camera.render(&truth, &mut frame).expect("render");
        if (20..25).contains(&k) {
            let c = truth.cars.iter().next().expect("car");
            let p = r
                .camera
                .camera()
                .project([c.pose.x, c.pose.y, 0.03])
                .expect("in view");
            let rect = Rect::new(p[0] as i32 - 40, p[1] as i32 - 40, 80, 80);
            imgproc::rectangle(
                &mut frame,
                rect,
                Scalar::new(60.0, 60.0, 60.0, 0.0),
                -1,
                imgproc::LINE_8,
                0,
            )
            .expect("draw");
        }
        let res = r.tracker.process(&frame, t, &mut phases).expect("process")[0];
        statuses.push(res.estimate.status);
        if k == 39 {
            let c = truth.cars.iter().next().expect("car");
            let e = (res.estimate.x - c.pose.x).hypot(res.estimate.y - c.pose.y);
            // Recovered: back to measurement accuracy (goal 3 mm) within 15 frames.
            assert!(e < 3e-3, "error after recovery {e} m");
        }
    }
    for (k, s) in statuses.iter().enumerate().take(25).skip(20) {
        assert_eq!(*s, TrackStatus::Coasting(k as u32 - 19), "frame {k}");
    }
    assert_eq!(statuses[25], TrackStatus::Tracking);
    assert!(statuses[..20].iter().all(|s| *s == TrackStatus::Tracking));
}

/// Car-coloured objects off the track are never taken for the car: the scene's distractors
/// (half of them in the car's exact colour), and a car-sized, car-coloured body parked on the
/// table 0.21 m outside the border. Without the track mask the parked one is found (and not
/// taken, being beyond the border and still): the mask is what rejects it first (the test
/// would pass vacuously otherwise).
#[test]
fn distractors_off_the_track_are_ignored() {
    let mut r = rig(SceneConfig {
        distractors: 8,
        ..SceneConfig::default()
    });
    assert!(!r.camera.distractor_positions().is_empty());
    // The bottom straight runs along y = 0 in +x; its right border is at y = -0.19.
    let mut cars = CarList::new();
    cars.push(CarTruth {
        id: 0,
        pose: Pose {
            x: 1.0,
            y: -0.40,
            yaw: 0.0,
        },
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        length: LENGTH,
        width: WIDTH,
    })
    .expect("one car");
    let truth = Truth {
        sim_time: Timestamp::from_secs_f64(0.0),
        cars,
    };
    let mut frame = Mat::default();
    r.camera.render(&truth, &mut frame).expect("render");
    let mut phases = TrackerPhases::default();
    for k in 0..5 {
        let res = r
            .tracker
            .process(&frame, k as f64 * 0.01, &mut phases)
            .expect("process")[0];
        assert!(res.detection.is_none(), "frame {k}: {:?}", res.detection);
    }
    let track = r.track.clone();
    let cal = calibrate_synthetic(&r.camera, &track, 0.0).expect("calibration");
    let mut bare = Tracker::new(
        PipelineConfig {
            use_track_mask: false,
            ..PipelineConfig::default()
        },
        KalmanConfig::default(),
        vec![car_target(0.03)],
        cal.calibration,
        track,
        frame.cols() as u32,
        frame.rows() as u32,
    )
    .expect("tracker");
    let res = bare.process(&frame, 0.0, &mut phases).expect("process")[0];
    // Found, but beyond the border and still: not taken (the tracker's acquisition rule).
    assert!(res.detection.is_none(), "{:?}", res.detection);
    let d = res
        .pending
        .expect("without the mask the parked body is found");
    assert!(d.quality.beyond_border);
    // It is that body (within 3 mm), not a distractor.
    assert!(
        (d.track[0] - 1.0).hypot(d.track[1] + 0.40) < 3e-3,
        "{:?}",
        d.track
    );
}

#[test]
fn a_frame_of_the_wrong_size_or_type_is_refused() {
    let mut r = rig(SceneConfig::default());
    let mut phases = TrackerPhases::default();
    let small = Mat::new_rows_cols_with_default(10, 10, opencv::core::CV_8UC3, Scalar::all(0.0))
        .expect("mat");
    let e = r
        .tracker
        .process(&small, 0.0, &mut phases)
        .unwrap_err()
        .to_string();
    assert!(e.contains("expected 1280x1024"), "{e}");
    let grey = Mat::new_rows_cols_with_default(1024, 1280, opencv::core::CV_8UC1, Scalar::all(0.0))
        .expect("mat");
    let e = r
        .tracker
        .process(&grey, 0.0, &mut phases)
        .unwrap_err()
        .to_string();
    assert!(e.contains("CV_8UC3"), "{e}");
}
