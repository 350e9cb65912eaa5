//! `vpu calibrate`: the pixel -> track calibration from at least 4 markers, stored as TOML
//! (the file `vpu run`'s `calibration` key names).
//!
//! The markers file (see [`MARKERS_HELP`], printed by `vpu calibrate --help`) lists each
//! marker's track position and its pixel, exact or with `--image FILE` a hint near which the
//! marker is looked for: a disc (the default kind), a cross or a checkerboard corner,
//! chosen per file (`kind`) and per marker. A marker not found is an error naming it
//! (`--skip-missing`: a warning, and the calibration from the rest). `--synthetic` instead
//! renders the synthetic camera's own marker image and calibrates from it (what `vpu run`
//! does at start-up without a calibration file). The report gives the reprojection error per
//! marker; bad or degenerate markers are named in the error.

use anyhow::{Context, Result, bail};
use clap::Parser;
use opencv::imgcodecs;
use opencv::prelude::*;
use racecars_vision::calibration::{Calibration, CalibrationError, Correspondence};
use racecars_vision::marker_file::MarkersFile;
use racecars_vision::markers::{calibrate_synthetic, find_targets};
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

use crate::setup;

/// The markers file, as `vpu calibrate --help` describes it.
pub const MARKERS_HELP: &str = r#"MARKERS FILE (TOML)
  Top-level keys, all optional except [[markers]]:
    kind = "disc"            every marker's kind: "disc" (default; a bright disc on a darker
                             ground, centre = area centroid), "cross" (two crossing strokes,
                             e.g. tape; centre = intersection of two fitted lines) or "checker"
                             (an inner corner of a checkerboard; centre = cornerSubPix)
    polarity = "auto"        crosses: "dark" strokes on a light ground, "bright" on a dark one,
                             or "auto" (default: the rarer grey class in the window)
    corner_window_px = 5     checker corners: half window of cornerSubPix, 2..50 px; keep it
                             below one square's side in the image
    focal_px = 1480.0        the lens, both or neither: with 6 or more markers the radial
    principal = [639.5, 511.5]   distortion k1 is estimated too
    camera_position_m = [1.0, 0.4, 2.0]   the camera's centre in track metres, z > 0:
                             the roof-height parallax correction
  Each [[markers]] entry:
    track = [x, y]           track metres
    pixel = [u, v]           exact, or with --image a hint within --search-px of the marker
    name = "A1"              optional: how errors name the marker (else markers[i])
    kind = "cross"           optional: this marker's kind, overriding the file's
  With --image, a marker not found near its pixel is an error naming it (--skip-missing:
  a warning). --search-px is also the radius a cross's lines are fitted in: give the arms'
  reach at least. Every bad key or value is an error naming the file, line and key.

EXAMPLE: discs (the default kind)
  [[markers]]
  track = [0.0, 0.0]
  pixel = [412.3, 655.0]
  [[markers]]
  track = [1.0, 0.0]
  pixel = [980.1, 650.2]
  [[markers]]
  track = [1.0, 0.8]
  pixel = [975.4, 198.7]
  [[markers]]
  track = [0.0, 0.8]
  pixel = [420.0, 205.5]

EXAMPLE: dark tape crosses, with the lens and the camera position
  kind = "cross"
  polarity = "dark"
  focal_px = 1480.0
  principal = [639.5, 511.5]
  camera_position_m = [0.5, 0.4, 1.8]
  [[markers]]
  name = "front left"
  track = [0.0, 0.0]
  pixel = [412.3, 655.0]
  [[markers]]
  name = "front right"
  track = [1.0, 0.0]
  pixel = [980.1, 650.2]
  [[markers]]
  name = "back right"
  track = [1.0, 0.8]
  pixel = [975.4, 198.7]
  [[markers]]
  name = "back left"
  track = [0.0, 0.8]
  pixel = [420.0, 205.5]

EXAMPLE: four inner corners of a checkerboard of 30 mm squares laid on the track
  kind = "checker"
  corner_window_px = 5
  [[markers]]
  track = [0.03, 0.03]
  pixel = [300.2, 400.9]
  [[markers]]
  track = [0.21, 0.03]
  pixel = [402.8, 398.1]
  [[markers]]
  track = [0.21, 0.15]
  pixel = [405.0, 330.6]
  [[markers]]
  track = [0.03, 0.15]
  pixel = [301.7, 333.0]
"#;

/// `vpu calibrate` options.
#[derive(Debug, Parser)]
#[command(after_long_help = MARKERS_HELP)]
pub struct Args {
    /// Markers file (TOML; its keys and examples under --help).
    #[arg(long, required_unless_present = "synthetic")]
    pub markers: Option<PathBuf>,
    /// Calibration image: find each marker near its pixel.
    #[arg(long, requires = "markers")]
    pub image: Option<PathBuf>,
    /// Half side of the search window around each marker's pixel, pixels (with --image).
    #[arg(long, default_value_t = 15)]
    pub search_px: i32,
    /// With --image: leave out (and warn about) markers not found, instead of failing.
    #[arg(long, requires = "image")]
    pub skip_missing: bool,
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
        let file = MarkersFile::from_toml_str(&text, &name)?;
        from_markers(args, &file)?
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
        super::print_json(&report)?;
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

fn from_markers(args: &Args, file: &MarkersFile) -> Result<(Calibration, usize, Vec<usize>)> {
    let n = file.markers.len();
    let (points, index) = if let Some(img_path) = &args.image {
        let img = imgcodecs::imread(img_path.as_os_str(), imgcodecs::IMREAD_COLOR)?;
        if img.empty() {
            bail!("--image {}: not a readable image", img_path.display());
        }
        let found = find_targets(&img, &file.targets(), &file.find_options(args.search_px))?;
        let racecars_vision::marker_file::Found {
            points,
            index,
            missing,
        } = file.correspondences(&found, args.search_px, args.skip_missing)?;
        if !missing.is_empty() {
            let names: Vec<String> = missing.iter().map(|&i| file.marker_name(i)).collect();
            tracing::warn!(
                "{}: left out, not found within {} px of their pixels: {}",
                img_path.display(),
                args.search_px,
                names.join(", ")
            );
        }
        (points, index)
    } else {
        let points: Vec<Correspondence> = file
            .markers
            .iter()
            .map(|m| Correspondence {
                pixel: m.pixel,
                track: m.track,
            })
            .collect();
        (points, (0..n).collect())
    };
    let c = Calibration::estimate(points, file.lens(), file.camera_position_m)
        .map_err(|e| name_error(e, &index, &file.file))?;
    Ok((c, n, index))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The examples of the long help, each as a file's text.
    fn examples() -> Vec<String> {
        MARKERS_HELP
            .split("EXAMPLE:")
            .skip(1)
            .map(|block| {
                block
                    .lines()
                    .skip(1)
                    .map(|l| l.strip_prefix("  ").unwrap_or(l))
                    .collect::<Vec<_>>()
                    .join("\n")
            })
            .collect()
    }

    fn args(image: Option<PathBuf>, skip_missing: bool) -> Args {
        Args {
            markers: Some(PathBuf::from("m.toml")),
            image,
            search_px: 15,
            skip_missing,
            synthetic: None,
            track: PathBuf::from("unused.csv"),
            out: PathBuf::from("unused.toml"),
            json: false,
        }
    }

    #[test]
    fn the_help_s_examples_parse_and_calibrate() {
        let ex = examples();
        assert_eq!(ex.len(), 3);
        for (text, kind) in ex.iter().zip(["disc", "cross", "checker"]) {
            let file = MarkersFile::from_toml_str(text, "example.toml")
                .unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(file.kind_of(0).to_string().split(' ').next(), Some(kind));
            let (cal, n, used) = from_markers(&args(None, false), &file).expect("calibrates");
            assert_eq!((n, used.len()), (4, 4));
            // Four exact points fix a homography: no residual.
            assert!(cal.report().max < 1e-9);
        }
        // The help names every top-level and marker key the parser accepts.
        for key in [
            "kind",
            "polarity",
            "corner_window_px",
            "focal_px",
            "principal",
            "camera_position_m",
            "track",
            "pixel",
            "name",
        ] {
            assert!(MARKERS_HELP.contains(&format!("{key} =")), "{key}");
        }
        use clap::CommandFactory;
        #[derive(Debug, Parser)]
        struct Cli {
            #[command(flatten)]
            args: Args,
        }
        let help = Cli::command().render_long_help().to_string();
        assert!(help.contains("EXAMPLE: dark tape crosses"), "{help}");
    }

    #[test]
    fn the_documented_examples_parse_and_calibrate() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/vision.md"))
                .expect("docs/vision.md");
        let section = doc
            .split("### The markers file")
            .nth(1)
            .expect("section")
            .split("\n## ")
            .next()
            .expect("section end");
        let blocks: Vec<&str> = section
            .split("```toml\n")
            .skip(1)
            .map(|b| b.split("```").next().expect("closed"))
            .collect();
        assert_eq!(blocks.len(), 3);
        for text in blocks {
            let file = MarkersFile::from_toml_str(text, "docs/vision.md")
                .unwrap_or_else(|e| panic!("{e}\n{text}"));
            let (cal, n, _) = from_markers(&args(None, false), &file).expect("calibrates");
            // Made-up pixels: the five-marker example need not fit exactly.
            assert!(n >= 4 && cal.report().rms.is_finite(), "{text}");
        }
    }

    #[test]
    fn a_marker_missing_from_the_image_is_named() {
        let dir = std::env::temp_dir().join(format!("vpu-calibrate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let img_path = dir.join("blank.png");
        let blank = opencv::core::Mat::new_rows_cols_with_default(
            480,
            640,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(128.0),
        )
        .expect("mat");
        imgcodecs::imwrite(img_path.as_os_str(), &blank, &opencv::core::Vector::new())
            .expect("png");
        let file = MarkersFile::from_toml_str(&examples()[1], "crosses.toml").expect("parses");
        let err = from_markers(&args(Some(img_path.clone()), false), &file)
            .expect_err("nothing to find")
            .to_string();
        assert!(
            err.starts_with("crosses.toml: markers[0] (\"front left\"): no cross found"),
            "{err}"
        );
        // Skipping the missing ones leaves none: too few for a calibration, said so.
        let err = from_markers(&args(Some(img_path), true), &file)
            .expect_err("none left")
            .to_string();
        assert!(err.contains("at least 4 markers, 0 usable"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
