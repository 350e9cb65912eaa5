//! `vcu scenes`: the obstacle-avoidance goals of the project in one command: every scene of
//! configs/obstacles/ (or those given) with each car, at constant 0.5, 1.0, 1.5 and 1.7 m/s
//! (preset `constant_mid`'s weights and N = 40, the planner settings of `race`, which keep
//! room for the tracking error; `--speed` caps the target where the tyres cannot hold it) and
//! at `race`, in lock-step simulation for `--laps` laps. A table (or `--json`) of laps,
//! collisions, plant steps off the track, the smallest gap and the flying lap against the same
//! run on the empty track. `blocked.toml` is left out by default: its cars are removed at 8 s
//! and it is a test of stopping, not of laps.

use anyhow::Result;
use racecars_control::NmpcTracker;
use racecars_lab::lockstep::{Extras, LoopOptions, Scenario, StartAt, run_loop};
use racecars_nmpc::SlipNmpc;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `vcu scenes`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Track file.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Car files.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "configs/cars/orca.toml,configs/cars/thesis.toml"
    )]
    pub cars: Vec<PathBuf>,
    /// Scene files (default: every configs/obstacles/*.toml but blocked.toml).
    #[arg(long, value_delimiter = ',')]
    pub scenes: Vec<PathBuf>,
    /// Speeds: numbers (constant, m/s) or `race`.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1.0,1.5,1.7,race")]
    pub speeds: Vec<String>,
    /// Laps per run.
    #[arg(long, default_value_t = 10)]
    pub laps: u32,
    /// Avoidance settings (default: configs/avoid/default.toml).
    #[arg(long)]
    pub avoid_config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct Row {
    car: String,
    speed: String,
    scene: String,
    completed_laps: usize,
    collisions: u64,
    off_track_steps: u64,
    min_gap_m: Option<f64>,
    avoidance_steps: u64,
    /// Mean of the flying laps (all but the first), s.
    flying_lap_s: Option<f64>,
    /// The same on the empty track, s.
    empty_lap_s: Option<f64>,
    /// Clean: every lap, no collision, no plant step off the track.
    clean: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    track: String,
    laps: u32,
    runs: usize,
    clean_runs: usize,
    rows: Vec<Row>,
}

fn name(p: &Path) -> String {
    p.file_stem().map_or_else(
        || p.display().to_string(),
        |s| s.to_string_lossy().to_string(),
    )
}

fn flying(laps: &[racecars_control::LapRecord]) -> Option<f64> {
    (laps.len() > 1)
        .then(|| laps[1..].iter().map(|l| l.time_s).sum::<f64>() / (laps.len() - 1) as f64)
}

/// One run: (report, min gap, avoidance steps).
fn run_one(
    args: &Args,
    car: &Path,
    speed: &str,
    scene: Option<&Path>,
) -> Result<(racecars_control::RunReport, Option<f64>, u64)> {
    let (preset, planner, constant) = if speed == "race" {
        ("race", None, None)
    } else {
        let v: f64 = speed
            .parse()
            .map_err(|_| anyhow::anyhow!("--speeds: {speed:?} is neither a number nor `race`"))?;
        (
            "constant_mid",
            Some(Path::new("configs/planner/race.toml")),
            Some(v),
        )
    };
    let setup = Scenario::load_with(
        &args.track,
        car,
        preset,
        planner,
        None,
        StartAt::Line,
        &Extras {
            scene: scene.map(Path::to_path_buf),
            avoid_config: args.avoid_config.clone(),
            constant_speed: constant,
            ..Extras::default()
        },
    )?;
    let tracker = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
    let opts = LoopOptions {
        laps: args.laps,
        max_time: 60.0 * f64::from(args.laps),
        estimates: false,
        replan: false,
        grid: None,
        keep_path: false,
        // Figures of the laps alone: the run ends on the last lap's step.
        brake_at_end: false,
    };
    let r = run_loop(&setup, tracker, &opts, None, None, None)?;
    let steps = r.avoidance.as_ref().map_or(0, |a| a.stats.avoidance_steps);
    Ok((r.run, r.min_gap_m, steps))
}

/// Run `vcu scenes`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    anyhow::ensure!(args.laps > 0, "--laps must be at least 1");
    let scenes: Vec<PathBuf> = if args.scenes.is_empty() {
        let mut v: Vec<PathBuf> = std::fs::read_dir("configs/obstacles")
            .map_err(|e| anyhow::anyhow!("configs/obstacles: {e}"))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "toml") && name(p) != "blocked")
            .collect();
        v.sort();
        v
    } else {
        args.scenes.clone()
    };
    let mut rows = Vec::new();
    for car in &args.cars {
        for speed in &args.speeds {
            let (empty, _, _) = run_one(args, car, speed, None)?;
            let empty_lap = flying(&empty.laps);
            for scene in &scenes {
                let (r, gap, steps) = run_one(args, car, speed, Some(scene))?;
                let clean = r.completed_laps == args.laps as usize
                    && r.collisions == 0
                    && r.off_track_steps == 0;
                if !args.json {
                    eprintln!(
                        "  {} {} {}: {} laps, {} collisions, {} off",
                        name(car),
                        speed,
                        name(scene),
                        r.completed_laps,
                        r.collisions,
                        r.off_track_steps
                    );
                }
                rows.push(Row {
                    car: name(car),
                    speed: speed.clone(),
                    scene: name(scene),
                    completed_laps: r.completed_laps,
                    collisions: r.collisions,
                    off_track_steps: r.off_track_steps,
                    min_gap_m: gap,
                    avoidance_steps: steps,
                    flying_lap_s: flying(&r.laps),
                    empty_lap_s: empty_lap,
                    clean,
                });
            }
        }
    }
    let report = Report {
        track: args.track.display().to_string(),
        laps: args.laps,
        runs: rows.len(),
        clean_runs: rows.iter().filter(|r| r.clean).count(),
        rows,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
        return Ok(());
    }
    writeln!(
        out,
        "vcu scenes: {} laps each on {}; {} of {} runs clean (all laps, no collision, no step off)",
        report.laps, report.track, report.clean_runs, report.runs
    )?;
    writeln!(
        out,
        "  car      speed  scene            laps  collisions  off-track  min gap [m]  flying lap [s]  empty [s]"
    )?;
    let f = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |x| format!("{x:.d$}"));
    for r in &report.rows {
        writeln!(
            out,
            "  {:<8} {:<6} {:<16} {:>4}  {:>10}  {:>9}  {:>11}  {:>14}  {:>9}",
            r.car,
            r.speed,
            r.scene,
            r.completed_laps,
            r.collisions,
            r.off_track_steps,
            f(r.min_gap_m, 4),
            f(r.flying_lap_s, 3),
            f(r.empty_lap_s, 3)
        )?;
    }
    Ok(())
}
