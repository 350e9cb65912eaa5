//! Acquisition that cannot lock onto a bystander, and honest health (issue 15), on the
//! synthetic camera: still objects of the car's colour and size in the track mask's margin,
//! cut by the mask's edge, and on the track beside the car; a Suspect target; the reasons a
//! target is never found.

mod common;

use common::{LENGTH, WIDTH, car_target, rig, truth_at};
use opencv::core::Mat;
use racecars_protocol::{CarList, CarTruth, Pose, Timestamp, TrackingStatus, Truth};
use racecars_vision::detect::TargetConfig;
use racecars_vision::kalman::TrackStatus;
use racecars_vision::synthetic::SceneConfig;
use racecars_vision::tracker::{NotFound, Tracker, TrackerPhases};

const DT: f64 = 0.01;

/// A still body of the car's colour (id 0) of the given size at (x, y), along x.
fn body(x: f64, y: f64, length: f64, width: f64) -> CarTruth {
    CarTruth {
        id: 0,
        pose: Pose { x, y, yaw: 0.0 },
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        length,
        width,
    }
}

fn scene(cars: &[CarTruth], t: f64) -> Truth {
    Truth {
        sim_time: Timestamp::from_secs_f64(t),
        cars: CarList::try_from_slice(cars).expect("room"),
    }
}

/// Renders and processes frames `k0..k1` of `cars_at(t)`; returns the car target's statuses.
fn run(
    r: &mut common::Rig,
    k0: usize,
    k1: usize,
    mut cars_at: impl FnMut(f64) -> Vec<CarTruth>,
    mut each: impl FnMut(usize, &Tracker),
) {
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    for k in k0..k1 {
        let t = k as f64 * DT;
        r.camera
            .render(&scene(&cars_at(t), t), &mut frame)
            .expect("render");
        r.tracker.process(&frame, t, &mut phases).expect("process");
        each(k, &r.tracker);
    }
}

/// The bottom straight runs along y = 0 in +x; its right border is at y = -0.19 and the track
/// mask's margin reaches y = -0.24. A still car-sized body of the car's colour with its centre
/// 2.5 cm beyond the border, wholly inside the mask: the tracker before issue 15 took it for
/// the car (Tracking) at the first frame. Now it is not taken (Lost, with the reason named
/// within 1 s); then the car drives onto the scene and is taken at once.
#[test]
fn a_still_body_in_the_margin_is_never_taken_for_the_car() {
    let mut r = rig(SceneConfig::default());
    let still = body(1.0, -0.215, LENGTH, WIDTH);
    let mut lost_frames = 0;
    run(
        &mut r,
        0,
        120,
        |_| vec![still],
        |k, tr| {
            let res = tr.results()[0];
            assert!(
                res.detection.is_none(),
                "frame {k}: taken {:?}",
                res.detection
            );
            let p = res.pending.expect("found, pending");
            assert!(p.quality.beyond_border && !p.quality.truncated, "{p:?}");
            let e = tr.state_estimate(k as u64 + 1, Timestamp(0), Timestamp(0));
            assert_eq!(e.status, TrackingStatus::Lost, "frame {k}");
            assert_eq!(e.confidence, 0.0);
            lost_frames += 1;
            let h = tr.health(0);
            // Named within 1 s (the 101st frame is 1 s after the first).
            if k >= 100 {
                assert!(
                    matches!(h.not_found, Some(NotFound::OnlyBeyondBorder(p))
                        if (p[0] - 1.0).abs() < 0.01 && (p[1] + 0.215).abs() < 0.01),
                    "frame {k}: {:?}",
                    h.not_found
                );
                let text = h.not_found.unwrap().to_string();
                assert!(text.contains("beyond the track's border"), "{text}");
            }
        },
    );
    assert_eq!(lost_frames, 120);
    // The car drives in along the centre line, far from the body: taken at its first frame.
    let track = r.track.clone();
    let mut first_lock = None;
    run(
        &mut r,
        120,
        160,
        |t| {
            let car = truth_at(&track, t - 1.2 + 2.0, 1.5).cars[0];
            vec![car, still]
        },
        |k, tr| {
            let res = tr.results()[0];
            if res.detection.is_some() && first_lock.is_none() {
                first_lock = Some(k);
            }
        },
    );
    assert_eq!(
        first_lock,
        Some(120),
        "the car on the track is taken at once"
    );
    let e = r.tracker.results()[0].estimate;
    let truth = truth_at(&track, 1.59 - 1.2 + 2.0, 1.5).cars[0];
    assert!(
        (e.x - truth.pose.x).hypot(e.y - truth.pose.y) < 0.005,
        "on the car: {e:?} vs {truth:?}"
    );
}

/// A disc of the car's colour on the table, its centre on the mask's outer edge (0.05 m
/// outside the border) and 0.05 m in radius: the mask trims it to a half disc of 0.10 x
/// 0.05 m, the car's size (the false lock a user met on another renderer's video). Never
/// taken; the reason names the cut.
#[test]
fn a_disc_cut_to_car_size_by_the_mask_is_never_taken() {
    use opencv::core::{Point, Scalar, Vector};
    let mut r = rig(SceneConfig::default());
    let bgr = SceneConfig::default().car_colour_bgr;
    let (cx, cy, radius) = (1.0, -0.24, 0.05);
    let mut disc: Vector<Point> = Vector::new();
    for k in 0..72 {
        let a = k as f64 * std::f64::consts::TAU / 72.0;
        let q = r
            .camera
            .camera()
            .project([cx + radius * a.cos(), cy + radius * a.sin(), 0.0])
            .expect("in view");
        disc.push(Point::new(q[0].round() as i32, q[1].round() as i32));
    }
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    for k in 0..110 {
        let t = k as f64 * DT;
        r.camera.render(&scene(&[], t), &mut frame).expect("render");
        opencv::imgproc::fill_poly(
            &mut frame,
            &disc,
            Scalar::new(bgr[0] as f64, bgr[1] as f64, bgr[2] as f64, 0.0),
            opencv::imgproc::LINE_8,
            0,
            Point::new(0, 0),
        )
        .expect("disc");
        r.tracker.process(&frame, t, &mut phases).expect("process");
        let res = r.tracker.results()[0];
        assert!(res.detection.is_none(), "frame {k}: {:?}", res.detection);
        assert!(res.pending.is_none(), "frame {k}: {:?}", res.pending);
        let scan = r.tracker.pipeline().scan(0);
        assert!(scan.truncated >= 1 && scan.candidates == 0, "{scan:?}");
    }
    assert_eq!(r.tracker.health(0).not_found, Some(NotFound::OnlyCutByMask));
}

/// The car and a still body of its colour and size on the track, side by side; the body is
/// seen first (the car is hidden for the first 5 frames), so the first lock is the body. Once
/// the car drives, the tracker switches within 20 frames, rules the body's spot out and stays
/// on the car.
#[test]
fn a_still_body_on_the_track_is_dropped_for_the_moving_car() {
    let mut r = rig(SceneConfig::default());
    let track = r.track.clone();
    // The car on the centre line from s = 0.8 at 1.5 m/s; the body 10 cm to the right of the
    // centre line, 0.3 m ahead of the car's start (the car passes 5 cm beside it).
    let s_body = 1.1;
    let p = track.position(s_body);
    let n = track.normal(s_body);
    let still = body(p[0] + 0.10 * n[0], p[1] + 0.10 * n[1], LENGTH, WIDTH);
    let car_at = |t: f64| truth_at(&track, 0.8 / 1.5 + t, 1.5).cars[0];
    let mut on_body = Vec::new();
    let mut on_car_from = None;
    run(
        &mut r,
        0,
        150,
        |t| {
            if t < 5.0 * DT - 1e-9 {
                vec![still]
            } else {
                vec![car_at(t), still]
            }
        },
        |k, tr| {
            let e = tr.results()[0].estimate;
            if !matches!(e.status, TrackStatus::Tracking | TrackStatus::Coasting(_)) {
                return;
            }
            let near = |q: Pose| (e.x - q.x).hypot(e.y - q.y) < 0.02;
            if near(still.pose) {
                on_body.push(k);
                assert!(on_car_from.is_none(), "frame {k}: back on the body");
            } else if near(car_at(k as f64 * DT).pose) {
                on_car_from.get_or_insert(k);
            }
        },
    );
    assert_eq!(
        on_body.first(),
        Some(&0),
        "the body is taken first: {on_body:?}"
    );
    let switched = on_car_from.expect("never on the car");
    eprintln!(
        "on the body frames {:?}; on the car from frame {switched} ({} frames after it appeared)",
        (on_body.first(), on_body.last()),
        switched - 5
    );
    // The car appears at frame 5 and moves from its first frame.
    assert!(
        switched - 5 <= 20,
        "switched {} frames after the car appeared (goal 20): on the body {on_body:?}",
        switched - 5
    );
    let h = r.tracker.health(0);
    assert_eq!(h.switches, 1, "{h:?}");
    let (from, to, _) = h.last_switch.expect("switch recorded");
    assert!((from[0] - still.pose.x).hypot(from[1] - still.pose.y) < 0.02);
    let _ = to;
    // On the car at the end, confident (it moves).
    let e = r.tracker.results()[0].estimate;
    let truth = car_at(149.0 * DT).pose;
    assert!((e.x - truth.x).hypot(e.y - truth.y) < 0.005);
    assert!(h.confidence > 0.7, "{h:?}");
}

/// A still target of low confidence (the car's configured size 30 % off what the camera
/// sees) turns Suspect after 1 s still: its estimate is sent as Suspect. It recovers when it
/// moves. With the right size, the same still car is not Suspect.
#[test]
fn a_still_doubtful_target_is_suspect_and_a_good_one_is_not() {
    for (length, width, expect_suspect) in [(0.13, 0.065, true), (LENGTH, WIDTH, false)] {
        let mut r = rig(SceneConfig::default());
        r.tracker = retarget(
            &r,
            TargetConfig {
                length_m: length,
                width_m: width,
                ..car_target(SceneConfig::default().roof_height_m)
            },
        );
        let track = r.track.clone();
        let parked = truth_at(&track, 1.0, 1.5).cars[0];
        let parked = CarTruth {
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            ..parked
        };
        let mut suspect_from = None;
        run(
            &mut r,
            0,
            130,
            |_| vec![parked],
            |k, tr| {
                let e = tr.state_estimate(k as u64 + 1, Timestamp(0), Timestamp(0));
                if e.status == TrackingStatus::Suspect {
                    suspect_from.get_or_insert(k);
                } else {
                    assert!(
                        suspect_from.is_none(),
                        "frame {k}: suspect ended while still"
                    );
                }
            },
        );
        let h = r.tracker.health(0);
        if expect_suspect {
            let k = suspect_from.expect("suspect");
            assert!((100..=102).contains(&k), "suspect from frame {k}");
            assert!(h.confidence < 0.5, "{h:?}");
        } else {
            assert_eq!(suspect_from, None, "{h:?}");
            assert!(h.confidence > 0.5, "{h:?}");
        }
        // It drives off: no longer suspect once it has moved.
        let mut last = TrackingStatus::Lost;
        run(
            &mut r,
            130,
            160,
            |t| vec![truth_at(&track, 1.0 + (t - 1.3), 1.5).cars[0]],
            |k, tr| {
                last = tr
                    .state_estimate(k as u64 + 1, Timestamp(0), Timestamp(0))
                    .status
            },
        );
        assert_eq!(last, TrackingStatus::Tracking, "{length}");
    }
}

fn retarget(r: &common::Rig, t: TargetConfig) -> Tracker {
    let cal = racecars_vision::markers::calibrate_synthetic(&r.camera, &r.track, 3.0)
        .expect("calibration");
    Tracker::new(
        Default::default(),
        Default::default(),
        vec![t],
        cal.calibration,
        r.track.clone(),
        r.camera.camera().width(),
        r.camera.camera().height(),
    )
    .expect("tracker")
}

/// A target never found is named within 1 s with the reason: a colour range that matches
/// nothing, and a size that matches nothing (with the closest size seen).
#[test]
fn a_target_never_found_is_named_with_the_reason() {
    let track = common::track();
    let car = truth_at(&track, 1.0, 1.5).cars[0];
    let cases: [(TargetConfig, &str); 2] = [
        (
            TargetConfig {
                // Green: nothing in the scene.
                hsv_min: [50, 120, 30],
                hsv_max: [70, 255, 255],
                ..car_target(0.0)
            },
            "no_colour",
        ),
        (
            TargetConfig {
                length_m: 0.20,
                width_m: 0.10,
                size_tolerance: 0.3,
                ..car_target(0.0)
            },
            "none_of_size",
        ),
    ];
    for (target, code) in cases {
        let mut r = rig(SceneConfig::default());
        r.tracker = retarget(&r, target);
        let mut named_at = None;
        run(
            &mut r,
            0,
            110,
            |_| vec![car],
            |k, tr| {
                assert!(tr.results()[0].detection.is_none());
                if let Some(n) = tr.health(0).not_found {
                    named_at.get_or_insert((k, n));
                }
            },
        );
        let (k, n) = named_at.expect("named");
        assert_eq!(n.code(), code, "{n}");
        assert_eq!(k, 100, "named 1 s after the first frame");
        if let NotFound::NoneOfSize { closest_m, .. } = n {
            let [l, w] = closest_m.expect("closest size");
            // The car's blob at the half-resolution scan: within 25 % of its true size.
            assert!(
                (l - LENGTH).abs() < 0.025 && (w - WIDTH).abs() < 0.0125,
                "{l} x {w}"
            );
            let text = n.to_string();
            assert!(text.contains("none of its size: closest"), "{text}");
        }
    }
}

/// A car found while driving fast by a slow camera (3.6 m/s, 30 frames/s: 12 cm a frame): the
/// filter starts at rest, so its first predictions are a frame's travel behind; the jump gate
/// must not refuse the car for that. Tracked from the first frame on, never lost.
#[test]
fn a_fast_car_is_acquired_by_a_slow_camera() {
    let mut r = rig(SceneConfig::default());
    let track = r.track.clone();
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    let dt = 1.0 / 30.0;
    let mut measured = 0;
    for k in 0..40 {
        let t = k as f64 * dt;
        let truth = truth_at(&track, 1.0 + t, 3.6);
        r.camera.render(&truth, &mut frame).expect("render");
        let res = r.tracker.process(&frame, t, &mut phases).expect("process")[0];
        assert!(
            matches!(
                res.estimate.status,
                TrackStatus::Tracking | TrackStatus::Coasting(_)
            ),
            "frame {k}: {:?}",
            res.estimate.status
        );
        measured += res.detection.is_some() as usize;
    }
    assert!(measured >= 38, "measured in {measured} of 40 frames");
}
