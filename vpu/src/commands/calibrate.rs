//! `vpu calibrate`: the pixel -> track calibration from at least 4 markers, stored as TOML
//! (the file `vpu run`'s `calibration` key names).
//!
//! The markers file lists each marker's track position and its pixel:
//! ```toml
//! # optional: the lens (principal point and focal length from the camera's data sheet);
//! # with 6 or more markers the radial distortion k1 is then estimated too
//! focal_px = 1480.0
//! principal = [639.5, 511.5]
//! # optional: the camera's centre in track metres, for the roof-height parallax correction
//! camera_position_m = [1.0, 0.4, 2.0]
//! [[markers]]
//! track = [0.0, 0.0]
//! pixel = [412.3, 655.0]   # exact, or with --image a hint (a click) within --search-px
//! ```
//! With `--image FILE` each marker (a bright disc on a darker ground) is looked for near its
//! pixel and refined to the disc's centroid; a marker not found is named. `--synthetic`
//! instead renders the synthetic camera's own marker image and calibrates from it (what
//! `vpu run` does at start-up without a calibration file). The report gives the
//! reprojection error per marker; bad or degenerate markers are named in the error.

use anyhow::{Context, Result, bail};
use clap::Parser;
use opencv::imgcodecs;
use opencv::prelude::*;
use racecars_vision::calibration::{Calibration, CalibrationError, Correspondence, Distortion};
use racecars_vision::markers::{MarkerSpec, calibrate_synthetic, find_markers};
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::PathBuf;

use crate::setup;

/// `vpu calibrate` options.
#[derive(Debug, Parser)]
pub struct Args {
    /// Markers file (see the module docs).
    #[arg(long, required_unless_present = "synthetic")]
    pub markers: Option<PathBuf>,
    /// Calibration image: find each marker near its pixel.
    #[arg(long, requires = "markers")]
    pub image: Option<PathBuf>,
    /// Half side of the search window around each marker's pixel, pixels (with --image).
    #[arg(long, default_value_t = 15)]
    pub search_px: i32,
    /// Calibrate the synthetic camera of this scene file instead ("default" for the defaults).
    #[arg(long, conflicts_with = "markers")]
    pub synthetic: Option<String>,
    /// Track for --synthetic.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Where to write the calibration.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Marker {
    track: [f64; 2],
    pixel: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkersFile {
    focal_px: Option<f64>,
    principal: Option<[f64; 2]>,
    camera_position_m: Option<[f64; 3]>,
    markers: Vec<Marker>,
}

/// What the command reports.
#[derive(Debug, Serialize)]
pub struct Report {
    /// Markers given.
    pub markers: usize,
    /// Markers used (found in the image, or all without one).
    pub used: usize,
    /// Reprojection RMS on the track plane, m.
    pub rms_m: f64,
    /// Largest reprojection error, m.
    pub max_m: f64,
    /// The marker with the largest error (index in the markers file).
    pub worst_marker: usize,
    /// Estimated radial distortion k1 (none without a lens).
    pub k1: Option<f64>,
    /// Per marker: index in the file and error, m.
    pub errors: Vec<(usize, f64)>,
    /// The file written.
    pub out: String,
}

/// Runs the command.
pub fn run(args: &Args) -> Result<()> {
    let (calibration, markers, used_index) = if let Some(scene) = &args.synthetic {
        let track = setup::load_track(&args.track)?;
        let cfg = if scene == "default" {
            SceneConfig::default()
        } else {
            SceneConfig::from_file(std::path::Path::new(scene))?
        };
        let camera = SyntheticCamera::new(&cfg, &track)?;
        let c = calibrate_synthetic(&camera, &track, 3.0)?;
        let n = c.calibration.points.len();
        (c.calibration, c.markers, (0..n).collect::<Vec<_>>())
    } else {
        let path = args.markers.as_ref().context("--markers is required")?;
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {name}"))?;
        let file: MarkersFile =
            toml::from_str(&text).with_context(|| format!("markers file {name}"))?;
        from_markers(args, &name, file)?
    };
    calibration.to_file(&args.out)?;
    let r = calibration.report();
    let report = Report {
        markers,
        used: used_index.len(),
        rms_m: r.rms,
        max_m: r.max,
        worst_marker: used_index.get(r.worst_index).copied().unwrap_or(0),
        k1: calibration.distortion.map(|d| d.k1),
        errors: used_index
            .iter()
            .copied()
            .zip(r.errors.iter().copied())
            .collect(),
        out: args.out.display().to_string(),
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        writeln!(
            out,
            "vpu calibrate: {} of {} markers used -> {}",
            report.used, report.markers, report.out
        )?;
        writeln!(
            out,
            "  reprojection rms {:.2} mm, max {:.2} mm (marker {})",
            report.rms_m * 1e3,
            report.max_m * 1e3,
            report.worst_marker
        )?;
        if let Some(k1) = report.k1 {
            writeln!(out, "  radial distortion k1 {k1:.5}")?;
        }
    }
    Ok(())
}

/// Index-free messages for a calibration error, with the markers' file indices.
fn name_error(e: CalibrationError, index: &[usize], file: &str) -> anyhow::Error {
    let at = |i: usize| index.get(i).copied().unwrap_or(i);
    match e {
        CalibrationError::TooFewPoints { count } => {
            anyhow::anyhow!("{file}: a calibration needs at least 4 markers, {count} usable")
        }
        CalibrationError::NonFinite { index: i, space } => {
            anyhow::anyhow!(
                "{file}: markers[{}].{space}: coordinates are not finite",
                at(i)
            )
        }
        CalibrationError::Duplicate {
            index: i,
            first,
            space,
        } => anyhow::anyhow!(
            "{file}: markers[{}].{space} repeats markers[{}].{space}",
            at(i),
            at(first)
        ),
        CalibrationError::Collinear { indices, space } => anyhow::anyhow!(
            "{file}: markers[{}], markers[{}] and markers[{}] lie on one line ({space}); with 4 markers no three may",
            at(indices[0]),
            at(indices[1]),
            at(indices[2])
        ),
        other => anyhow::anyhow!("{file}: {other}"),
    }
}

fn from_markers(
    args: &Args,
    name: &str,
    file: MarkersFile,
) -> Result<(Calibration, usize, Vec<usize>)> {
    let n = file.markers.len();
    let lens = match (file.focal_px, file.principal) {
        (Some(f), Some(c)) => {
            if !(f.is_finite() && f > 0.0 && c.iter().all(|v| v.is_finite())) {
                bail!("{name}: `focal_px` must be finite and > 0 and `principal` finite");
            }
            Some(Distortion::lens(c, f))
        }
        (None, None) => None,
        _ => bail!("{name}: give both `focal_px` and `principal`, or neither"),
    };
    if let Some(c) = file.camera_position_m
        && !(c.iter().all(|v| v.is_finite()) && c[2] > 0.0)
    {
        bail!("{name}: `camera_position_m` must be finite with z > 0");
    }
    let mut points = Vec::with_capacity(n);
    let mut index = Vec::with_capacity(n);
    if let Some(img_path) = &args.image {
        let img = imgcodecs::imread(img_path.as_os_str(), imgcodecs::IMREAD_COLOR)?;
        if img.empty() {
            bail!("--image {}: not a readable image", img_path.display());
        }
        let hints: Vec<[f64; 2]> = file.markers.iter().map(|m| m.pixel).collect();
        let spec = MarkerSpec {
            search_half_px: args.search_px.max(3),
            min_area_px: 6.0,
            max_area_px: 4.0 * (args.search_px as f64).powi(2),
        };
        let found = find_markers(&img, &hints, &spec)?;
        let missing: Vec<usize> = found
            .iter()
            .enumerate()
            .filter_map(|(i, f)| f.is_none().then_some(i))
            .collect();
        if !missing.is_empty() {
            tracing::warn!(
                "{}: no marker found near markers{:?} (within {} px of the given pixel)",
                img_path.display(),
                missing,
                args.search_px
            );
        }
        for (i, (m, f)) in file.markers.iter().zip(found).enumerate() {
            if let Some(pixel) = f {
                points.push(Correspondence {
                    pixel,
                    track: m.track,
                });
                index.push(i);
            }
        }
    } else {
        for (i, m) in file.markers.iter().enumerate() {
            points.push(Correspondence {
                pixel: m.pixel,
                track: m.track,
            });
            index.push(i);
        }
    }
    let c = Calibration::estimate(points, lens, file.camera_position_m)
        .map_err(|e| name_error(e, &index, name))?;
    Ok((c, n, index))
}
