//! `vpu`: the RaceCars vision unit (thesis Chapter 1).
//!
//! - `vpu run --config FILE`: frames from a camera, a GStreamer pipeline, a video file, a
//!   directory of images, or the synthetic camera fed by `racecars-sim --mode truth`; the car
//!   and the obstacle cars found by colour, filtered, and sent to the VCU as one
//!   StateEstimate per frame over UDP, with per-frame phase times.
//! - `vpu calibrate`: the pixel -> track calibration from marker correspondences (a file, or
//!   markers found in an image), stored as TOML.
//! - `vpu eval`: the synthetic camera on simulated laps, scored against the simulator's truth.
//! - `vpu bench`: per-frame time at 1280x1024, full frame and region of interest.

mod commands;
mod config;
mod health;
mod setup;
mod source;
mod stats;
mod video;

use clap::{Parser, Subcommand};

/// RaceCars vision unit.
#[derive(Debug, Parser)]
#[command(name = "vpu", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The VPU as a service: frames in, StateEstimates out over UDP.
    Run(commands::run::Args),
    /// Compute the pixel -> track calibration from markers and store it as TOML.
    Calibrate(commands::calibrate::Args),
    /// The synthetic camera on simulated laps, scored against the simulator's truth.
    Eval(commands::eval::Args),
    /// Per-frame time at 1280x1024 (full frame and region of interest, 1 and 3 targets).
    Bench(commands::bench::Args),
    /// Measure a target's colour range and apparent size from pictures of it, into its config.
    Teach(commands::teach::Args),
}

fn main() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run(a) => commands::run::run(a),
        Command::Calibrate(a) => commands::calibrate::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Teach(a) => commands::teach::run(a),
    };
    if let Err(e) = result {
        eprintln!("vpu: error: {e:#}");
        std::process::exit(1);
    }
}
