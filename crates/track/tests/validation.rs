//! Malformed files give errors that name the file and the row (1-based line
//! in the file); tracks that fold or overlap are rejected; borders that only
//! touch are warnings.

mod common;

use common::{circle, csv_of, parametric};
use racecars_track::{
    Locator, Side, Track, TrackError, TrackWarning, Vec2, parse_orca_json, parse_tum_csv,
    write_tum_csv,
};

const HEADER: &str = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n";

/// A valid square-ish loop of 8 points (1 m apart), as CSV rows.
fn rows() -> Vec<String> {
    let pts = [
        (0.0, 0.0),
        (1.0, 0.0),
        (2.0, 0.3),
        (2.5, 1.0),
        (2.0, 1.7),
        (1.0, 2.0),
        (0.0, 2.0),
        (-0.6, 1.0),
    ];
    pts.iter()
        .map(|(x, y)| format!("{x},{y},0.2,0.2"))
        .collect()
}

/// CSV text with the header and the rows, after applying `edit` to the rows.
fn csv(edit: impl FnOnce(&mut Vec<String>)) -> String {
    let mut r = rows();
    edit(&mut r);
    let mut s = HEADER.to_string();
    for row in r {
        s += &row;
        s.push('\n');
    }
    s
}

fn build_csv(text: &str) -> Result<racecars_track::LoadedTrack, TrackError> {
    Track::from_tum_csv(text, "test.csv")
}

/// The message names the file and the line.
fn names(err: &TrackError, line: usize) {
    let msg = err.to_string();
    assert!(msg.contains("test.csv"), "{msg}");
    assert!(msg.contains(&format!("line {line}")), "{msg}");
}

#[test]
fn the_valid_base_case_loads() {
    let loaded = build_csv(&csv(|_| {})).expect("valid");
    assert!(loaded.track.length() > 7.0);
}

#[test]
fn too_few_points() {
    let err = build_csv(&csv(|r| r.truncate(3))).unwrap_err();
    assert_eq!(
        err,
        TrackError::TooFewPoints {
            file: "test.csv".into(),
            count: 3
        }
    );
    assert!(err.to_string().contains("test.csv"));
}

#[test]
fn a_field_that_is_not_a_number_names_line_and_column() {
    // Row 3 of the data is line 4 of the file (the header is line 1).
    let err = build_csv(&csv(|r| r[2] = "2.0,abc,0.2,0.2".into())).unwrap_err();
    match &err {
        TrackError::NotANumber {
            line, column, text, ..
        } => {
            assert_eq!((*line, *column, text.as_str()), (4, 2, "abc"));
        }
        other => panic!("{other:?}"),
    }
    names(&err, 4);
    // NaN and infinity parse as floats but are not finite numbers.
    let err = build_csv(&csv(|r| r[5] = "1.0,NaN,0.2,0.2".into())).unwrap_err();
    assert!(
        matches!(err, TrackError::NotANumber { line: 7, .. }),
        "{err:?}"
    );
    let err = build_csv(&csv(|r| r[0] = "inf,0,0.2,0.2".into())).unwrap_err();
    assert!(
        matches!(err, TrackError::NotANumber { line: 2, .. }),
        "{err:?}"
    );
}

#[test]
fn a_wrong_column_count_names_the_line() {
    let err = build_csv(&csv(|r| r[4] = "2.0,1.7,0.2".into())).unwrap_err();
    assert!(
        matches!(
            err,
            TrackError::ColumnCount {
                line: 6,
                found: 3,
                ..
            }
        ),
        "{err:?}"
    );
    names(&err, 6);
    // A first row with 2 or 6 columns fits none of the accepted forms.
    let err = build_csv(&csv(|r| r[0] = "0,0".into())).unwrap_err();
    assert!(matches!(
        err,
        TrackError::ColumnCount {
            line: 2,
            found: 2,
            ..
        }
    ));
    let err = build_csv(&csv(|r| r[0] = "0,0,0,0,0,0".into())).unwrap_err();
    assert!(matches!(
        err,
        TrackError::ColumnCount {
            line: 2,
            found: 6,
            ..
        }
    ));
}

#[test]
fn zero_and_negative_widths_name_the_line_and_side() {
    let err = build_csv(&csv(|r| r[1] = "1.0,0.0,0.0,0.2".into())).unwrap_err();
    assert!(
        matches!(
            err,
            TrackError::NonPositiveWidth {
                at: Locator::Line(3),
                side: Side::Right,
                ..
            }
        ),
        "{err:?}"
    );
    names(&err, 3);
    let err = build_csv(&csv(|r| r[6] = "0.0,2.0,0.2,-0.1".into())).unwrap_err();
    assert!(
        matches!(
            err,
            TrackError::NonPositiveWidth {
                at: Locator::Line(8),
                side: Side::Left,
                ..
            }
        ),
        "{err:?}"
    );
    // 3-column form: a zero total width.
    let three = "0,0,0.4\n1,0,0.4\n2,1,0\n1,2,0.4\n0,1,0.4\n";
    let err = build_csv(three).unwrap_err();
    assert!(matches!(
        err,
        TrackError::NonPositiveWidth {
            at: Locator::Line(3),
            ..
        }
    ));
}

#[test]
fn repeated_consecutive_points_name_both_lines() {
    let err = build_csv(&csv(|r| {
        let dup = r[3].clone();
        r.insert(4, dup);
    }))
    .unwrap_err();
    assert_eq!(
        err,
        TrackError::RepeatedPoint {
            file: "test.csv".into(),
            at: Locator::Line(6),
            previous: Locator::Line(5),
        }
    );
    names(&err, 6);
}

#[test]
fn comments_blank_lines_and_the_line_numbers_they_take() {
    // Blank and comment lines still count: the bad value is on line 7.
    let mut text = String::from("# a comment\n\n");
    text += HEADER;
    for (i, row) in rows().iter().enumerate() {
        if i == 2 {
            text += "  # another comment\n";
            text += "0,0,x,0.2\n";
        }
        text += row;
        text.push('\n');
    }
    let err = build_csv(&text).unwrap_err();
    assert!(
        matches!(
            err,
            TrackError::NotANumber {
                line: 7,
                column: 3,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn a_repeated_closing_point_is_dropped_with_a_warning() {
    let text = csv(|r| {
        let first = r[0].clone();
        r.push(first);
    });
    let loaded = build_csv(&text).expect("loads");
    assert_eq!(loaded.track.data_points(), 8);
    assert!(
        loaded
            .warnings
            .contains(&TrackWarning::ClosingPointDropped {
                at: Locator::Line(10)
            })
    );
}

#[test]
fn three_and_five_column_forms_are_accepted() {
    let four = parse_tum_csv(&csv(|_| {}), "four.csv").expect("4 columns");
    let three = csv(|r| {
        for row in r.iter_mut() {
            *row = row.replacen(",0.2,0.2", ",0.4", 1);
        }
    });
    let five = csv(|r| {
        for row in r.iter_mut() {
            let f: Vec<&str> = row.split(',').collect();
            *row = format!("{}, {} ,7.5,{},{}", f[0], f[1], f[2], f[3]);
        }
    });
    for text in [three, five] {
        let d = parse_tum_csv(&text, "x.csv").expect("parses");
        assert_eq!(d.points, four.points);
        assert_eq!(d.width_right, four.width_right);
        assert_eq!(d.width_left, four.width_left);
    }
}

#[test]
fn writing_and_reading_back_keeps_the_data() {
    let data = circle(0.8, 40, 0.15, 0.25);
    let text = write_tum_csv(&data);
    assert!(text.starts_with(HEADER));
    let back = parse_tum_csv(&text, "back.csv").expect("parses");
    assert_eq!(back.len(), data.len());
    for i in 0..data.len() {
        // 6 decimals: half a micrometre of rounding.
        assert!((back.points[i] - data.points[i]).norm() < 1e-6);
        assert!((back.width_right[i] - 0.15).abs() < 1e-6);
        assert!((back.width_left[i] - 0.25).abs() < 1e-6);
    }
    // A resampled track written out loads again with the same length.
    let track = common::build(data).track;
    let again = Track::from_tum_csv(&write_tum_csv(&track.to_data(0.05)), "again.csv")
        .expect("loads")
        .track;
    // Resampling at 5 cm of a 5 m loop: a cubic through points of a cubic,
    // plus 1 um of rounding.
    assert!((again.length() - track.length()).abs() < 1e-5);
}

#[test]
fn a_border_that_folds_is_an_error_naming_the_row() {
    // A circle of radius 0.5 m with 0.6 m on the inside (left, ccw): |kappa|
    // w = 1.2, beyond what smoothing within 5 % of the width can fix.
    let text = csv_of(&circle(0.5, 40, 0.1, 0.6));
    let err = build_csv(&text).unwrap_err();
    match &err {
        TrackError::BorderFolds {
            side, ratio, at, ..
        } => {
            assert_eq!(*side, Side::Left);
            assert!((*ratio - 1.2).abs() < 0.01, "{ratio}");
            assert!(matches!(at, Locator::Line(l) if (2..=41).contains(l)));
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("test.csv, line "), "{err}");
}

#[test]
fn a_border_that_only_touches_is_a_warning() {
    // Ellipse 2 m x 1 m: radius 0.5 m at both ends of the major axis; with
    // 0.5 m on the inside (left, ccw) |kappa| w = 1 exactly there: the left
    // border shrinks to a point at each end.
    let ellipse = |w_left: f64| {
        parametric("ellipse.csv", 200, 0.1, w_left, |t| {
            Vec2::new(2.0 * t.cos(), t.sin())
        })
    };
    let loaded = Track::from_data(ellipse(0.5)).expect("touching is allowed");
    let l = loaded.track.length();
    let touching: Vec<_> = loaded
        .warnings
        .iter()
        .filter_map(|w| match w {
            TrackWarning::BorderTouches { side, ratio, s, .. } => Some((*side, *ratio, *s)),
            _ => None,
        })
        .collect();
    assert_eq!(touching.len(), 2, "{:?}", loaded.warnings);
    for (side, ratio, s) in &touching {
        assert_eq!(*side, Side::Left);
        // The spline's curvature is within 0.2 % of 2 at the ends (see the
        // geometry tests).
        assert!((ratio - 1.0).abs() < 3e-3, "{ratio}");
        // At s = 0 (across the start line) and s = L/2.
        let d = loaded.track.delta_s(0.0, *s).abs();
        assert!(d < 0.01 || (d - 0.5 * l).abs() < 0.01, "{s}");
    }
    let msg = loaded.warnings[0].to_string();
    assert!(msg.contains("left border touches"), "{msg}");
    // Well clear of touching: no warning.
    let loaded = Track::from_data(ellipse(0.3)).expect("fine");
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
}

#[test]
fn a_figure_eight_is_rejected() {
    // Lemniscate of Gerono: the centre line crosses itself at the origin,
    // half a lap apart in s.
    let data = parametric("eight.csv", 120, 0.1, 0.1, |t| {
        Vec2::new(2.0 * t.sin(), (2.0 * t).sin())
    });
    let half = 0.5 * common::polyline_length(&data);
    let err = Track::from_data(data).unwrap_err();
    match &err {
        TrackError::Overlap { s_a, s_b, .. } => {
            // Border pieces crossing near the centre's crossing (s = 0 and
            // L/2): within a few widths of half a lap apart.
            let gap = (s_b - s_a).abs();
            let gap = gap.min(2.0 * half - gap);
            assert!((gap - half).abs() < 0.5, "{err}");
        }
        other => panic!("expected an overlap, got {other:?}"),
    }
    assert!(err.to_string().contains("eight.csv"), "{err}");
}

#[test]
fn two_parts_of_the_corridor_on_top_of_each_other_are_rejected() {
    // A peanut: two lobes joined by a waist where the centre lines pass
    // 0.8 m apart, with 0.5 m on each side: the inner borders overlap by
    // 0.2 m although the centre line never crosses and no border folds.
    let data = parametric("peanut.csv", 240, 0.5, 0.5, |t| {
        Vec2::new(3.0 * t.cos(), t.sin() * (0.4 + 1.2 * t.cos() * t.cos()))
    });
    let err = Track::from_data(data).unwrap_err();
    assert!(matches!(err, TrackError::Overlap { .. }), "{err:?}");
    // The same shape, narrow enough, is a valid track.
    let data = parametric("peanut.csv", 240, 0.3, 0.3, |t| {
        Vec2::new(3.0 * t.cos(), t.sin() * (0.4 + 1.2 * t.cos() * t.cos()))
    });
    Track::from_data(data).expect("0.6 m wide fits through the 0.8 m waist");
}

#[test]
fn orca_json_errors_name_the_key_or_the_point() {
    let ok = r#"{"X":[0,1,1,0],"Y":[0,0,1,1],
        "X_i":[0.1,0.9,0.9,0.1],"Y_i":[0.1,0.1,0.9,0.9],
        "X_o":[-0.1,1.1,1.1,-0.1],"Y_o":[-0.1,-0.1,1.1,1.1]}"#;
    let d = parse_orca_json(ok, "t.json").expect("valid");
    // Counter-clockwise square: the inner border is on the left.
    assert!(
        d.width_left
            .iter()
            .all(|w| (w - 0.1 * 2f64.sqrt()).abs() < 1e-12)
    );
    // Swapping the arrays' names changes nothing: sides come from geometry.
    let swapped = ok
        .replace("X_i", "TMP")
        .replace("X_o", "X_i")
        .replace("TMP", "X_o")
        .replace("Y_i", "TMP")
        .replace("Y_o", "Y_i")
        .replace("TMP", "Y_o");
    let s = parse_orca_json(&swapped, "t.json").expect("valid");
    assert_eq!(s.width_left, d.width_left);
    assert_eq!(s.width_right, d.width_right);

    let missing = ok.replace("\"Y_o\"", "\"Z\"");
    let err = parse_orca_json(&missing, "t.json").unwrap_err();
    assert!(
        err.to_string().contains("Y_o") && err.to_string().contains("t.json"),
        "{err}"
    );
    let short = ok.replace("\"X_o\":[-0.1,1.1,1.1,-0.1]", "\"X_o\":[-0.1,1.1,1.1]");
    let err = parse_orca_json(&short, "t.json").unwrap_err();
    assert!(err.to_string().contains("X_o"), "{err}");
    // Point 2's outer border on the inside.
    let crossed = ok
        .replace("\"X_o\":[-0.1,1.1,1.1,-0.1]", "\"X_o\":[-0.1,1.1,0.8,-0.1]")
        .replace("\"Y_o\":[-0.1,-0.1,1.1,1.1]", "\"Y_o\":[-0.1,-0.1,0.8,1.1]");
    let err = parse_orca_json(&crossed, "t.json").unwrap_err();
    assert!(
        matches!(
            err,
            TrackError::BorderSide {
                at: Locator::Index(2),
                array: "X_o",
                ..
            }
        ),
        "{err:?}"
    );
    let err = parse_orca_json("{not json", "t.json").unwrap_err();
    assert!(matches!(err, TrackError::Json { .. }) && err.to_string().contains("line 1"));
}

#[test]
fn files_are_read_by_extension_and_missing_files_are_errors() {
    let err = racecars_track::from_file("/nonexistent/track.csv").unwrap_err();
    assert!(matches!(err, TrackError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/track.csv"));
    let err = racecars_track::from_file("track.txt").unwrap_err();
    assert!(matches!(err, TrackError::UnknownFormat { .. }));
}

/// Found by fuzzing (issue 13): one point of the default track moved 8 000 km away (a digit
/// too many) made the track 1.6 × 10^10 m long, and the overlap check asked for 10^12 border
/// samples at its usual spacing: an allocation of terabytes, and an abort. The check now
/// samples at most 200 000 points a border, so the file is loaded or refused in bounded memory.
#[test]
fn a_point_thousands_of_km_away_does_not_exhaust_memory() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/tracks/default.csv"
    );
    let text = std::fs::read_to_string(path).expect("default track");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let row = lines
        .iter()
        .position(|l| l.starts_with("2.123970,"))
        .expect("the row the fuzzer changed");
    lines[row] = "2.123970,8000000000,0.190000,0.190000".into();
    match Track::from_tum_csv(&lines.join("\n"), "far.csv") {
        Ok(t) => assert!(t.track.length() > 1e9),
        Err(e) => assert!(e.to_string().contains("far.csv"), "{e}"),
    }
}
