//! `altcam render --scene FILE --track FILE --out DIR [--frames N]`: renders a scene into a
//! directory (see the crate README for the files).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use racecars_altcam::{SceneConfig, render_to_dir};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "altcam",
    about = "An independent camera renderer for testing the VPU"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render frames, truth, markers image and markers file.
    Render {
        /// Scene file (TOML; "default" for the defaults).
        #[arg(long)]
        scene: String,
        /// Track file (TUM CSV or ORCA JSON).
        #[arg(long)]
        track: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Frames to render (default: the scene's laps).
        #[arg(long)]
        frames: Option<usize>,
        /// Write video.avi (MJPEG) too.
        #[arg(long)]
        avi: bool,
        /// No summary on stdout.
        #[arg(long)]
        quiet: bool,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Render {
            scene,
            track,
            out,
            frames,
            avi,
            quiet,
        } => {
            let mut cfg = if scene == "default" {
                SceneConfig::default()
            } else {
                SceneConfig::from_file(std::path::Path::new(&scene))?
            };
            if avi {
                cfg.write_avi = true;
            }
            let loaded = racecars_track::from_file(&track)
                .with_context(|| format!("track {}", track.display()))?;
            let t0 = std::time::Instant::now();
            let s = render_to_dir(&cfg, &loaded.track, &out, frames)?;
            if !quiet {
                let c = &s.car;
                println!(
                    "altcam render: {} frames {}x{} at {} fps ({:.2} s lap, {:.3} m) -> {} in {:.1} s",
                    s.frames,
                    s.image_size[0],
                    s.image_size[1],
                    s.fps,
                    s.lap_time_s,
                    s.lap_length_m,
                    s.out.display(),
                    t0.elapsed().as_secs_f64()
                );
                println!(
                    "  camera: f {:.1} px, principal [{:.1}, {:.1}], centre [{:.3}, {:.3}, {:.3}] m, lambda {}",
                    s.camera.focal_px(),
                    s.camera.principal()[0],
                    s.camera.principal()[1],
                    s.camera.centre()[0],
                    s.camera.centre()[1],
                    s.camera.centre()[2],
                    s.camera.lambda()
                );
                println!(
                    "  markers {}, distractors {}, JPEG {:.1} kB a frame",
                    s.markers,
                    s.distractors,
                    s.jpeg_bytes as f64 / s.frames.max(1) as f64 / 1024.0
                );
                println!(
                    "  car paint BGR {:?} = HSV {:?}; seen HSV median {:?} (5-95 %: {:?} .. {:?}, {} px); top face {:.1} x {:.1} px",
                    c.colour_bgr,
                    c.colour_hsv,
                    c.seen.median_hsv,
                    c.seen.p05_hsv,
                    c.seen.p95_hsv,
                    c.seen.pixels,
                    c.apparent_size_px[0],
                    c.apparent_size_px[1]
                );
            }
        }
    }
    Ok(())
}
