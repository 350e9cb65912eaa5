//! `vcu plan --track FILE --car FILE [--lambda L|auto] [--config FILE] [--out FILE.csv]
//! [--json]`: the global (closed-lap) plan of thesis section 3.2 for a track and a car.
//!
//! Prints the lap length, the minimum-time lap estimate (forward/backward pass with the
//! friction ellipse), the largest curvature and the solve time, as a table or one JSON object
//! (`length_m`, `lap_time_s`, `max_kappa_radpm`, `solve_ms`, and more). `--out` writes the
//! raceline in TUM's output columns `# s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2`
//! (comma-separated; psi from the x axis). Errors (unreadable files, bad settings, a corridor
//! without room) exit non-zero with the message on stderr.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use racecars_model::CarParams;
use racecars_planner::{GlobalPlanner, Lambda, PlannerConfig, VehicleLimits, raceline_csv};
use serde::Serialize;

/// Arguments of `vcu plan`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Track file: `.csv` (TUM racetrack-database) or `.json` (ORCA layout).
    #[arg(long, value_name = "FILE")]
    pub track: PathBuf,
    /// Car parameter file (`configs/cars/*.toml`).
    #[arg(long, value_name = "FILE")]
    pub car: PathBuf,
    /// lambda in [0, 1] (1 = least curvature, 0 = shortest path) or `auto`; default: the
    /// planner file's.
    #[arg(long, value_name = "L|auto")]
    pub lambda: Option<String>,
    /// Planner settings (`configs/planner/*.toml`); default: the built-in defaults (with
    /// `--preset`: configs/planner/<preset>.toml when it exists).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Plan as `vcu simulate` and `vcu run` do for this controller preset: its planner file
    /// and its speed profile (constant, velocity QP, or minimum-time).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Write the raceline CSV here.
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The report, as printed with `--json`.
#[derive(Debug, Serialize)]
struct Report {
    track: String,
    car: String,
    lambda: f64,
    lambda_auto: bool,
    /// (lambda, minimum-time lap) of every plan of the search, with `--lambda auto`.
    lambda_search: Vec<(f64, f64)>,
    points: usize,
    spacing_m: f64,
    track_length_m: f64,
    length_m: f64,
    /// Minimum-time lap (forward/backward pass, friction ellipse).
    lap_time_s: f64,
    /// Lap at the profile the plan carries (`speed_mode`).
    profile_lap_time_s: f64,
    speed_mode: &'static str,
    max_kappa_radpm: f64,
    max_speed_mps: f64,
    a_y_max_mps2: f64,
    v_limit_mps: f64,
    margin_m: f64,
    solve_ms: f64,
    geometry_ms: f64,
    speed_ms: f64,
    qp_solves: u32,
    out: Option<String>,
    /// Where the plan crosses the start line: offset to the right of the centre line, m, and
    /// heading relative to the track's tangent, rad (a simulator's `[start]` for a start on
    /// the racing line).
    start_offset_m: f64,
    start_heading_rad: f64,
}

/// Runs `vcu plan`, printing to `out`.
pub fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    let loaded = racecars_track::from_file(&args.track)?;
    let track = loaded.track;
    let car = CarParams::from_file(&args.car)?;
    let mut config = match (&args.preset, &args.config) {
        (Some(name), config) => {
            let preset = racecars_nmpc::Preset::from_file(super::simulate::preset_path(name))?;
            super::simulate::planner_config(config.as_deref(), &preset)?
        }
        (None, Some(path)) => PlannerConfig::from_file(path)?,
        (None, None) => PlannerConfig::default(),
    };
    if let Some(l) = &args.lambda {
        config.geometry.lambda = if l == "auto" {
            Lambda::Auto
        } else {
            let v: f64 = l
                .parse()
                .ok()
                .filter(|v: &f64| (0.0..=1.0).contains(v))
                .with_context(|| format!("--lambda {l:?}: expected a number in [0, 1] or auto"))?;
            Lambda::Fixed(v)
        };
    }
    let limits = VehicleLimits::new(&car, &config.speed)
        .with_context(|| format!("{}: car limits", args.car.display()))?;
    let mut planner = GlobalPlanner::new(&config, &limits);
    let t0 = std::time::Instant::now();
    let corridor = planner
        .corridor(&track)
        .with_context(|| format!("{}: corridor", args.track.display()))?;
    let (plan, search) = match config.geometry.lambda {
        Lambda::Fixed(l) => (planner.plan(&track, &corridor, l, None)?, Vec::new()),
        Lambda::Auto => {
            let a = planner.plan_auto(&track, &corridor)?;
            (a.plan, a.evaluations)
        }
    };
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    if let Some(path) = &args.out {
        let text = raceline_csv(&plan, &args.track.display().to_string());
        std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let reference = racecars_planner::Reference::new(&plan, config.speed.v_min_mps)?;
    let (_, start_offset_m, start_heading_rad) = super::simulate::start_on_line(&reference, &track);
    let report = Report {
        start_offset_m,
        start_heading_rad,
        track: args.track.display().to_string(),
        car: car.name.clone(),
        lambda: plan.lambda,
        lambda_auto: config.geometry.lambda == Lambda::Auto,
        lambda_search: search,
        points: plan.points.len(),
        spacing_m: corridor.spacing(),
        track_length_m: track.length(),
        length_m: plan.length,
        lap_time_s: plan.limit_time,
        profile_lap_time_s: plan.profile_time,
        speed_mode: plan.speed_mode.map_or("qp", |m| m.name()),
        max_kappa_radpm: plan.max_curvature(),
        max_speed_mps: plan.points.iter().fold(0.0, |a, p| a.max(p.vx)),
        a_y_max_mps2: limits.a_y_max,
        v_limit_mps: limits.v_limit,
        margin_m: planner.margin(),
        solve_ms,
        geometry_ms: plan.report.geometry_seconds * 1e3,
        speed_ms: plan.report.speed_seconds * 1e3,
        qp_solves: plan.report.geometry.qp_solves,
        out: args.out.as_ref().map(|p| p.display().to_string()),
    };
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &report)?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(out, "plan of {} for the {} car", report.track, report.car)?;
    let lambda = if report.lambda_auto {
        format!(
            "{:.4} (auto, {} plans)",
            report.lambda,
            report.lambda_search.len()
        )
    } else {
        format!("{:.4}", report.lambda)
    };
    let rows = [
        ("lambda", lambda),
        (
            "samples",
            format!("{} ({:.4} m apart)", report.points, report.spacing_m),
        ),
        ("track length", format!("{:.4} m", report.track_length_m)),
        ("lap length", format!("{:.4} m", report.length_m)),
        (
            "minimum-time lap",
            format!(
                "{:.3} s (a_y,max {:.2} m/s^2, V_limit {:.2} m/s)",
                report.lap_time_s, report.a_y_max_mps2, report.v_limit_mps
            ),
        ),
        (
            "profile lap",
            format!("{:.3} s ({})", report.profile_lap_time_s, report.speed_mode),
        ),
        (
            "max curvature",
            format!("{:.3} 1/m", report.max_kappa_radpm),
        ),
        ("max speed", format!("{:.3} m/s", report.max_speed_mps)),
        (
            "solve time",
            format!(
                "{:.1} ms ({} geometry QPs in the final plan)",
                report.solve_ms, report.qp_solves
            ),
        ),
    ];
    for (k, v) in rows {
        writeln!(out, "  {k:<18} {v}")?;
    }
    if let Some(p) = &report.out {
        writeln!(out, "  {:<18} {p}", "raceline")?;
    }
    Ok(())
}
