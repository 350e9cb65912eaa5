//! `vpu bench [--json]`: the detection pipeline's time per frame at 1280x1024, searching the
//! full frame and searching regions of interest, with 1 and 3 targets.
//!
//! The frames are the synthetic camera's (default scene: noise, vignetting, distractors),
//! with the controlled car and two obstacle cars on the track; 16 different frames are
//! rendered first (the cars moving) and cycled, so the timing is not of one cached image.
//! "full" is a search of the whole frame at `full_frame_scale` plus the full-resolution
//! refinement of each find, as after a loss; "roi" is the search around each target's
//! prediction, as in every other frame. Only `Pipeline::detect` is timed (conversion,
//! threshold and morphology, contours and refinement); the Kalman filter adds about a
//! microsecond per target (see the run's phase table).
//!
//! Two more rows time the whole tracker (`Tracker::process`: detection, the acquisition and
//! re-check rules, the filters) on 1 target over consecutive frames of the car driving at 2
//! m/s, frames 10 ms apart (rendered between the timed calls): `tracker` with the default
//! re-checks (a full-frame scan every 4th frame for the first 100 frames after the lock,
//! then every 200th), `tracker-no-recheck` without them; their ratio is what the re-checks
//! cost (the mean shows it; the median and p99 of a frame without a scan should not move).

use anyhow::Result;
use clap::Parser;
use opencv::core::Mat;
use racecars_control::{Histogram, Percentiles};
use racecars_protocol::{CarList, CarTruth, Pose, Timestamp, Truth};
use racecars_vision::detect::{DetectPhases, Pipeline, PipelineConfig, Role, Search, TargetConfig};
use racecars_vision::kalman::KalmanConfig;
use racecars_vision::markers::calibrate_synthetic;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera, car_on_centre_line};
use racecars_vision::tracker::{Tracker, TrackerPhases};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use crate::setup;

/// `vpu bench` options.
#[derive(Debug, Parser)]
pub struct Args {
    /// Track the scene is drawn with.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Timed frames per row.
    #[arg(long, default_value_t = 2000)]
    pub frames: usize,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// `full`, `roi`, `tracker` or `tracker-no-recheck`.
    pub mode: &'static str,
    /// Targets searched.
    pub targets: usize,
    /// Median time per frame, ms.
    pub median_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Mean, ms.
    pub mean_ms: f64,
    /// Median of the conversion phase, ms.
    pub convert_median_ms: f64,
    /// Median of threshold and morphology, ms.
    pub threshold_median_ms: f64,
    /// Median of contours and refinement, ms.
    pub contours_median_ms: f64,
    /// Frames in which every target was found (a check that the timed work is the real one).
    pub found_all: usize,
    /// Frames timed.
    pub frames: usize,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// The rows.
    pub rows: Vec<Row>,
}

fn target(name: &str, role: Role, id: u32, hue: (u8, u8), size: (f64, f64)) -> TargetConfig {
    TargetConfig {
        name: name.into(),
        role,
        id,
        hsv_min: [hue.0, 120, 30],
        hsv_max: [hue.1, 255, 255],
        length_m: size.0,
        width_m: size.1,
        size_tolerance: 0.45,
        roof_height_m: 0.03,
    }
}

/// Runs the benchmark.
pub fn run(args: &Args) -> Result<()> {
    let track = setup::load_track(&args.track)?;
    let scene = SceneConfig::default();
    let mut camera = SyntheticCamera::new(&scene, &track)?;
    let calibration = calibrate_synthetic(&camera, &track, 3.0)?.calibration;
    let (w, h) = (camera.camera().width(), camera.camera().height());
    let all = [
        target("car", Role::Car, 0, (98, 118), (0.06, 0.03)),
        target("green", Role::Obstacle, 1, (50, 70), (0.10, 0.05)),
        target("yellow", Role::Obstacle, 2, (18, 34), (0.10, 0.05)),
    ];
    // 16 frames: the car at 2 m/s along the centre line, two obstacles at 0.25 m/s.
    let mut frames = Vec::new();
    let mut poses = Vec::new();
    for k in 0..16 {
        let t = k as f64 * 0.05;
        let mut cars = CarList::new();
        let mut at = Vec::new();
        for (id, s0, v, off, size) in [
            (0u32, 0.5, 2.0, 0.0, (0.06, 0.03)),
            (1, 1.5, 0.25, 0.1, (0.10, 0.05)),
            (2, 2.2, 0.25, -0.1, (0.10, 0.05)),
        ] {
            let s = track.wrap(s0 + v * t);
            let p = track.position(s) + off * track.normal(s);
            let tan = track.tangent(s);
            let _ = cars.push(CarTruth {
                id,
                pose: Pose {
                    x: p[0],
                    y: p[1],
                    yaw: tan[1].atan2(tan[0]),
                },
                vx: v * tan[0],
                vy: v * tan[1],
                yaw_rate: v * track.curvature(s),
                length: size.0,
                width: size.1,
            });
            at.push([p[0], p[1]]);
        }
        let truth = Truth {
            sim_time: Timestamp::from_secs_f64(t),
            cars,
        };
        let mut frame = Mat::default();
        camera.render(&truth, &mut frame)?;
        frames.push(frame);
        poses.push(at);
    }
    let mut rows = Vec::new();
    for n in [1usize, 3] {
        let mut pipeline = Pipeline::new(
            PipelineConfig::default(),
            all[..n].to_vec(),
            calibration.clone(),
            &track,
            w,
            h,
        )?;
        for mode in ["full", "roi"] {
            let mut timings = Timings::default();
            let mut phases = DetectPhases::default();
            let mut search = vec![Search::Everywhere; n];
            // Warm-up: OpenCV sizes its buffers on the first calls.
            for k in 0..32 {
                pipeline.detect(&frames[k % 16], &search, &mut phases)?;
            }
            for k in 0..args.frames {
                let f = k % 16;
                for (i, s) in search.iter_mut().enumerate() {
                    *s = if mode == "full" {
                        Search::Everywhere
                    } else {
                        Search::Near(poses[f][i])
                    };
                }
                let t0 = Instant::now();
                let found = pipeline.detect(&frames[f], &search, &mut phases)?;
                let dt = t0.elapsed().as_secs_f64();
                timings.record(dt, &phases, found.iter().all(|d| d.is_some()));
            }
            rows.push(timings.row(mode, n, args.frames));
        }
    }
    for (mode, cfg) in [
        ("tracker", PipelineConfig::default()),
        (
            "tracker-no-recheck",
            PipelineConfig {
                recheck_every: 0,
                recheck_fast_every: 0,
                ..PipelineConfig::default()
            },
        ),
    ] {
        rows.push(tracker_row(
            mode,
            cfg,
            &all[0],
            &calibration,
            &track,
            &mut camera,
            args.frames,
        )?);
    }
    let report = BenchReport {
        width: w,
        height: h,
        rows,
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        super::print_json(&report)?;
    } else {
        writeln!(
            out,
            "vpu bench: detection per frame at {w}x{h} ({} frames a row)",
            args.frames
        )?;
        writeln!(
            out,
            "  mode                targets  median ms   p99 ms  mean ms   convert  threshold  contours  found all"
        )?;
        for r in &report.rows {
            writeln!(
                out,
                "  {:<19} {:>7} {:>10.3} {:>8.3} {:>8.3} {:>9.3} {:>10.3} {:>9.3} {:>6}/{}",
                r.mode,
                r.targets,
                r.median_ms,
                r.p99_ms,
                r.mean_ms,
                r.convert_median_ms,
                r.threshold_median_ms,
                r.contours_median_ms,
                r.found_all,
                r.frames
            )?;
        }
    }
    Ok(())
}

/// The whole tracker on consecutive frames (see the module docs).
fn tracker_row(
    mode: &'static str,
    cfg: PipelineConfig,
    target: &TargetConfig,
    calibration: &racecars_vision::calibration::Calibration,
    track: &racecars_track::Track,
    camera: &mut SyntheticCamera,
    frames: usize,
) -> Result<Row> {
    let (w, h) = (camera.camera().width(), camera.camera().height());
    let mut tracker = Tracker::new(
        cfg,
        KalmanConfig::default(),
        vec![target.clone()],
        calibration.clone(),
        track.clone(),
        w,
        h,
    )?;
    let mut timings = Timings::default();
    let mut phases = TrackerPhases::default();
    let mut frame = Mat::default();
    for k in 0..frames + 32 {
        let t = k as f64 * 0.01;
        let mut cars = CarList::new();
        let _ = cars.push(car_on_centre_line(
            track,
            0.5 + 2.0 * t,
            2.0,
            [target.length_m, target.width_m],
        ));
        camera.render(
            &Truth {
                sim_time: Timestamp::from_secs_f64(t),
                cars,
            },
            &mut frame,
        )?;
        let t0 = Instant::now();
        let r = tracker.process(&frame, t, &mut phases)?;
        let dt = t0.elapsed().as_secs_f64();
        // The first 32 frames warm up (OpenCV sizes its buffers; the lock).
        if k < 32 {
            continue;
        }
        timings.record(dt, &phases.detect, r[0].detection.is_some());
    }
    Ok(timings.row(mode, 1, frames))
}

/// A row's samples: the frame's time, its detection phases, whether all was found.
#[derive(Default)]
struct Timings {
    total: Histogram,
    convert: Histogram,
    threshold: Histogram,
    contours: Histogram,
    found_all: usize,
}

impl Timings {
    fn record(&mut self, dt: f64, phases: &DetectPhases, found_all: bool) {
        self.total.record(dt);
        self.convert.record(phases.convert_s);
        self.threshold.record(phases.threshold_s);
        self.contours.record(phases.contours_s);
        self.found_all += usize::from(found_all);
    }

    fn row(&self, mode: &'static str, targets: usize, frames: usize) -> Row {
        let p = Percentiles::from(&self.total);
        Row {
            mode,
            targets,
            median_ms: p.median,
            p99_ms: p.p99,
            mean_ms: self.total.mean() * 1e3,
            convert_median_ms: Percentiles::from(&self.convert).median,
            threshold_median_ms: Percentiles::from(&self.threshold).median,
            contours_median_ms: Percentiles::from(&self.contours).median,
            found_all: self.found_all,
            frames,
        }
    }
}
