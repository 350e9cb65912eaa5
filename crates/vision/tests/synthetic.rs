//! The synthetic camera: its geometry (round trips, tilt, orientation), what
//! a frame shows (asphalt, table, cars in their colour with their centroid and
//! heading where the camera model puts them, darker windows, distractors off
//! the track), illumination, determinism and the scene file's errors.

use opencv::core::{self, Mat, Rect, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use racecars_protocol::{CarList, CarTruth, Pose, Timestamp, Truth};
use racecars_track::Track;
use racecars_vision::camera::{CameraConfig, CameraModel};
use racecars_vision::synthetic::{SceneConfig, SceneError, SyntheticCamera};

fn repo(path: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(path)
}

fn default_track() -> Track {
    let path = repo("configs/tracks/default.csv");
    let text = std::fs::read_to_string(&path).expect("configs/tracks/default.csv");
    Track::from_tum_csv(&text, "default.csv")
        .expect("default track loads")
        .track
}

fn car(id: u32, x: f64, y: f64, yaw: f64, speed: f64) -> CarTruth {
    CarTruth {
        id,
        pose: Pose { x, y, yaw },
        vx: speed * yaw.cos(),
        vy: speed * yaw.sin(),
        yaw_rate: 0.0,
        length: 0.1,
        width: 0.05,
    }
}

fn truth(t: f64, cars: &[CarTruth]) -> Truth {
    Truth {
        sim_time: Timestamp::from_secs_f64(t),
        cars: CarList::try_from_slice(cars).expect("few cars"),
    }
}

/// Mean BGR of a (2r+1)^2 patch around a pixel.
fn patch_mean(img: &Mat, px: [f64; 2], r: i32) -> [f64; 3] {
    let (x, y) = (px[0].round() as i32, px[1].round() as i32);
    let roi = Mat::roi(img, Rect::new(x - r, y - r, 2 * r + 1, 2 * r + 1)).expect("patch in image");
    let m = core::mean(&roi, &core::no_array()).expect("mean");
    [m[0], m[1], m[2]]
}

/// HSV (OpenCV 8-bit scale: H 0..180, S and V 0..255) of a BGR colour.
fn hsv_of(bgr: [f64; 3]) -> [f64; 3] {
    let px = Mat::new_rows_cols_with_default(
        1,
        1,
        core::CV_8UC3,
        Scalar::new(bgr[0].round(), bgr[1].round(), bgr[2].round(), 0.0),
    )
    .expect("1x1");
    let mut hsv = Mat::default();
    imgproc::cvt_color_def(&px, &mut hsv, imgproc::COLOR_BGR2HSV).expect("hsv");
    let v = hsv.at_2d::<core::Vec3b>(0, 0).expect("pixel");
    [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])]
}

/// Mask of the pixels within `dh` of the hue of `bgr`, saturation at least
/// half of its own and value at least 40 (what an HSV car threshold does).
fn colour_mask(frame: &Mat, bgr: [u8; 3], dh: f64) -> Mat {
    let target = hsv_of(bgr.map(f64::from));
    let mut hsv = Mat::default();
    imgproc::cvt_color_def(frame, &mut hsv, imgproc::COLOR_BGR2HSV).expect("hsv");
    let mut mask = Mat::default();
    core::in_range(
        &hsv,
        &Scalar::new(target[0] - dh, 0.5 * target[1], 40.0, 0.0),
        &Scalar::new(target[0] + dh, 255.0, 255.0, 0.0),
        &mut mask,
    )
    .expect("in_range");
    mask
}

/// Centroid (pixels) and orientation (radians, image axes, mod pi) of the
/// mask's pixels inside a window around `centre`.
fn blob(mask: &Mat, centre: [f64; 2], half: i32) -> ([f64; 2], f64, f64) {
    let x0 = (centre[0].round() as i32 - half).max(0);
    let y0 = (centre[1].round() as i32 - half).max(0);
    let rect = Rect::new(
        x0,
        y0,
        (2 * half + 1).min(mask.cols() - x0),
        (2 * half + 1).min(mask.rows() - y0),
    );
    let roi = Mat::roi(mask, rect).expect("window");
    let m = imgproc::moments(&roi, true).expect("moments");
    assert!(m.m00 > 0.0, "no pixels of the colour near {centre:?}");
    let c = [f64::from(x0) + m.m10 / m.m00, f64::from(y0) + m.m01 / m.m00];
    let angle = 0.5 * (2.0 * m.mu11).atan2(m.mu20 - m.mu02);
    (c, angle, m.m00)
}

/// The difference of two axis angles, modulo pi, in (-pi/2, pi/2].
fn axis_diff(a: f64, b: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut d = (a - b) % pi;
    if d > 0.5 * pi {
        d -= pi;
    }
    if d <= -0.5 * pi {
        d += pi;
    }
    d
}

fn cameras_for_round_trip() -> Vec<CameraConfig> {
    let base = CameraConfig::default();
    vec![
        base.clone(),
        CameraConfig {
            yaw_deg: 33.0,
            tilt_deg: 8.0,
            k1: -0.12,
            k2: 0.02,
            ..base.clone()
        },
        CameraConfig {
            focal_px: Some(900.0),
            principal: Some([600.0, 530.0]),
            position: Some([1.2, 0.4, 1.6]),
            yaw_deg: -120.0,
            tilt_deg: -12.0,
            k1: 0.04,
            ..base
        },
    ]
}

#[test]
fn project_unproject_round_trip() {
    for cfg in cameras_for_round_trip() {
        let cam = CameraModel::new(&cfg, [-1.0, -0.8], [3.0, 2.0]).expect("valid camera");
        let mut worst: f64 = 0.0;
        for i in 0..21 {
            for j in 0..21 {
                let p = [-1.0 + 0.2 * f64::from(i), -0.8 + 0.14 * f64::from(j)];
                for z in [0.0, 0.03] {
                    let px = cam.project([p[0], p[1], z]).expect("in front");
                    let back = cam.unproject(px, z).expect("on the plane");
                    worst = worst.max((back[0] - p[0]).hypot(back[1] - p[1]));
                }
            }
        }
        // 1e-9 m: the Newton undistortion converges to machine precision, so
        // only rounding of a few metres' worth of arithmetic remains.
        assert!(worst < 1e-9, "{cfg:?}: round trip error {worst:e} m");
    }
}

#[test]
fn undistort_inverts_the_distortion() {
    for cfg in cameras_for_round_trip() {
        let cam = CameraModel::new(&cfg, [-1.0, -0.8], [3.0, 2.0]).expect("valid camera");
        let pinhole = CameraModel::new(
            &CameraConfig {
                focal_px: Some(cam.focal_px()),
                principal: Some(cam.principal()),
                position: Some(cam.position()),
                k1: 0.0,
                k2: 0.0,
                ..cfg.clone()
            },
            [-1.0, -0.8],
            [3.0, 2.0],
        )
        .expect("pinhole twin");
        let mut worst: f64 = 0.0;
        let mut largest_shift: f64 = 0.0;
        for i in 0..15 {
            for j in 0..15 {
                let p = [-1.0 + 0.28 * f64::from(i), -0.8 + 0.2 * f64::from(j), 0.0];
                let seen = cam.project(p).expect("in front");
                let ideal = pinhole.project(p).expect("in front");
                let back = cam.undistort(seen);
                worst = worst.max((back[0] - ideal[0]).hypot(back[1] - ideal[1]));
                largest_shift = largest_shift.max((seen[0] - ideal[0]).hypot(seen[1] - ideal[1]));
            }
        }
        // 1e-9 px: Newton on the radius to machine precision.
        assert!(worst < 1e-9, "{cfg:?}: undistortion error {worst:e} px");
        // The distortion itself is not negligible (else the test proves nothing).
        assert!(
            largest_shift > 1.0,
            "{cfg:?}: distortion only {largest_shift} px"
        );
    }
}

#[test]
fn tilt_moves_the_nadir_below_the_principal_point() {
    for tilt in [0.0_f64, 3.0, 10.0, -6.0] {
        let cfg = CameraConfig {
            tilt_deg: tilt,
            k1: 0.0,
            k2: 0.0,
            yaw_deg: 25.0,
            ..CameraConfig::default()
        };
        let cam = CameraModel::new(&cfg, [0.0, 0.0], [3.0, 2.0]).expect("valid camera");
        let c = cam.position();
        let nadir = cam.project([c[0], c[1], 0.0]).expect("below the camera");
        let pp = cam.principal();
        let expected_dy = cam.focal_px() * tilt.to_radians().tan();
        // 1e-9 px: exact pinhole geometry, no distortion.
        assert!(
            (nadir[0] - pp[0]).abs() < 1e-9,
            "tilt {tilt}: nadir x {nadir:?}"
        );
        assert!(
            (nadir[1] - pp[1] - expected_dy).abs() < 1e-9,
            "tilt {tilt}: nadir {nadir:?}, principal {pp:?}, expected dy {expected_dy}"
        );
    }
}

#[test]
fn straight_down_camera_shows_the_track_as_a_map() {
    let cfg = CameraConfig {
        tilt_deg: 0.0,
        k1: 0.0,
        ..CameraConfig::default()
    };
    let cam = CameraModel::new(&cfg, [0.0, 0.0], [3.0, 2.0]).expect("valid camera");
    let o = cam.project([1.5, 1.0, 0.0]).expect("centre");
    let east = cam.project([1.6, 1.0, 0.0]).expect("x + 0.1");
    let north = cam.project([1.5, 1.1, 0.0]).expect("y + 0.1");
    let px_per_dm = 0.1 / cam.metres_per_pixel();
    // Track +x to the right, +y up, 0.1 m = 0.1 / (metres per pixel) pixels (1e-6 px).
    assert!((east[0] - o[0] - px_per_dm).abs() < 1e-6 && (east[1] - o[1]).abs() < 1e-6);
    assert!((north[1] - o[1] + px_per_dm).abs() < 1e-6 && (north[0] - o[0]).abs() < 1e-6);
}

#[test]
fn default_focal_fits_the_track_with_its_margin() {
    let cfg = CameraConfig::default();
    let (lo, hi) = ([-0.5, -0.3], [3.5, 2.4]);
    let cam = CameraModel::new(&cfg, lo, hi).expect("valid camera");
    let m = cfg.margin_m;
    let (w, h) = (f64::from(cam.width()) - 1.0, f64::from(cam.height()) - 1.0);
    let mut slack = f64::INFINITY;
    for i in 0..=100 {
        let t = f64::from(i) / 100.0;
        for p in [
            [lo[0] - m + t * (hi[0] - lo[0] + 2.0 * m), lo[1] - m],
            [lo[0] - m + t * (hi[0] - lo[0] + 2.0 * m), hi[1] + m],
            [lo[0] - m, lo[1] - m + t * (hi[1] - lo[1] + 2.0 * m)],
            [hi[0] + m, lo[1] - m + t * (hi[1] - lo[1] + 2.0 * m)],
        ] {
            let q = cam.project([p[0], p[1], 0.0]).expect("in front");
            slack = slack.min(q[0]).min(q[1]).min(w - q[0]).min(h - q[1]);
        }
    }
    // Inside, and touching an edge to within 0.5 px (the fit samples 64 points an edge).
    assert!(
        (-1e-6..0.5).contains(&slack),
        "slack to the image edge {slack} px"
    );
}

#[test]
fn camera_errors_name_the_key() {
    let bad = [
        (
            CameraConfig {
                width: 0,
                ..Default::default()
            },
            "camera.width must be > 0",
        ),
        (
            CameraConfig {
                focal_px: Some(-3.0),
                ..Default::default()
            },
            "camera.focal_px",
        ),
        (
            CameraConfig {
                tilt_deg: 75.0,
                ..Default::default()
            },
            "camera.tilt_deg",
        ),
        (
            CameraConfig {
                position: Some([0.0, 0.0, -1.0]),
                ..Default::default()
            },
            "camera.position",
        ),
        (
            CameraConfig {
                k1: -2.0,
                ..Default::default()
            },
            "camera.k1",
        ),
    ];
    for (cfg, key) in bad {
        let err = CameraModel::new(&cfg, [0.0, 0.0], [3.0, 2.0]).expect_err(key);
        assert!(err.to_string().contains(key), "{err} should name {key}");
    }
}

/// One camera over the default track, shared by the rendering tests.
fn scene(cfg: &SceneConfig) -> (SyntheticCamera, Track) {
    let track = default_track();
    let cam = SyntheticCamera::new(cfg, &track).expect("scene builds");
    (cam, track)
}

#[test]
fn asphalt_on_the_track_and_table_outside() {
    let (mut cam, track) = scene(&SceneConfig::default());
    let mut frame = Mat::default();
    cam.render(&truth(0.0, &[]), &mut frame).expect("render");
    assert_eq!(
        (frame.cols(), frame.rows(), frame.typ()),
        (1280, 1024, core::CV_8UC3)
    );
    for s in [0.5, 2.0, 4.3, 7.7] {
        // Between the centre line's dashes and the border line: plain asphalt.
        let p = track.position(s) + track.normal(s) * (0.5 * track.width_right(s));
        let px = cam.camera().project([p.x, p.y, 0.0]).expect("visible");
        let bgr = patch_mean(&frame, px, 2);
        let hsv = hsv_of(bgr);
        // Asphalt BGR 62 under a gain of 0.66..1: dark (V < 75) and grey (S < 40).
        assert!(hsv[2] < 75.0 && hsv[1] < 40.0, "s = {s}: {bgr:?}");
        // The table 0.15 m beyond the right border: brighter and brownish (R > B).
        let q = track.position(s) + track.normal(s) * (track.width_right(s) + 0.15);
        let qx = cam.camera().project([q.x, q.y, 0.0]).expect("visible");
        let t = patch_mean(&frame, qx, 2);
        let near_distractor = cam
            .distractor_positions()
            .iter()
            .any(|d| (d[0] - q.x).hypot(d[1] - q.y) < 0.12);
        if !near_distractor {
            assert!(
                t[2] > t[0] + 15.0 && hsv_of(t)[2] > 75.0,
                "s = {s}: table {t:?}"
            );
        }
    }
    // The image corner is table (the track has a margin of 0.1 m at least).
    let corner = patch_mean(&frame, [6.0, 6.0], 3);
    assert!(corner[2] > corner[0] + 10.0, "corner {corner:?}");
}

/// Centroid (track metres) and orientation (radians, track axes, mod pi) of
/// the mask's pixels inside a window around `centre`, each pixel mapped back
/// to the plane at height `z`: the silhouette's geometry on the track,
/// without the keystone of the tilted camera (which alone turns a blob's
/// pixel-domain principal axis by up to ~1 degree near the image edge).
fn blob_on_plane(
    mask: &Mat,
    cam: &CameraModel,
    centre: [f64; 2],
    half: i32,
    z: f64,
) -> ([f64; 2], f64) {
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let (cx, cy) = (centre[0].round() as i32, centre[1].round() as i32);
    for y in (cy - half).max(0)..(cy + half + 1).min(mask.rows()) {
        for x in (cx - half).max(0)..(cx + half + 1).min(mask.cols()) {
            if *mask.at_2d::<u8>(y, x).expect("pixel") == 0 {
                continue;
            }
            let p = cam
                .unproject([f64::from(x), f64::from(y)], z)
                .expect("on the plane");
            n += 1.0;
            sx += p[0];
            sy += p[1];
            sxx += p[0] * p[0];
            syy += p[1] * p[1];
            sxy += p[0] * p[1];
        }
    }
    assert!(n > 0.0, "no pixels of the colour near {centre:?}");
    let (mx, my) = (sx / n, sy / n);
    let (mu20, mu02, mu11) = (sxx / n - mx * mx, syy / n - my * my, sxy / n - mx * my);
    ([mx, my], 0.5 * (2.0 * mu11).atan2(mu20 - mu02))
}

/// A car's image: the pixel centroid's error against the projected pose
/// (pixels), the silhouette's centroid error on the roof plane (metres), its
/// signed heading error there (degrees, mod 180) and its area (pixels).
fn car_blob_errors(
    cam: &mut SyntheticCamera,
    c: CarTruth,
    t: f64,
    frame: &mut Mat,
) -> (f64, f64, f64, f64) {
    cam.render(&truth(t, &[c]), frame).expect("render");
    let h = cam.config().roof_height_m;
    let expected = cam
        .camera()
        .project([c.pose.x, c.pose.y, h])
        .expect("visible");
    let mask = colour_mask(frame, cam.config().car_colour_bgr, 8.0);
    let (centroid, _, area) = blob(&mask, expected, 40);
    let err_px = (centroid[0] - expected[0]).hypot(centroid[1] - expected[1]);
    let (on_plane, angle) = blob_on_plane(&mask, cam.camera(), expected, 40, h);
    let err_m = (on_plane[0] - c.pose.x).hypot(on_plane[1] - c.pose.y);
    (
        err_px,
        err_m,
        axis_diff(angle, c.pose.yaw).to_degrees(),
        area,
    )
}

#[test]
fn car_centroid_and_heading_follow_the_pose() {
    let cfg = SceneConfig::default();
    let (mut cam, track) = scene(&cfg);
    let mut frame = Mat::default();
    let mpp = cam.camera().metres_per_pixel();
    // The body minus its windows is about 0.0039 m^2.
    let expected_area = 0.0039 / (mpp * mpp);
    let (mut worst_c, mut worst_m, mut worst_a, mut worst_mean_a, mut sum_a2, mut count) =
        (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64, 0.0, 0);
    for (k, (s, yaw_off, speed)) in [
        (0.7, 0.0, 0.0),
        (2.1, 0.5, 2.5),
        (3.9, 1.3, 0.0),
        (3.9, std::f64::consts::FRAC_PI_2, 0.0),
        (5.5, 2.4, 3.0),
        (8.2, -0.9, 1.0),
    ]
    .into_iter()
    .enumerate()
    {
        let p = track.position(s);
        let t = track.tangent(s);
        let yaw = t.y.atan2(t.x) + yaw_off;
        // Each pose at 3 x 3 sub-pixel offsets (a third of a pixel apart):
        // thresholding a 16 px wide blob moves an edge by a whole pixel when
        // it crosses a pixel centre, which tilts the second moments by up to
        // ~2 degrees in one frame; the mean over the offsets is what the
        // renderer gets right or wrong.
        let mut sum_a = 0.0;
        for i in -1..=1 {
            for j in -1..=1 {
                let (dx, dy) = (f64::from(i) * mpp / 3.0, f64::from(j) * mpp / 3.0);
                let c = car(0, p.x + dx, p.y + dy, yaw, speed);
                let (err_c, err_m, err_a, area) =
                    car_blob_errors(&mut cam, c, 0.01 * k as f64, &mut frame);
                worst_m = worst_m.max(err_m);
                // Area within 25 %: the threshold keeps edge pixels down to
                // about a quarter coverage, which grows a 30 x 15 px blob.
                assert!(
                    (area / expected_area - 1.0).abs() < 0.25,
                    "area {area} px, expected about {expected_area}"
                );
                worst_c = worst_c.max(err_c);
                worst_a = worst_a.max(err_a.abs());
                sum_a += err_a;
                sum_a2 += err_a * err_a;
                count += 1;
            }
        }
        println!(
            "pose s {s} yaw {yaw:.3}: mean heading error {:.3} deg",
            sum_a / 9.0
        );
        worst_mean_a = worst_mean_a.max((sum_a / 9.0).abs());
    }
    let rms_a = (sum_a2 / f64::from(count)).sqrt();
    println!(
        "car blob over {count} frames: worst centroid error {worst_c:.3} px ({:.2} mm on the roof plane), heading error worst {worst_a:.3} deg, \
         RMS {rms_a:.3} deg, worst mean over sub-pixel offsets {worst_mean_a:.3} deg",
        worst_m * 1e3
    );
    // 1 px (~3 mm): the silhouette and windows are symmetric about the
    // centre; what remains is anti-aliasing, noise and perspective.
    assert!(worst_c < 1.0, "centroid error {worst_c} px");
    // 1 degree for the mean over sub-pixel offsets (the renderer's own
    // error), 2 degrees for any single frame (binarisation, see above).
    assert!(worst_mean_a < 1.0, "mean heading error {worst_mean_a} deg");
    assert!(worst_a < 2.0, "heading error {worst_a} deg");
    // 2 mm on the roof plane: well inside the VPU's 3 mm RMS budget.
    assert!(worst_m < 2e-3, "centroid on the plane off by {worst_m} m");
}

/// Extent (metres) of the mask's pixels, mapped to the plane at height `z`,
/// along and across the direction `yaw`, inside a window around `centre`.
fn extent_on_plane(
    mask: &Mat,
    cam: &CameraModel,
    centre: [f64; 2],
    half: i32,
    z: f64,
    yaw: f64,
) -> [f64; 2] {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let (cx, cy) = (centre[0].round() as i32, centre[1].round() as i32);
    for y in cy - half..=cy + half {
        for x in cx - half..=cx + half {
            if *mask.at_2d::<u8>(y, x).expect("pixel") == 0 {
                continue;
            }
            let p = cam
                .unproject([f64::from(x), f64::from(y)], z)
                .expect("on the plane");
            let (u, v) = (c * p[0] + s * p[1], -s * p[0] + c * p[1]);
            lo = [lo[0].min(u), lo[1].min(v)];
            hi = [hi[0].max(u), hi[1].max(v)];
        }
    }
    [hi[0] - lo[0], hi[1] - lo[1]]
}

#[test]
fn motion_blur_smears_the_car_along_its_motion() {
    let cfg = SceneConfig {
        exposure_s: 0.01,
        noise_sigma: 0.0,
        ..SceneConfig::default()
    };
    let (mut cam, track) = scene(&cfg);
    let mpp = cam.camera().metres_per_pixel();
    let p = track.position(6.0);
    let t = track.tangent(6.0);
    let yaw = t.y.atan2(t.x);
    let h = cfg.roof_height_m;
    let centre = cam.camera().project([p.x, p.y, h]).expect("visible");
    let mut frame = Mat::default();
    let mut measure = |speed: f64| {
        cam.render(&truth(0.0, &[car(0, p.x, p.y, yaw, speed)]), &mut frame)
            .expect("render");
        let mask = colour_mask(&frame, cfg.car_colour_bgr, 8.0);
        let (centroid, _, _) = blob(&mask, centre, 45);
        let ext = extent_on_plane(&mask, cam.camera(), centre, 45, h, yaw);
        (
            ext,
            (centroid[0] - centre[0]).hypot(centroid[1] - centre[1]),
        )
    };
    let (still, _) = measure(0.0);
    let speed = 4.0;
    let (moving, off) = measure(speed);
    let b = speed * cfg.exposure_s; // 4 cm of travel during the exposure
    let grow = moving[0] - still[0];
    println!(
        "blur: {b} m travel, extent along {:.4} -> {:.4} m, across {:.4} -> {:.4} m",
        still[0], moving[0], still[1], moving[1]
    );
    // The threshold keeps pixels of the smeared ends down to roughly a
    // quarter to three quarters of the car's colour, so the mask grows by
    // between 0.3 and 1.2 times the travel.
    assert!(
        grow > 0.3 * b && grow < 1.2 * b,
        "extent grew {grow} m for {b} m of travel"
    );
    // Across the motion nothing changes (1.5 px: a pixel of edge either side).
    assert!(
        (moving[1] - still[1]).abs() < 1.5 * mpp,
        "width {} -> {}",
        still[1],
        moving[1]
    );
    // The smear is centred on the pose (the exposure is centred on sim_time): 1 px.
    assert!(off < 1.0, "blurred centroid off by {off} px");
}

#[test]
fn sensor_noise_has_its_sigma_and_changes_every_frame() {
    let cfg = SceneConfig {
        flicker_amplitude: 0.0,
        ..SceneConfig::default()
    };
    let (mut cam, _) = scene(&cfg);
    let (mut a, mut b) = (Mat::default(), Mat::default());
    cam.render(&truth(0.0, &[]), &mut a).expect("render");
    cam.render(&truth(0.01, &[]), &mut b).expect("render");
    // A 40 x 40 table patch near the top-left corner (no markings there).
    let rect = Rect::new(20, 20, 40, 40);
    let (pa, pb) = (
        Mat::roi(&a, rect).expect("roi"),
        Mat::roi(&b, rect).expect("roi"),
    );
    let mut fa = Mat::default();
    let mut fb = Mat::default();
    pa.convert_to(&mut fa, core::CV_32F, 1.0, 0.0).expect("f32");
    pb.convert_to(&mut fb, core::CV_32F, 1.0, 0.0).expect("f32");
    let mut diff = Mat::default();
    core::subtract(&fa, &fb, &mut diff, &core::no_array(), -1).expect("diff");
    let (mut mean, mut std) = (Scalar::default(), Scalar::default());
    core::mean_std_dev(&diff, &mut mean, &mut std, &core::no_array()).expect("std");
    // Two independent draws: std of the difference sqrt(2) sigma (noise is
    // stored rounded to integers, + 1/12 variance each); 15 % for 1600
    // samples a channel and the noise table's finite length.
    let want = (2.0 * (cfg.noise_sigma.powi(2) + 1.0 / 12.0)).sqrt();
    for c in 0..3 {
        assert!(
            (std[c] / want - 1.0).abs() < 0.15,
            "channel {c}: std {} vs {want}",
            std[c]
        );
        assert!(
            mean[c].abs() < 0.5,
            "channel {c}: mean difference {}",
            mean[c]
        );
    }
}

#[test]
fn windows_are_darker_than_the_body_and_wheels_are_dark() {
    let cfg = SceneConfig {
        noise_sigma: 0.0,
        ..SceneConfig::default()
    };
    let (mut cam, track) = scene(&cfg);
    let p = track.position(1.0);
    let t = track.tangent(1.0);
    let yaw = t.y.atan2(t.x);
    let mut frame = Mat::default();
    cam.render(&truth(0.0, &[car(0, p.x, p.y, yaw, 0.0)]), &mut frame)
        .expect("render");
    let (c, s) = (yaw.cos(), yaw.sin());
    let at = |bx: f64, by: f64, z: f64| {
        cam.camera()
            .project([p.x + c * bx - s * by, p.y + s * bx + c * by, z])
            .expect("visible")
    };
    let h = cfg.roof_height_m;
    let body = hsv_of(patch_mean(&frame, at(-0.01, 0.0, h), 1));
    let windscreen = hsv_of(patch_mean(&frame, at(0.015, 0.0, h), 1));
    let rear = hsv_of(patch_mean(&frame, at(-0.03, 0.0, h), 0));
    // Windows well below the body in brightness (V), so a value threshold
    // separates them; 0.6 leaves room for anti-aliasing at 3 px wide windows.
    assert!(
        windscreen[2] < 0.6 * body[2],
        "windscreen {windscreen:?} vs body {body:?}"
    );
    assert!(
        rear[2] < 0.6 * body[2],
        "rear window {rear:?} vs body {body:?}"
    );
    // The body keeps the car's hue (within 4 of OpenCV's 180 steps).
    let car_hsv = hsv_of(cfg.car_colour_bgr.map(f64::from));
    assert!(
        (body[0] - car_hsv[0]).abs() <= 4.0,
        "body {body:?} vs car {car_hsv:?}"
    );
    // A wheel sticks out beside the body: dark at 0.55 width from the axis.
    let wheel = patch_mean(&frame, at(0.032, 0.0275, 0.5 * h), 0);
    assert!(wheel.iter().all(|&v| v < 60.0), "wheel {wheel:?}");
}

#[test]
fn obstacles_have_their_own_colours() {
    let cfg = SceneConfig::default();
    let (mut cam, track) = scene(&cfg);
    let mut frame = Mat::default();
    let cars: Vec<CarTruth> = (0..4)
        .map(|id| {
            let s = 1.0 + 1.5 * f64::from(id);
            let p = track.position(s);
            let t = track.tangent(s);
            car(id, p.x, p.y, t.y.atan2(t.x), 0.0)
        })
        .collect();
    cam.render(&truth(0.0, &cars), &mut frame).expect("render");
    for c in &cars {
        let colour = cfg.colour_of(c.id);
        let expected = cam
            .camera()
            .project([c.pose.x, c.pose.y, cfg.roof_height_m])
            .expect("visible");
        let mask = colour_mask(&frame, colour, 8.0);
        let (centroid, _, area) = blob(&mask, expected, 40);
        assert!(area > 100.0, "car {} too small: {area}", c.id);
        // 1 px as for the controlled car.
        let err = (centroid[0] - expected[0]).hypot(centroid[1] - expected[1]);
        assert!(err < 1.0, "car {} centroid off by {err} px", c.id);
    }
    // The controlled car's colour appears near car 0 only, not on the obstacles.
    let mask = colour_mask(&frame, cfg.car_colour_bgr, 8.0);
    for c in &cars[1..] {
        let at = cam
            .camera()
            .project([c.pose.x, c.pose.y, cfg.roof_height_m])
            .expect("visible");
        let roi = Mat::roi(
            &mask,
            Rect::new(at[0] as i32 - 15, at[1] as i32 - 15, 31, 31),
        )
        .expect("roi");
        assert_eq!(
            core::count_non_zero(&roi).expect("count"),
            0,
            "car {}",
            c.id
        );
    }
}

#[test]
fn distractors_lie_off_the_track_and_half_are_car_coloured() {
    let cfg = SceneConfig::default();
    let (mut cam, track) = scene(&cfg);
    let d = cam.distractor_positions().to_vec();
    assert_eq!(d.len(), cfg.distractors as usize, "all distractors placed");
    let samples = track.samples(0.005);
    for p in &d {
        let clearance = samples
            .iter()
            .map(|s| {
                // Distance to the track surface near this sample.
                let off = (p[0] - s.position.x) * s.normal.x + (p[1] - s.position.y) * s.normal.y;
                let along =
                    (p[0] - s.position.x) * s.tangent.x + (p[1] - s.position.y) * s.tangent.y;
                let lat = if off > 0.0 {
                    off - s.width_right
                } else {
                    -off - s.width_left
                };
                if along.abs() <= 0.0025 {
                    lat
                } else {
                    f64::INFINITY
                }
            })
            .fold(f64::INFINITY, f64::min);
        let centre = samples
            .iter()
            .map(|s| {
                (p[0] - s.position.x).hypot(p[1] - s.position.y) - s.width_left.max(s.width_right)
            })
            .fold(f64::INFINITY, f64::min);
        // At least 0.08 m from the track surface (centre of the object; its
        // size is kept clear too, the test checks the centre).
        assert!(
            centre.min(clearance) >= 0.08 - 1e-9,
            "distractor {p:?}: {centre} / {clearance} m"
        );
    }
    let mut frame = Mat::default();
    cam.render(&truth(0.0, &[]), &mut frame).expect("render");
    let mask = colour_mask(&frame, cfg.car_colour_bgr, 8.0);
    let car_coloured = d
        .iter()
        .filter(|p| {
            let px = cam.camera().project([p[0], p[1], 0.0]).expect("visible");
            *mask
                .at_2d::<u8>(px[1].round() as i32, px[0].round() as i32)
                .expect("pixel")
                > 0
        })
        .count();
    assert_eq!(
        car_coloured,
        d.len().div_ceil(2),
        "half of them in the car's colour"
    );
}

#[test]
fn flicker_changes_brightness_but_not_the_hue() {
    let cfg = SceneConfig {
        noise_sigma: 0.0,
        ..SceneConfig::default()
    };
    let (mut cam, track) = scene(&cfg);
    let p = track.position(3.0);
    let t = track.tangent(3.0);
    let c = car(0, p.x, p.y, t.y.atan2(t.x), 0.0);
    let at = cam
        .camera()
        .project([p.x - 0.01 * t.x, p.y - 0.01 * t.y, cfg.roof_height_m])
        .expect("visible");
    let table = {
        let q = p + track.normal(3.0) * (track.width_right(3.0) + 0.12);
        cam.camera().project([q.x, q.y, 0.0]).expect("visible")
    };
    let mut a = Mat::default();
    let mut b = Mat::default();
    cam.render(&truth(0.0, &[c]), &mut a).expect("render");
    cam.render(&truth(0.25 * cfg.flicker_period_s, &[c]), &mut b)
        .expect("render");
    let (ca, cb) = (hsv_of(patch_mean(&a, at, 1)), hsv_of(patch_mean(&b, at, 1)));
    let (ta, tb) = (patch_mean(&a, table, 2), patch_mean(&b, table, 2));
    let ratio = |x: [f64; 3], y: [f64; 3]| (y[0] + y[1] + y[2]) / (x[0] + x[1] + x[2]);
    // Brightness 1 at t = 0 and 1 + a at T/4; 3 % for 8-bit rounding.
    let want = 1.0 + cfg.flicker_amplitude;
    assert!(
        (ratio(ta, tb) - want).abs() < 0.03,
        "table ratio {}",
        ratio(ta, tb)
    );
    assert!(
        (cb[2] / ca[2] - want).abs() < 0.03,
        "car V {ca:?} -> {cb:?}"
    );
    // Hue unchanged to within 2 of 180 steps (rounding of dark channels).
    assert!((ca[0] - cb[0]).abs() <= 2.0, "car hue {ca:?} -> {cb:?}");
}

#[test]
fn same_seed_same_frames_other_seed_other_scene() {
    let cfg = SceneConfig::default();
    let (mut one, track) = scene(&cfg);
    let mut two = SyntheticCamera::new(&cfg, &track).expect("scene");
    let p = track.position(2.0);
    let tr = truth(0.3, &[car(0, p.x, p.y, 0.3, 2.0)]);
    let (mut a, mut b) = (Mat::default(), Mat::default());
    for _ in 0..2 {
        one.render(&tr, &mut a).expect("render");
        two.render(&tr, &mut b).expect("render");
        let mut diff = Mat::default();
        core::absdiff(&a, &b, &mut diff).expect("absdiff");
        let max = core::norm(&diff, core::NORM_INF, &core::no_array()).expect("norm");
        assert_eq!(max, 0.0, "same seed, same frame");
    }
    let other = SyntheticCamera::new(&SceneConfig { seed: 2, ..cfg }, &track).expect("scene");
    assert_ne!(one.distractor_positions(), other.distractor_positions());
}

#[test]
fn render_reuses_the_output_and_restores_the_background() {
    let (mut cam, track) = scene(&SceneConfig {
        noise_sigma: 0.0,
        flicker_amplitude: 0.0,
        ..SceneConfig::default()
    });
    let p = track.position(4.0);
    let mut frame = Mat::default();
    cam.render(&truth(0.0, &[car(0, p.x, p.y, 1.0, 3.0)]), &mut frame)
        .expect("render");
    let ptr = frame.data();
    let mut empty = Mat::default();
    cam.render(&truth(0.0, &[]), &mut frame).expect("render");
    cam.render(&truth(0.0, &[]), &mut empty).expect("render");
    assert_eq!(frame.data(), ptr, "no reallocation of a matching output");
    // Without noise and flicker, a frame without cars after one with a car is
    // the bare background: the car was not left behind.
    let mut diff = Mat::default();
    core::absdiff(&frame, &empty, &mut diff).expect("absdiff");
    assert_eq!(
        core::norm(&diff, core::NORM_INF, &core::no_array()).expect("norm"),
        0.0
    );
}

#[test]
fn calibration_markers_are_white_discs() {
    let (cam, track) = scene(&SceneConfig::default());
    let markers: Vec<[f64; 2]> = [0.3, 2.5, 5.0, 7.5]
        .iter()
        .map(|&s| {
            let p = track.position(s) + track.normal(s) * 0.08;
            [p.x, p.y]
        })
        .collect();
    let mut frame = Mat::default();
    cam.render_markers(&markers, &mut frame).expect("render");
    for m in &markers {
        let px = cam.camera().project([m[0], m[1], 0.0]).expect("visible");
        let v = patch_mean(&frame, px, 1);
        // White under a gain of 0.66..1 and noise: above 150 in every channel.
        assert!(v.iter().all(|&x| x > 150.0), "marker {m:?}: {v:?}");
    }
}

#[test]
fn scene_file_holds_the_defaults() {
    let path = repo("configs/vision/scene.toml");
    let cfg = SceneConfig::from_file(&path).expect("scene.toml parses");
    assert_eq!(cfg, SceneConfig::default());
}

#[test]
fn scene_errors_name_file_line_and_key() {
    let cases = [
        (
            "seed = 1\nnoise_sigmaa = 2.0\n",
            "scene.toml:2",
            "noise_sigmaa",
        ),
        (
            "seed = 1\n\n[camera]\nwidth = 0\n",
            "scene.toml:4",
            "camera.width",
        ),
        ("[camera]\nyaw_deg = \"north\"\n", "scene.toml:2", "yaw_deg"),
        (
            "exposure_s = 0.0\nflicker_period_s = -4.0\n",
            "scene.toml:2",
            "flicker_period_s",
        ),
        (
            "obstacle_colours_bgr = []\n",
            "scene.toml:1",
            "obstacle_colours_bgr",
        ),
        (
            "car_colour_bgr = [300, 0, 0]\n",
            "scene.toml:1",
            "car_colour_bgr",
        ),
    ];
    for (text, place, key) in cases {
        let err = SceneConfig::from_toml_str(text, "scene.toml").expect_err(text);
        let msg = err.to_string();
        assert!(msg.contains(place) && msg.contains(key), "{text:?}: {msg}");
        assert!(matches!(
            err,
            SceneError::Parse(_) | SceneError::Value { .. }
        ));
    }
}

#[test]
fn render_time() {
    let (mut cam, track) = scene(&SceneConfig::default());
    let cars: Vec<CarTruth> = (0..3)
        .map(|id| {
            let s = 1.0 + 2.0 * f64::from(id);
            let p = track.position(s);
            let t = track.tangent(s);
            car(id, p.x, p.y, t.y.atan2(t.x), 2.5)
        })
        .collect();
    let mut frame = Mat::default();
    let mut times = Vec::new();
    for k in 0..30 {
        let tr = truth(0.01 * f64::from(k), &cars);
        let start = std::time::Instant::now();
        cam.render(&tr, &mut frame).expect("render");
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    // Reported, not asserted (timing depends on the machine and profile).
    println!(
        "render 1280x1024 with 3 moving cars: median {:.2} ms, max {:.2} ms",
        times[times.len() / 2],
        times[times.len() - 1]
    );
}
