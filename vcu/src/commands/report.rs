//! `vcu report FILE.mcap --out DIR`: the plots of any recorded run, each as PNG and SVG.
//!
//! From a VCU recording (`/vcu/step`): the driven vs planned path with the borders (thesis
//! Figures 4.3/4.5), speed vs plan (4.4), steering and duty cycle with their bounds, step time
//! by phase with the Ts budget (4.1/4.2), the NMPC's solver time (its distribution at the run's
//! N; `vcu experiment --out` draws it against N, Table 4.1), lateral acceleration and P = a_y/g
//! (4.24, eq 4.2) and, when avoidance acted (`/vcu/avoid`), the grid of its first step and of
//! its busiest one (5.3-5.6). From a VPU recording (`/vpu/frame`): its phase times per frame
//! (1.8). Every plot has axis labels with units, a legend and the run's settings in its title.

use anyhow::{Context, Result, bail};
use racecars_lab::charts::{register_font, vcu_plots, vpu_plots};
use racecars_telemetry::{Recording, TOPIC_STEP, TOPIC_VPU_FRAME};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
    /// Folder for the plots (created).
    #[arg(long, default_value = "out/report")]
    pub out: PathBuf,
    /// A TrueType font for the labels.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
    /// List the plots written as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `vcu report`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    // The scene channels only redraw what the steps hold: not read (they are most of a file).
    let rec = Recording::read_topics(&args.file, |t| t != racecars_telemetry::TOPIC_SCENE)?;
    if let Some(t) = &rec.truncated {
        eprintln!("vcu report: {}: {t}", args.file.display());
    }
    register_font(&args.font)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut written = Vec::new();
    if rec.topic(TOPIC_STEP).next().is_some() {
        written.extend(vcu_plots(&rec, &args.out)?);
    }
    if rec.topic(TOPIC_VPU_FRAME).next().is_some() {
        written.extend(vpu_plots(&rec, &args.out)?);
    }
    if written.is_empty() {
        bail!(
            "{}: neither /vcu/step nor /vpu/frame: nothing to plot",
            args.file.display()
        );
    }
    if args.json {
        let v: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        super::print_json(out, &serde_json::json!({ "plots": v }))?;
    } else {
        for p in &written {
            writeln!(out, "  {}", p.display())?;
        }
    }
    Ok(())
}
