//! `vcu bench min-time [--runs N] [--json]`: the minimum-time planner's solve time (the
//! goal: the default track's optimum in <= 10 s, for the ORCA car and the thesis car), cold
//! from the quasi-steady plan, and warm from the other car's optimum.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use racecars_model::CarParams;
use racecars_planner::PlannerConfig;
use serde::Serialize;

/// Arguments of `vcu bench min-time`.
#[derive(Debug, clap::Args)]
pub struct MinTimeArgs {
    /// Track file.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/tracks/default.csv"
    )]
    pub track: PathBuf,
    /// Car files, each solved cold and warm (from the previous car's optimum).
    #[arg(
        long,
        value_name = "FILE,..",
        value_delimiter = ',',
        default_value = "configs/cars/orca.toml,configs/cars/thesis.toml"
    )]
    pub cars: Vec<PathBuf>,
    /// Planner settings (`[min_time]`); default: the built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Solves per car and start.
    #[arg(long, default_value_t = 3)]
    pub runs: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct Row {
    car: String,
    start: &'static str,
    runs: usize,
    median_s: f64,
    max_s: f64,
    iterations: usize,
    lap_time_s: f64,
    converged: bool,
}

#[derive(Debug, Serialize)]
struct Report {
    track: String,
    intervals: usize,
    rows: Vec<Row>,
}

fn summary(car: &str, start: &'static str, sols: &[racecars_mintime::MinTimeSolution]) -> Row {
    let mut t: Vec<f64> = sols.iter().map(|s| s.solve_s + s.init_s).collect();
    t.sort_by(f64::total_cmp);
    let last = &sols[sols.len() - 1];
    Row {
        car: car.to_owned(),
        start,
        runs: t.len(),
        median_s: t[t.len() / 2],
        max_s: t[t.len() - 1],
        iterations: last.iterations,
        lap_time_s: last.lap_time,
        converged: sols.iter().all(|s| s.converged),
    }
}

/// Runs `vcu bench min-time`.
pub fn run(args: &MinTimeArgs, out: &mut impl Write) -> anyhow::Result<()> {
    anyhow::ensure!(args.runs >= 1, "--runs must be at least 1");
    anyhow::ensure!(!args.cars.is_empty(), "--cars names no car file");
    let track = racecars_track::from_file(&args.track)?.track;
    let cfg = match &args.config {
        Some(p) => PlannerConfig::from_file(p)?.min_time,
        None => PlannerConfig::default().min_time,
    };
    let cars: Vec<CarParams> = args
        .cars
        .iter()
        .map(|p| CarParams::from_file(p).with_context(|| p.display().to_string()))
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    let mut previous: Option<racecars_mintime::MinTimeSolution> = None;
    let mut intervals = 0;
    for car in &cars {
        let mut cold = Vec::with_capacity(args.runs);
        for _ in 0..args.runs {
            cold.push(racecars_mintime::solve(&track, car, &cfg)?);
        }
        intervals = cold[0].z.len();
        rows.push(summary(&car.name, "cold", &cold));
        if let Some(prev) = &previous {
            let mut warm = Vec::with_capacity(args.runs);
            for _ in 0..args.runs {
                warm.push(racecars_mintime::solve_from(&track, car, &cfg, prev)?);
            }
            rows.push(summary(&car.name, "warm", &warm));
        }
        previous = cold.pop();
    }
    let report = Report {
        track: args.track.display().to_string(),
        intervals,
        rows,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
        return Ok(());
    }
    writeln!(
        out,
        "minimum-time solve on {} ({} intervals): initial guess + SQP, wall time",
        report.track, report.intervals
    )?;
    writeln!(
        out,
        "  {:<14} {:<5} {:>5} {:>10} {:>10} {:>6} {:>10}  converged",
        "car", "start", "runs", "median [s]", "max [s]", "iter", "lap [s]"
    )?;
    for r in &report.rows {
        writeln!(
            out,
            "  {:<14} {:<5} {:>5} {:>10.2} {:>10.2} {:>6} {:>10.4}  {}",
            r.car, r.start, r.runs, r.median_s, r.max_s, r.iterations, r.lap_time_s, r.converged
        )?;
    }
    Ok(())
}
