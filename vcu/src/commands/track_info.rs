//! `vcu track-info --track FILE [--json]`: load a track (TUM CSV or ORCA
//! JSON), check it, print its figures and the verdict.
//!
//! A file that cannot be read or parsed exits non-zero with the error (file
//! and row) on stderr and nothing on stdout. A file that parses but does not
//! make a valid track (a border that folds, a corridor that overlaps itself,
//! too few or repeated points) prints the report with `valid: false` and the
//! error, and also exits non-zero with the error on stderr.

use std::io::Write;
use std::path::PathBuf;

use racecars_track::{LoadedTrack, Track, TrackData, TrackOptions, read_track_data};
use serde::Serialize;

/// Arguments of `vcu track-info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Track file: `.csv` (TUM racetrack-database) or `.json` (ORCA layout).
    #[arg(long, value_name = "FILE")]
    pub track: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The report, as printed with `--json`. Figures a rejected track does not
/// have are null.
#[derive(Debug, Serialize)]
struct Report {
    file: String,
    valid: bool,
    error: Option<String>,
    points: usize,
    length_m: Option<f64>,
    /// Closed polyline through the data points.
    polyline_length_m: f64,
    min_radius_m: Option<f64>,
    min_radius_s_m: Option<f64>,
    width_min_m: f64,
    width_max_m: f64,
    /// "cw" or "ccw" (shoelace sign of the data points).
    direction: &'static str,
    signed_area_m2: f64,
    worst_fold_ratio: Option<f64>,
    smoothing: Option<Smoothing>,
    arc_length_max_error_m: Option<f64>,
    warnings: Vec<String>,
}

#[derive(Debug, Serialize)]
struct Smoothing {
    smoothing_length_m: f64,
    points_smoothed: usize,
    max_displacement_m: f64,
    mean_displacement_m: f64,
}

/// Figures of the raw data (available even when the track is rejected).
fn data_figures(data: &TrackData) -> (f64, f64, f64, f64) {
    let n = data.len();
    let mut length = 0.0;
    let mut area2 = 0.0;
    for i in 0..n {
        let (a, b) = (data.points[i], data.points[(i + 1) % n]);
        length += (b - a).norm();
        area2 += a.x * b.y - a.y * b.x;
    }
    let widths = data
        .width_right
        .iter()
        .zip(&data.width_left)
        .map(|(r, l)| r + l);
    let min = widths.clone().fold(f64::INFINITY, f64::min);
    let max = widths.fold(f64::NEG_INFINITY, f64::max);
    (length, 0.5 * area2, min, max)
}

fn report(data: &TrackData, built: &Result<LoadedTrack, racecars_track::TrackError>) -> Report {
    let (polyline, area, width_min, width_max) = data_figures(data);
    let mut r = Report {
        file: data.name.clone(),
        valid: built.is_ok(),
        error: built.as_ref().err().map(ToString::to_string),
        points: data.len(),
        length_m: None,
        polyline_length_m: polyline,
        min_radius_m: None,
        min_radius_s_m: None,
        width_min_m: width_min,
        width_max_m: width_max,
        direction: if area >= 0.0 { "ccw" } else { "cw" },
        signed_area_m2: area,
        worst_fold_ratio: None,
        smoothing: None,
        arc_length_max_error_m: None,
        warnings: Vec::new(),
    };
    if let Ok(loaded) = built {
        let t = &loaded.track;
        let s = t.summary();
        let m = t.smoothing();
        r.points = s.points;
        r.length_m = Some(s.length);
        r.min_radius_m = Some(s.min_radius);
        r.min_radius_s_m = Some(s.s_min_radius);
        r.width_min_m = s.width_min;
        r.width_max_m = s.width_max;
        r.direction = s.direction.short();
        r.signed_area_m2 = s.signed_area;
        r.worst_fold_ratio = Some(s.worst_fold_ratio);
        r.smoothing = Some(Smoothing {
            smoothing_length_m: m.smoothing_length,
            points_smoothed: m.smoothed_points,
            max_displacement_m: m.max_displacement,
            mean_displacement_m: m.mean_displacement,
        });
        r.arc_length_max_error_m = Some(t.arc_length_accuracy().max_error);
        r.warnings = loaded.warnings.iter().map(ToString::to_string).collect();
    }
    r
}

fn write_table(r: &Report, out: &mut impl Write) -> std::io::Result<()> {
    let opt = |v: Option<f64>, digits: usize| match v {
        Some(v) => format!("{v:.digits$} m"),
        None => "-".into(),
    };
    writeln!(out, "track        {}", r.file)?;
    writeln!(out, "points       {}", r.points)?;
    writeln!(
        out,
        "length       {} (polyline {:.4} m)",
        opt(r.length_m, 4),
        r.polyline_length_m
    )?;
    match (r.min_radius_m, r.min_radius_s_m) {
        (Some(radius), Some(s)) => writeln!(out, "min radius   {radius:.4} m at s = {s:.3} m")?,
        _ => writeln!(out, "min radius   -")?,
    }
    writeln!(
        out,
        "width        {:.4} .. {:.4} m",
        r.width_min_m, r.width_max_m
    )?;
    writeln!(
        out,
        "direction    {}",
        if r.direction == "ccw" {
            "counter-clockwise"
        } else {
            "clockwise"
        }
    )?;
    if let Some(m) = &r.smoothing {
        if m.points_smoothed > 0 {
            writeln!(
                out,
                "smoothing    {} points, length {:.4} m, moved max {:.3} mm, mean {:.4} mm",
                m.points_smoothed,
                m.smoothing_length_m,
                m.max_displacement_m * 1e3,
                m.mean_displacement_m * 1e3
            )?;
        } else {
            writeln!(out, "smoothing    none")?;
        }
    }
    match &r.error {
        None => writeln!(out, "valid        yes ({} warnings)", r.warnings.len())?,
        Some(e) => writeln!(out, "valid        no: {e}")?,
    }
    for w in &r.warnings {
        writeln!(out, "  warning: {w}")?;
    }
    Ok(())
}

/// Runs `vcu track-info`, printing to `out`.
pub fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    // Parse errors (missing file, bad row) carry the file and row.
    let data = read_track_data(&args.track)?;
    let built = Track::build(data.clone(), &TrackOptions::default());
    let r = report(&data, &built);
    if args.json {
        crate::output::print_json(out, &r)?;
    } else {
        write_table(&r, out)?;
    }
    out.flush()?;
    built.map(|_| ()).map_err(anyhow::Error::from)
}
