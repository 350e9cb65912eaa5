//! Every shipped track and the four TUM/ORCA anchor tracks load with the
//! right length and direction; the ORCA track needs smoothing and touches.

mod common;

use common::{anchors_orca, anchors_tracks, config_tracks, load, polyline_length};
use racecars_track::{
    Direction, SmoothingMode, Track, TrackError, TrackOptions, TrackWarning, read_track_data,
};

/// The spline is longer than the polyline through its points (it bulges
/// between them) by a fraction of a percent at these spacings: measured
/// +0.011 % Spielberg, +0.025 % Norisring, +0.0085 % Monza, +0.032 % ORCA.
/// The README figures are polyline lengths rounded to 1 m (0.01 m for ORCA),
/// so the spline length must agree to 0.1 %.
const LENGTH_TOLERANCE: f64 = 1e-3;

#[test]
fn anchor_tracks_have_the_published_length_and_direction() {
    let dir = anchors_tracks();
    // tests/data/peers/README.md: length and direction from the shoelace sign.
    let cases = [
        ("tumftm_Spielberg.csv", 864, 4315.0, Direction::Clockwise),
        (
            "tumftm_Norisring.csv",
            460,
            2296.0,
            Direction::CounterClockwise,
        ),
        ("tumftm_Monza.csv", 1159, 5790.0, Direction::Clockwise),
        (
            "liniger_orca_1to43.csv",
            489,
            17.84,
            Direction::CounterClockwise,
        ),
    ];
    for (file, points, length, direction) in cases {
        let path = dir.join(file);
        let loaded = load(&path);
        let t = &loaded.track;
        let rel = (t.length() - length).abs() / length;
        assert!(
            rel < LENGTH_TOLERANCE,
            "{file}: length {} vs {length} ({:.4} %)",
            t.length(),
            100.0 * rel
        );
        // The spline through the points is a little longer than the polyline.
        let data = read_track_data(&path).expect("readable");
        let poly = polyline_length(&data);
        assert!(
            t.length() > poly && t.length() < poly * (1.0 + LENGTH_TOLERANCE),
            "{file}: spline {} vs polyline {poly}",
            t.length()
        );
        assert_eq!(t.direction(), direction, "{file}");
        assert_eq!(t.summary().points, points, "{file}");
        assert_eq!(t.data_points(), points, "{file}");
        // s is the arc length: the drift inside a segment stays below 0.1 mm
        // even on 5 m spacing (measured 2e-4 m before splitting segments,
        // below 6e-5 m after).
        assert!(
            t.arc_length_accuracy().max_error < 1e-4,
            "{file}: {:?}",
            t.arc_length_accuracy()
        );
    }
}

#[test]
fn full_size_tracks_load_without_smoothing() {
    let dir = anchors_tracks();
    for file in [
        "tumftm_Spielberg.csv",
        "tumftm_Norisring.csv",
        "tumftm_Monza.csv",
    ] {
        let loaded = load(&dir.join(file));
        let m = loaded.track.smoothing();
        // The TUM centre lines are already smooth: the spline interpolates.
        assert_eq!(m.smoothing_length, 0.0, "{file}");
        assert_eq!(m.max_displacement, 0.0, "{file}");
        // Full-size widths (TUM README: total 7.5-21 m).
        let s = loaded.track.summary();
        assert!(s.width_min > 7.0 && s.width_max < 22.0, "{file}: {s:?}");
        assert!(s.min_radius > 5.0, "{file}: {s:?}");
    }
}

#[test]
fn orca_track_loads_smoothed_with_touching_borders_and_no_error() {
    let orca = config_tracks().join("orca.csv");
    let loaded = load(&orca);
    let t = &loaded.track;
    let m = t.smoothing();
    // The interpolating spline folds (|kappa| w about 1.5, radius 0.12 m at a
    // 0.185 m half-width) ...
    assert!(m.ratio_interpolating > 1.3, "{m:?}");
    // ... the kept centre line does not (at most the fold tolerance) ...
    assert!(m.ratio_final <= TrackOptions::default().fold_ratio, "{m:?}");
    // ... and it moved by less than a millimetre (measured 0.49 mm max,
    // 0.006 mm mean): the smoothing is local.
    assert!(m.smoothing_length > 0.0);
    assert!(m.max_displacement < 1e-3, "{m:?}");
    assert!(m.mean_displacement < 1e-4, "{m:?}");
    let touching = loaded
        .warnings
        .iter()
        .filter(|w| matches!(w, TrackWarning::BorderTouches { .. }))
        .count();
    assert!(touching >= 4, "{:?}", loaded.warnings);
    assert!(
        loaded
            .warnings
            .iter()
            .any(|w| matches!(w, TrackWarning::CentreLineSmoothed { .. }))
    );
    // The hairpins' centre radius is about the half-width (0.185 m).
    let s = t.summary();
    assert!(s.min_radius > 0.15 && s.min_radius < 0.19, "{s:?}");
    assert!((s.width_min - 0.37).abs() < 1e-3 && (s.width_max - 0.3704).abs() < 1e-3);
}

#[test]
fn orca_track_without_smoothing_is_rejected_as_folding() {
    let data = read_track_data(config_tracks().join("orca.csv")).expect("readable");
    let options = TrackOptions {
        smoothing: SmoothingMode::Off,
        ..TrackOptions::default()
    };
    match Track::build(data, &options) {
        Err(TrackError::BorderFolds { ratio, radius, .. }) => {
            assert!(ratio > 1.3 && radius < 0.14, "{ratio} {radius}");
        }
        other => panic!("expected a fold, got {other:?}"),
    }
}

#[test]
fn orca_json_import_matches_the_converted_csv() {
    let dir = anchors_orca();
    let json = read_track_data(dir.join("track.json")).expect("json");
    let csv = read_track_data(anchors_tracks().join("liniger_orca_1to43.csv")).expect("csv");
    assert_eq!(json.len(), 489);
    assert_eq!(json.len(), csv.len());
    for i in 0..json.len() {
        // The CSV has 6 decimals.
        assert!((json.points[i] - csv.points[i]).norm() < 1e-6, "point {i}");
        assert!(
            (json.width_left[i] - csv.width_left[i]).abs() < 1e-6,
            "left {i}"
        );
        assert!(
            (json.width_right[i] - csv.width_right[i]).abs() < 1e-6,
            "right {i}"
        );
    }
}

#[test]
fn every_config_track_loads() {
    let mut count = 0;
    for entry in std::fs::read_dir(config_tracks()).expect("configs/tracks") {
        let path = entry.expect("entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("csv") {
            continue;
        }
        let loaded = load(&path);
        assert!(loaded.track.length() > 1.0, "{}", path.display());
        count += 1;
    }
    assert!(count >= 2, "default.csv and orca.csv at least");
}

#[test]
fn shipped_orca_csv_is_the_anchor_byte_for_byte() {
    let ours = std::fs::read(config_tracks().join("orca.csv")).expect("orca.csv");
    let anchor = std::fs::read(anchors_tracks().join("liniger_orca_1to43.csv")).expect("anchor");
    assert_eq!(ours, anchor);
}

#[test]
fn default_track_meets_its_design() {
    let loaded = load(&config_tracks().join("default.csv"));
    let t = &loaded.track;
    let s = t.summary();
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    // Centre line 8.5-9.5 m for a racing line of about 8 m.
    assert!(s.length > 8.5 && s.length < 9.5, "{s:?}");
    assert_eq!(s.direction, Direction::CounterClockwise);
    assert!(s.width_min >= 0.35 && s.width_max <= 0.40, "{s:?}");
    // Centre radius >= 0.3 m (designed 0.42 m; the spline dips by < 1 %).
    assert!(s.min_radius >= 0.3, "{s:?}");
    // Inner border radius above the kinematic minimum of the 1:43 car:
    // L / tan(0.4) + half the car width = 0.06 / 0.4228 + 0.025 = 0.167 m.
    let kinematic = 0.06 / 0.4_f64.tan() + 0.025;
    for sample in t.samples(0.005) {
        let k = sample.curvature;
        if k.abs() < 1e-9 {
            continue;
        }
        let inner = if k > 0.0 {
            sample.width_left
        } else {
            sample.width_right
        };
        let inner_radius = 1.0 / k.abs() - inner;
        assert!(
            inner_radius > kinematic + 0.03,
            "s = {}: inner radius {inner_radius}",
            sample.s
        );
    }
    // No smoothing needed: the script builds it from clothoids.
    assert_eq!(t.smoothing().max_displacement, 0.0);
    // Spacing ~2.5 cm.
    let spacing = s.length / s.points as f64;
    assert!((spacing - 0.025).abs() < 0.002, "{spacing}");
}

/// Distance from p to the closed polyline.
fn distance_to_polyline(p: racecars_track::Vec2, poly: &[racecars_track::Vec2]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            (a + t * ab - p).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn smoothed_orca_borders_stay_on_the_data_borders() {
    let dir = anchors_orca();
    let text = std::fs::read_to_string(dir.join("track.json")).expect("track.json");
    let json: serde_json::Value = serde_json::from_str(&text).expect("json");
    let array = |key: &str| -> Vec<f64> {
        json[key]
            .as_array()
            .expect("array")
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect()
    };
    let polyline = |x: &str, y: &str| -> Vec<racecars_track::Vec2> {
        array(x)
            .into_iter()
            .zip(array(y))
            .map(|(x, y)| racecars_track::Vec2::new(x, y))
            .collect()
    };
    let inner = polyline("X_i", "Y_i");
    let outer = polyline("X_o", "Y_o");
    let t = load(&config_tracks().join("orca.csv")).track;
    let (mut worst, mut sum, mut count) = (0.0_f64, 0.0, 0);
    for sample in t.samples(0.005) {
        for d in [
            distance_to_polyline(sample.border_left(), &inner),
            distance_to_polyline(sample.border_right(), &outer),
        ] {
            worst = worst.max(d);
            sum += d;
            count += 1;
        }
    }
    let mean = sum / count as f64;
    eprintln!(
        "ORCA borders vs raw/track.json: max {:.2} mm, mean {:.3} mm",
        worst * 1e3,
        mean * 1e3
    );
    // The TUM form puts the widths along the spline normal, while the JSON
    // pairs the border points along a direction up to 8.7 deg away at tight
    // corners (tests/data/peers/README.md: up to 3 mm difference). Measured: max
    // 3.4 mm, mean 0.32 mm, the same with and without smoothing. So the
    // smoothing keeps the borders where the data has them to the accuracy
    // of the format itself.
    assert!(worst < 4e-3, "{worst}");
    assert!(mean < 5e-4, "{mean}");
}
