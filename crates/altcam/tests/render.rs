//! The renderer's output exists and agrees with its own truth.

use opencv::core::{self, Mat, Point, Rect, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;
use racecars_altcam::render::bgr_to_hsv;
use racecars_altcam::{AltCam, DistractorKind, SceneConfig, render_to_dir};
use racecars_track::{Track, Vec2};
use std::path::PathBuf;

fn track() -> Track {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/tracks/default.csv"
    );
    racecars_track::from_file(path)
        .expect("default track")
        .track
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("altcam-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Median H, S, V of the 3x3 pixels around a point.
fn hsv_at(image: &Mat, p: [f64; 2]) -> [u8; 3] {
    let mut hsv = Mat::default();
    imgproc::cvt_color(image, &mut hsv, imgproc::COLOR_BGR2HSV, 0).unwrap();
    let (u, v) = (p[0].round() as i32, p[1].round() as i32);
    let mut ch: [Vec<u8>; 3] = Default::default();
    for dv in -1..=1 {
        for du in -1..=1 {
            let px = hsv.at_2d::<core::Vec3b>(v + dv, u + du).unwrap();
            for k in 0..3 {
                ch[k].push(px[k]);
            }
        }
    }
    let mut out = [0u8; 3];
    for k in 0..3 {
        ch[k].sort_unstable();
        out[k] = ch[k][4];
    }
    out
}

fn is_paint(hsv: [u8; 3], paint: [u8; 3]) -> bool {
    let dh = (hsv[0] as i32 - paint[0] as i32).rem_euclid(180);
    let dh = dh.min(180 - dh);
    dh <= 10 && hsv[1] >= 110 && hsv[2] >= 50
}

#[test]
fn render_to_dir_writes_consistent_files() {
    let out = tmp("dir");
    let scene = SceneConfig {
        write_avi: true,
        ..SceneConfig::default()
    };
    let s = render_to_dir(&scene, &track(), &out, Some(12)).unwrap();
    assert_eq!(s.frames, 12);
    for k in 0..12 {
        let p = out.join(format!("frames/frame_{k:05}.jpg"));
        let img = imgcodecs::imread(p.as_os_str(), imgcodecs::IMREAD_COLOR).unwrap();
        assert_eq!((img.cols(), img.rows()), (1280, 1024), "{}", p.display());
    }
    assert!(!out.join("frames/frame_00012.jpg").exists());
    let truth = std::fs::read_to_string(out.join("truth.csv")).unwrap();
    let lines: Vec<&str> = truth.lines().collect();
    assert_eq!(lines[0], "frame,t_s,x,y,yaw");
    assert_eq!(lines.len(), 13, "one truth row a frame");
    for (k, l) in lines[1..].iter().enumerate() {
        let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
        assert_eq!(f.len(), 5);
        assert_eq!(f[0] as usize, k);
        assert!((f[1] - k as f64 / scene.fps).abs() < 1e-6);
    }
    let png =
        imgcodecs::imread(out.join("markers.png").as_os_str(), imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!((png.cols(), png.rows()), (1280, 1024));
    let markers: toml::Value =
        toml::from_str(&std::fs::read_to_string(out.join("markers.toml")).unwrap()).unwrap();
    let list = markers["markers"].as_array().unwrap();
    assert_eq!(list.len(), s.markers);
    assert!(s.markers >= 8, "{} markers", s.markers);
    assert!(markers.get("focal_px").is_some() && markers.get("camera_position_m").is_some());
    for name in ["car.toml", "camera.toml", "objects.toml", "scene.toml"] {
        let text = std::fs::read_to_string(out.join(name)).unwrap();
        let _: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    // The written scene reads back as the scene used.
    let back = SceneConfig::from_file(&out.join("scene.toml")).unwrap();
    assert_eq!(back, scene);
    let avi = std::fs::metadata(out.join("video.avi")).unwrap();
    assert!(avi.len() > 12 * 20_000, "avi {} bytes", avi.len());
    // The car's paint as seen: the paint's hue, saturated.
    assert!(
        is_paint(s.car.seen.median_hsv, s.car.colour_hsv),
        "{:?}",
        s.car
    );
    assert!(s.car.apparent_size_px[0] > 2.0 * s.car.apparent_size_px[1] * 0.8);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_car_centre_is_seen_in_the_car_colour() {
    let scene = SceneConfig::default();
    let cam = AltCam::new(&scene, &track()).unwrap();
    let paint = bgr_to_hsv(scene.car.colour_bgr).unwrap();
    let n = cam.default_frame_count();
    assert!(n > 300, "{n} frames a lap");
    for k in [0, 41, n / 5, n / 3, n / 2, 2 * n / 3, n - 1] {
        let f = cam.render_frame(k).unwrap();
        let p = f.pose;
        let px = cam
            .camera()
            .project([p.x, p.y, scene.car.roof_height_m])
            .unwrap();
        let hsv = hsv_at(&f.image, px);
        assert!(
            is_paint(hsv, paint),
            "frame {k}: HSV {hsv:?} at {px:?}, paint {paint:?}"
        );
        // 15 cm beside the car (on asphalt or table) is not the car's colour.
        let (s, c) = p.yaw.sin_cos();
        let aside = cam
            .camera()
            .project([p.x - 0.15 * s, p.y + 0.15 * c, 0.0])
            .unwrap();
        assert!(!is_paint(hsv_at(&f.image, aside), paint), "frame {k}");
    }
}

#[test]
fn markers_are_where_the_markers_file_says() {
    let scene = SceneConfig::default();
    let cam = AltCam::new(&scene, &track()).unwrap();
    let img = cam.render_markers().unwrap();
    let mut grey = Mat::default();
    imgproc::cvt_color(&img, &mut grey, imgproc::COLOR_BGR2GRAY, 0).unwrap();
    let text = cam.markers_toml();
    let file: toml::Value = toml::from_str(&text).unwrap();
    let list = file["markers"].as_array().unwrap();
    assert_eq!(list.len(), cam.markers().len());
    let mut worst = 0.0f64;
    for (m, entry) in cam.markers().iter().zip(list) {
        let hint: Vec<f64> = entry["pixel"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        let track: Vec<f64> = entry["track"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        let truth = cam.camera().project([track[0], track[1], 0.0]).unwrap();
        let e = (hint[0] - truth[0]).hypot(hint[1] - truth[1]);
        assert!(
            e <= scene.markers.hint_error_px + 0.08,
            "hint {e:.2} px off"
        );
        // The disc in the picture: the bright blob nearest the hint, its area centroid.
        let r = 15;
        let rect = Rect::new(
            hint[0].round() as i32 - r,
            hint[1].round() as i32 - r,
            2 * r + 1,
            2 * r + 1,
        );
        let roi = Mat::roi(&grey, rect).unwrap();
        let mut bin = Mat::default();
        imgproc::threshold(
            &roi,
            &mut bin,
            0.0,
            255.0,
            imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
        )
        .unwrap();
        let mut contours: Vector<Vector<Point>> = Vector::new();
        imgproc::find_contours(
            &bin,
            &mut contours,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_NONE,
            Point::new(rect.x, rect.y),
        )
        .unwrap();
        let best = contours
            .iter()
            .filter_map(|c| {
                let mo = imgproc::moments(&c, false).unwrap();
                (mo.m00 > 10.0).then(|| [mo.m10 / mo.m00, mo.m01 / mo.m00])
            })
            .min_by(|a, b| {
                let da = (a[0] - hint[0]).hypot(a[1] - hint[1]);
                let db = (b[0] - hint[0]).hypot(b[1] - hint[1]);
                da.total_cmp(&db)
            })
            .expect("a disc near the hint");
        let d = (best[0] - m.pixel[0]).hypot(best[1] - m.pixel[1]);
        worst = worst.max(d);
        assert!(d < 0.6, "marker at {:?}: disc seen {d:.2} px away", m.track);
    }
    assert!(worst > 0.0);
}

#[test]
fn frames_are_deterministic() {
    let scene = SceneConfig::default();
    let t = track();
    let a = AltCam::new(&scene, &t).unwrap().render_frame(7).unwrap();
    let b = AltCam::new(&scene, &t).unwrap().render_frame(7).unwrap();
    assert_eq!(a.jpeg, b.jpeg);
    let other = SceneConfig {
        seed: 5,
        ..SceneConfig::default()
    };
    let c = AltCam::new(&other, &t).unwrap().render_frame(7).unwrap();
    assert_ne!(a.jpeg, c.jpeg);
}

#[test]
fn the_drive_is_slower_in_bends_and_follows_the_offset_line() {
    let scene = SceneConfig::default();
    let t = track();
    let cam = AltCam::new(&scene, &t).unwrap();
    let n = cam.default_frame_count();
    let (mut bend, mut straight) = (Vec::new(), Vec::new());
    let mut prev: Option<racecars_altcam::Pose> = None;
    for k in 0..n {
        let p = cam.truth(k);
        let pr = t.project_global(Vec2::new(p.x, p.y));
        assert!(
            (pr.offset - scene.car.lateral_offset_m).abs() < 2e-3,
            "frame {k}: offset {}",
            pr.offset
        );
        if p.curvature.abs() > 2.0 {
            bend.push(p.speed);
            assert!(p.slip.abs() > 0.0);
        } else if p.curvature.abs() < 0.05 {
            straight.push(p.speed);
        }
        if let Some(q) = prev {
            let step = (p.x - q.x).hypot(p.y - q.y);
            let expect = 0.5 * (p.speed + q.speed) / scene.fps;
            assert!((step - expect).abs() < 0.1 * expect + 1e-4, "frame {k}");
        }
        prev = Some(p);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(!bend.is_empty() && !straight.is_empty());
    assert!(mean(&bend) < 0.8 * mean(&straight));
    assert!(straight.iter().cloned().fold(0.0, f64::max) <= scene.car.max_speed_mps + 1e-9);
}

#[test]
fn scene_keys_default_and_unknown_keys_are_errors() {
    assert_eq!(
        SceneConfig::from_toml_str("").unwrap(),
        SceneConfig::default()
    );
    assert!(SceneConfig::from_toml_str("bogus = 1").is_err());
    assert!(SceneConfig::from_toml_str("[car]\ncolour = [1, 2, 3]").is_err());
    let e = SceneConfig::from_toml_str("[car]\nlength_m = -1.0").unwrap_err();
    assert!(e.to_string().contains("car.length_m"), "{e}");
    let s =
        SceneConfig::from_toml_str("[distractors]\nstill_object = true\n[camera]\ntilt_deg = 6.0")
            .unwrap();
    assert!(s.distractors.still_object);
    assert_eq!(s.camera.tilt_deg, 6.0);
}

#[test]
fn distractors_have_the_car_colour_where_they_are_said_to_be() {
    let scene = SceneConfig::from_toml_str("[distractors]\nstill_object = true").unwrap();
    let t = track();
    let cam = AltCam::new(&scene, &t).unwrap();
    let paint = bgr_to_hsv(scene.car.colour_bgr).unwrap();
    let f = cam.render_frame(0).unwrap();
    let kinds: Vec<DistractorKind> = cam.distractors().iter().map(|d| d.kind).collect();
    assert!(kinds.contains(&DistractorKind::MarginStrip));
    assert!(kinds.contains(&DistractorKind::MarginDisc));
    assert!(kinds.contains(&DistractorKind::StillObject));
    assert_eq!(
        kinds
            .iter()
            .filter(|k| **k == DistractorKind::TableDisc)
            .count(),
        scene.distractors.table_discs as usize
    );
    for d in cam.distractors() {
        let z = if d.kind == DistractorKind::StillObject {
            scene.car.roof_height_m
        } else {
            0.0
        };
        let px = cam.camera().project([d.centre[0], d.centre[1], z]).unwrap();
        let hsv = hsv_at(&f.image, px);
        assert!(is_paint(hsv, paint), "{d:?}: HSV {hsv:?}");
        let pr = t.project_global(Vec2::new(d.centre[0], d.centre[1]));
        let (wr, wl) = (t.width_right(pr.s), t.width_left(pr.s));
        let outside = if pr.offset >= 0.0 {
            pr.offset - wr
        } else {
            -pr.offset - wl
        };
        match d.kind {
            // Part of it within 5 cm of the border, part beyond.
            DistractorKind::MarginStrip | DistractorKind::MarginDisc => {
                let half = 0.5 * d.size[1];
                assert!(
                    outside - half < 0.05 && outside + half > 0.05,
                    "{d:?}: {outside}"
                );
                assert!(outside - half > 0.0, "{d:?} is off the asphalt");
            }
            DistractorKind::TableDisc => assert!(outside > 0.5 * d.size[0], "{d:?}"),
            DistractorKind::StillObject => {
                assert!(outside < -0.5 * d.size[1], "{d:?} on the track: {outside}")
            }
        }
    }
    // The still object stands beside the car's start, not under it.
    let still = cam
        .distractors()
        .iter()
        .find(|d| d.kind == DistractorKind::StillObject)
        .unwrap();
    let p0 = cam.truth(0);
    let gap = (still.centre[0] - p0.x).hypot(still.centre[1] - p0.y);
    assert!(gap > scene.car.width_m && gap < 0.4, "{gap}");
}

#[test]
fn the_shipped_scene_files_parse() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes");
    let default = SceneConfig::from_file(&PathBuf::from(dir).join("default.toml")).unwrap();
    assert_eq!(
        default,
        SceneConfig::default(),
        "scenes/default.toml is the defaults"
    );
    let hard = SceneConfig::from_file(&PathBuf::from(dir).join("hard.toml")).unwrap();
    assert!(hard.distractors.still_object && hard.jpeg_quality < default.jpeg_quality);
}
