//! `vpu teach --config FILE [--target NAME] [--frames N | --image FILE] [--box X,Y,W,H]
//! [--dry-run] [--json]`: measures a target's colour range and apparent size from pictures
//! of it and writes them into its `[[targets]]` entry (`hsv_min`, `hsv_max`, `length_m`,
//! `width_m`, `size_tolerance`), keeping the file's comments; the old file is kept as
//! `FILE.bak`. No HSV or OpenCV hue scale to know.
//!
//! Where the target is: with `--frames N` (default 60), N frames of the config's own source
//! (camera, video file, directory) in which the target is the only thing that moves (drive the
//! car slowly round, or push it by hand); or `--box X,Y,W,H` in pixels around it (a still
//! car: then in every frame, or in the one `--image`). How colour and the moving object are
//! found: `racecars_vision::teach`.
//!
//! The size is the apparent one, as the size filter measures it (colour blur and compression
//! make a blob larger or smaller than the body): the pipeline itself runs on every frame with
//! the taught colour and measures the target at full resolution (as while tracking) and in
//! the full-frame scan at its reduced scale (as when acquiring; the scan sees edges a pixel
//! of its own coarser, and its blob runs larger, up to a fifth in width on a small car).
//! `length_m` and `width_m` are the full-resolution medians; `size_tolerance` is the largest
//! relative deviation of any measurement, at either scale, from them plus 0.1, within 0.25
//! to 0.6, so that both the scan and the tracking accept the target.

use anyhow::{Context, Result, bail};
use clap::Parser;
use opencv::core::{Mat, Rect};
use opencv::prelude::*;
use racecars_vision::detect::{Pipeline, Role, Search};
use racecars_vision::teach::{
    ColourSample, box_region, colour_range, median_of_three, moving_region,
};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;

use crate::config::{SourceConfig, VpuConfig};
use crate::{setup, source};

/// `vpu teach` options.
#[derive(Debug, Parser)]
pub struct Args {
    /// The VPU's configuration file; the target's entry is rewritten in it.
    #[arg(long, default_value = "configs/vpu/default.toml")]
    pub config: PathBuf,
    /// The target's `name` (default: the one with `role = "car"`).
    #[arg(long)]
    pub target: Option<String>,
    /// Frames to read from the config's source.
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// One picture instead of the source (needs --box).
    #[arg(long)]
    pub image: Option<PathBuf>,
    /// The target's box in pixels, `X,Y,W,H` (default: the moving object).
    #[arg(long, value_name = "X,Y,W,H")]
    pub r#box: Option<String>,
    /// Print what would be written, write nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// The five keys written.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TargetKeys {
    /// Lower HSV bound (OpenCV's scale).
    pub hsv_min: [u8; 3],
    /// Upper HSV bound.
    pub hsv_max: [u8; 3],
    /// Apparent length, m.
    pub length_m: f64,
    /// Apparent width, m.
    pub width_m: f64,
    /// Accepted relative size deviation.
    pub size_tolerance: f64,
}

/// What `vpu teach` prints.
#[derive(Debug, Clone, Serialize)]
pub struct TeachReport {
    /// The config file.
    pub config: String,
    /// The target's name.
    pub target: String,
    /// Frames read.
    pub frames: usize,
    /// Frames the target's region was found in.
    pub frames_with_target: usize,
    /// Colour pixels measured.
    pub colour_pixels: usize,
    /// Size measurements (scan and full resolution).
    pub size_samples: usize,
    /// Median size at full resolution, length and width, m.
    pub full_size_m: [f64; 2],
    /// Median size in the full-frame scan, m.
    pub scan_size_m: [f64; 2],
    /// The entry before.
    pub before: TargetKeys,
    /// The entry taught.
    pub after: TargetKeys,
    /// The file written (`None` with --dry-run).
    pub written: Option<String>,
}

fn parse_box(s: &str) -> Result<Rect> {
    let v: Vec<i32> = s
        .split(',')
        .map(|p| p.trim().parse::<i32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--box {s}: four integers X,Y,W,H"))?;
    let [x, y, w, h] = v[..] else {
        bail!("--box {s}: four integers X,Y,W,H");
    };
    if x < 0 || y < 0 || w < 2 || h < 2 {
        bail!("--box {s}: X, Y >= 0 and W, H >= 2 pixels");
    }
    Ok(Rect::new(x, y, w, h))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the command.
pub fn run(args: &Args) -> Result<()> {
    let cfg = VpuConfig::from_file(&args.config)?;
    let file = args.config.display().to_string();
    let index = match &args.target {
        Some(n) => cfg
            .targets
            .iter()
            .position(|t| &t.name == n)
            .with_context(|| format!("--target {n}: no target of that name in {file}"))?,
        None => cfg
            .targets
            .iter()
            .position(|t| t.role == Role::Car)
            .context("no target with role = \"car\"")?,
    };
    if matches!(cfg.source, SourceConfig::Synthetic { .. }) && args.image.is_none() {
        bail!(
            "{file}: the source is synthetic (its colours are known); teach needs pictures of \
             the real target: a camera, a file or a directory source, or --image"
        );
    }
    let track = setup::load_track(&cfg.track)?;
    let cal = setup::calibration(&cfg, None, &track)?;
    // The frames.
    let mut frames: Vec<Mat> = Vec::new();
    match &args.image {
        Some(p) => {
            let m = opencv::imgcodecs::imread(
                p.display().to_string(),
                opencv::imgcodecs::IMREAD_COLOR,
            )?;
            if m.empty() {
                bail!("--image {}: cannot read this picture", p.display());
            }
            if args.r#box.is_none() {
                bail!(
                    "--image needs --box X,Y,W,H around the target (one picture shows no motion)"
                );
            }
            frames.push(m);
        }
        None => {
            anyhow::ensure!(
                (3..=600).contains(&args.frames),
                "--frames must be 3 to 600, got {}",
                args.frames
            );
            let mut src = source::open(&cfg.source, &track)?;
            let mut m = Mat::default();
            while frames.len() < args.frames {
                if src.next_frame(&mut m, &|| false)?.is_none() {
                    break;
                }
                frames.push(m.try_clone()?);
            }
            if frames.len() < 3 {
                bail!(
                    "{file}: the source gave {} frames, at least 3 are needed",
                    frames.len()
                );
            }
        }
    }
    let (w, h) = (frames[0].cols() as u32, frames[0].rows() as u32);
    let mut pipeline = Pipeline::new(cfg.pipeline, cfg.targets.clone(), cal.clone(), &track, w, h)?;
    // Where the target is, per frame.
    let mut regions: Vec<(usize, Mat, Rect)> = Vec::new();
    match &args.r#box {
        Some(b) => {
            let r = parse_box(b)?;
            if r.x + r.width > w as i32 || r.y + r.height > h as i32 {
                bail!("--box {b}: outside the {w}x{h} picture");
            }
            for (k, f) in frames.iter().enumerate() {
                regions.push((k, box_region(f.size()?, r)?, r));
            }
        }
        None => {
            let n = frames.len();
            let bg = median_of_three(&frames[0], &frames[n / 2], &frames[n - 1])?;
            let allowed = pipeline.track_mask().try_clone()?;
            for (k, f) in frames.iter().enumerate() {
                if let Some((m, r)) = moving_region(f, &bg, &allowed)? {
                    regions.push((k, m, r));
                }
            }
            if regions.len() < 3 {
                bail!(
                    "no moving object in {} of {n} frames: drive or push the target through the \
                     picture while teaching, or give --box X,Y,W,H around it",
                    n - regions.len()
                );
            }
        }
    }
    let mut sample = ColourSample::default();
    for (k, m, _) in &regions {
        sample.add(&frames[*k], m)?;
    }
    let mut background = ColourSample::default();
    let allowed = pipeline.track_mask().try_clone()?;
    for (k, _, r) in regions.iter().step_by((regions.len() / 5).max(1)) {
        background.add_background(&frames[*k], &allowed, std::slice::from_ref(r))?;
    }
    let range = colour_range(&sample, &background).with_context(|| {
        format!(
            "only {} saturated pixels in the target's region: is it coloured, and lit?",
            sample.len()
        )
    })?;
    // The apparent size, measured by the pipeline with the taught colour.
    let before_t = cfg.targets[index].clone();
    let h_roof = before_t.roof_height_m;
    let centre = |r: &Rect| {
        cal.pixel_to_track(
            [
                r.x as f64 + r.width as f64 / 2.0,
                r.y as f64 + r.height as f64 / 2.0,
            ],
            h_roof,
        )
    };
    let provisional = {
        // The regions' extent mapped to the track: a first guess for a wide size filter.
        let mut l = Vec::new();
        let mut wd = Vec::new();
        for (_, _, r) in &regions {
            let a = cal.pixel_to_track([r.x as f64, r.y as f64], h_roof);
            let b = cal.pixel_to_track([(r.x + r.width) as f64, r.y as f64], h_roof);
            let c = cal.pixel_to_track([r.x as f64, (r.y + r.height) as f64], h_roof);
            if let (Some(a), Some(b), Some(c)) = (a, b, c) {
                let (x, y) = (
                    (a[0] - b[0]).hypot(a[1] - b[1]),
                    (a[0] - c[0]).hypot(a[1] - c[1]),
                );
                l.push(x.max(y));
                wd.push(x.min(y));
            }
        }
        if l.is_empty() {
            bail!("the target's region is outside the calibrated track plane");
        }
        (median(&mut l), median(&mut wd))
    };
    let mut targets = cfg.targets.clone();
    targets[index].hsv_min = range.hsv_min;
    targets[index].hsv_max = range.hsv_max;
    targets[index].length_m = provisional.0.clamp(0.01, 1.9);
    targets[index].width_m = provisional.1.clamp(0.005, 1.9);
    targets[index].size_tolerance = 0.9;
    pipeline = Pipeline::new(cfg.pipeline, targets.clone(), cal.clone(), &track, w, h)?;
    let mut search = vec![Search::Skip; targets.len()];
    search[index] = Search::Everywhere;
    let (mut lengths, mut widths) = (Vec::new(), Vec::new());
    let (mut scan_l, mut scan_w) = (Vec::new(), Vec::new());
    let mut phases = racecars_vision::detect::DetectPhases::default();
    for (k, _, r) in &regions {
        let Some(c) = centre(r) else { continue };
        let near = |p: [f64; 2]| (p[0] - c[0]).hypot(p[1] - c[1]) < provisional.0;
        let found = pipeline.detect(&frames[*k], &search, &mut phases)?[index];
        if let Some(d) = found.filter(|d| near(d.track)) {
            lengths.push(d.size_m[0]);
            widths.push(d.size_m[1]);
        }
        if let Some(d) = pipeline.candidates(index).iter().find(|d| near(d.track)) {
            scan_l.push(d.size_m[0]);
            scan_w.push(d.size_m[1]);
        }
    }
    if lengths.len() < 2 || scan_l.is_empty() {
        bail!(
            "the pipeline found the taught colour (HSV {:?} to {:?}) near the target in {} of {} \
             frames only (first guess of its size from the region: {:.3} x {:.3} m): the region \
             may hold more than the target (give a tighter --box)",
            range.hsv_min,
            range.hsv_max,
            lengths.len().min(scan_l.len()),
            regions.len(),
            provisional.0,
            provisional.1
        );
    }
    let samples = lengths.len() + scan_l.len();
    let (lm, wm) = (median(&mut lengths), median(&mut widths));
    let scan = [median(&mut scan_l), median(&mut scan_w)];
    let dev = lengths
        .iter()
        .chain(&scan_l)
        .map(|l| ((l - lm) / lm).abs())
        .chain(widths.iter().chain(&scan_w).map(|x| ((x - wm) / wm).abs()))
        .fold(0.0, f64::max);
    let after = TargetKeys {
        hsv_min: range.hsv_min,
        hsv_max: range.hsv_max,
        length_m: (lm * 1e3).round() / 1e3,
        width_m: (wm * 1e3).round() / 1e3,
        size_tolerance: ((dev + 0.1).clamp(0.25, 0.6) * 100.0).round() / 100.0,
    };
    let before = TargetKeys {
        hsv_min: before_t.hsv_min,
        hsv_max: before_t.hsv_max,
        length_m: before_t.length_m,
        width_m: before_t.width_m,
        size_tolerance: before_t.size_tolerance,
    };
    let written = if args.dry_run {
        None
    } else {
        write_target(&args.config, index, &after)?;
        Some(file.clone())
    };
    let report = TeachReport {
        config: file,
        target: before_t.name.clone(),
        frames: frames.len(),
        frames_with_target: regions.len(),
        colour_pixels: range.pixels,
        size_samples: samples,
        full_size_m: [lm, wm],
        scan_size_m: scan,
        before,
        after,
        written,
    };
    print(&report, args.json)
}

/// Rewrites target `index`'s five keys in the file, keeping comments; the old file goes to
/// `FILE.bak`.
fn write_target(path: &std::path::Path, index: usize, k: &TargetKeys) -> Result<()> {
    use toml_edit::{Array, DocumentMut, Item, Value};
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut doc: DocumentMut = text
        .parse()
        .with_context(|| format!("{}: not TOML", path.display()))?;
    let tables = doc
        .get_mut("targets")
        .and_then(Item::as_array_of_tables_mut)
        .with_context(|| format!("{}: no [[targets]]", path.display()))?;
    let t = tables
        .get_mut(index)
        .with_context(|| format!("{}: no targets[{index}]", path.display()))?;
    let set = |t: &mut toml_edit::Table, key: &str, mut v: Value| {
        if let Some(old) = t.get(key).and_then(Item::as_value) {
            *v.decor_mut() = old.decor().clone();
        }
        t.insert(key, Item::Value(v));
    };
    let arr = |a: [u8; 3]| Value::Array(a.iter().map(|&x| i64::from(x)).collect::<Array>());
    set(t, "hsv_min", arr(k.hsv_min));
    set(t, "hsv_max", arr(k.hsv_max));
    set(t, "length_m", Value::from(k.length_m));
    set(t, "width_m", Value::from(k.width_m));
    set(t, "size_tolerance", Value::from(k.size_tolerance));
    let backup = path.with_extension("toml.bak");
    std::fs::write(&backup, &text).with_context(|| format!("writing {}", backup.display()))?;
    std::fs::write(path, doc.to_string()).with_context(|| format!("writing {}", path.display()))?;
    // What was written must load (the same checks as `vpu run`).
    VpuConfig::from_file(path).with_context(|| {
        format!(
            "{} as taught does not load (the old file is {})",
            path.display(),
            backup.display()
        )
    })?;
    Ok(())
}

fn print(r: &TeachReport, json: bool) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        super::print_json(r)?;
        return Ok(());
    }
    writeln!(
        out,
        "vpu teach: target `{}` from {} of {} frames ({} colour pixels, {} size measurements)",
        r.target, r.frames_with_target, r.frames, r.colour_pixels, r.size_samples
    )?;
    writeln!(
        out,
        "  apparent size {:.3} x {:.3} m at full resolution, {:.3} x {:.3} m in the full-frame scan",
        r.full_size_m[0], r.full_size_m[1], r.scan_size_m[0], r.scan_size_m[1]
    )?;
    writeln!(out, "  key              before            taught")?;
    let row = |out: &mut std::io::StdoutLock, k: &str, a: String, b: String| {
        writeln!(out, "  {k:<16} {a:<17} {b}")
    };
    row(
        &mut out,
        "hsv_min",
        format!("{:?}", r.before.hsv_min),
        format!("{:?}", r.after.hsv_min),
    )?;
    row(
        &mut out,
        "hsv_max",
        format!("{:?}", r.before.hsv_max),
        format!("{:?}", r.after.hsv_max),
    )?;
    row(
        &mut out,
        "length_m",
        format!("{:.3}", r.before.length_m),
        format!("{:.3}", r.after.length_m),
    )?;
    row(
        &mut out,
        "width_m",
        format!("{:.3}", r.before.width_m),
        format!("{:.3}", r.after.width_m),
    )?;
    row(
        &mut out,
        "size_tolerance",
        format!("{:.2}", r.before.size_tolerance),
        format!("{:.2}", r.after.size_tolerance),
    )?;
    writeln!(
        out,
        "  (HSV in OpenCV's scale: hue 0-179, a lower hue above the upper wraps through red)"
    )?;
    match &r.written {
        Some(f) => writeln!(out, "  written to {f} (the old file: {f}.bak)")?,
        None => writeln!(out, "  --dry-run: nothing written")?,
    }
    Ok(())
}
