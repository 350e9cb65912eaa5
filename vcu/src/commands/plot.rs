//! `vcu plot`: a PNG of a run: the track's borders with the planned and the driven path, and
//! the planned and driven speed over time. From the CSV that `vcu simulate --trace` writes, or
//! from a `racecars-sim --log` file (the true path of a run over UDP) with the raceline of
//! `vcu plan --out` (the planned speed is the raceline's at the raceline point nearest the car).
//!
//! plotters draws text with ab_glyph from a font file registered at run time (no system font
//! libraries): DejaVu Sans from Debian's `fonts-dejavu-core` by default, `--font` for another.

use anyhow::{Context, Result, bail};
use racecars_lab::plots;
use std::path::PathBuf;

/// Arguments of `vcu plot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The trace CSV of `vcu simulate --trace`.
    #[arg(long, required_unless_present_any = ["log", "race", "optimum"], conflicts_with_all = ["log", "race", "optimum"])]
    pub trace: Option<PathBuf>,
    /// A minimum-time optimum (`vcu plan --method min-time --nodes-out`): its path over the
    /// track, its speed and its sideslip along the lap.
    #[arg(long, conflicts_with_all = ["log", "race"])]
    pub optimum: Option<PathBuf>,
    /// A race's CSV with a row per car and time (`vcu race --trace`, or `racecars-sim
    /// --cars N --log`): every car's path in a colour of its own, and its speed over time.
    #[arg(long, conflicts_with = "log")]
    pub race: Option<PathBuf>,
    /// A `racecars-sim --log` CSV (with `--raceline`).
    #[arg(long, requires = "raceline")]
    pub log: Option<PathBuf>,
    /// The raceline CSV of `vcu plan --out` (with `--log`).
    #[arg(long)]
    pub raceline: Option<PathBuf>,
    /// The track the run was on (its borders are drawn).
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// The PNG to write.
    #[arg(long, default_value = "out/run.png")]
    pub out: PathBuf,
    /// The avoidance grid of one step (`vcu simulate --grid-out`): a third panel with the grid,
    /// the occupied nodes, the new path and the narrowed borders (thesis Figures 5.3-5.6), and
    /// the obstacles' boxes along the driven path.
    #[arg(long)]
    pub grid: Option<PathBuf>,
    /// A TrueType font for the labels.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
}

/// Run `vcu plot`.
pub fn run(args: &Args) -> Result<()> {
    if let Some(o) = &args.optimum {
        plots::plot_optimum(o, &args.track, &args.out, &args.font)?;
        eprintln!("wrote {}", args.out.display());
        return Ok(());
    }
    if let Some(r) = &args.race {
        plots::plot_race(r, &args.track, &args.out, &args.font)?;
        eprintln!("wrote {}", args.out.display());
        return Ok(());
    }
    let rows = match (&args.trace, &args.log, &args.raceline) {
        (Some(t), _, _) => plots::read_trace(t)?,
        (None, Some(l), Some(r)) => plots::read_log(l, r)?,
        _ => bail!("give --trace FILE, or --log FILE with --raceline FILE"),
    };
    let grid = match &args.grid {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some(
                serde_json::from_str::<serde_json::Value>(&text)
                    .with_context(|| format!("{}: not JSON", p.display()))?,
            )
        }
        None => None,
    };
    plots::plot(&rows, &args.track, &args.out, &args.font, grid.as_ref())?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}
