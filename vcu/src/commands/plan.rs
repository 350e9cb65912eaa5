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
    /// The planner: `quasi-steady` (thesis section 3.2: the curvature/length path with the
    /// velocity profile) or `min-time` (the minimum-time lap of the car's dynamic model,
    /// crate racecars-mintime, the planner file's `[min_time]` settings).
    #[arg(long, value_enum, default_value_t = Method::QuasiSteady)]
    pub method: Method,
    /// With `min-time`: write the optimum, one row per node (`s_m, t_s, x_m, y_m, n_m` (offset,
    /// positive left), `mu_rad` (heading relative to the centre line), `speed_mps, vx_mps, vy_mps, omega_radps, sideslip_rad, delta_rad, duty, ddelta_radps,
    /// dduty_per_s`), for `vcu plot --optimum` and for `--warm-start`.
    #[arg(long, value_name = "FILE.csv")]
    pub nodes_out: Option<PathBuf>,
    /// With `min-time`: start from this optimum (`--nodes-out` of an earlier run, for another
    /// car file or track: resampled at the same fraction of the lap) instead of the
    /// quasi-steady plan.
    #[arg(long, value_name = "FILE.csv")]
    pub warm_start: Option<PathBuf>,
    /// With `min-time`: write the discretised problem as JSON (curvatures, widths, bounds,
    /// the car), for an independent solver (`scripts/mintime_check` solves it with CasADi and
    /// IPOPT).
    #[arg(long, value_name = "FILE.json")]
    pub problem_out: Option<PathBuf>,
}

/// Which planner `vcu plan` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The thesis's planner (section 3.2).
    QuasiSteady,
    /// The minimum-time optimal control problem.
    MinTime,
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
    /// "quasi-steady" or "min-time".
    method: &'static str,
    /// min-time: SQP iterations.
    #[serde(skip_serializing_if = "Option::is_none")]
    iterations: Option<usize>,
    /// min-time: wall time of the SQP (with the initial guess), s.
    #[serde(skip_serializing_if = "Option::is_none")]
    solve_s: Option<f64>,
    /// min-time: largest |atan(v_y / v_x)| along the optimum, rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    max_sideslip_rad: Option<f64>,
    /// min-time: the rest of what the solver says.
    #[serde(skip_serializing_if = "Option::is_none")]
    min_time: Option<MinTimeReport>,
    /// Where the plan crosses the start line: offset to the right of the centre line, m, and
    /// heading relative to the track's tangent, rad (a simulator's `[start]` for a start on
    /// the racing line).
    start_offset_m: f64,
    start_heading_rad: f64,
}

/// What `--method min-time` adds under `min_time`.
#[derive(Debug, Serialize)]
struct MinTimeReport {
    /// "pure" or "ellipse" (the car file's `[tyres] combined_slip`).
    model: &'static str,
    converged: bool,
    /// Why the SQP stopped: "step", "objective" (both converged), "line_search", "iterations".
    stop: &'static str,
    intervals: usize,
    spacing_m: f64,
    margin_m: f64,
    max_violation: f64,
    init_s: f64,
    warm_start: Option<String>,
    slip_bounds_rad: (f64, f64),
    /// The optimum's inputs re-simulated in time (racecars_mintime::Resimulation).
    resimulation: racecars_mintime::Resimulation,
    /// Lap time after each SQP iteration, s.
    history_s: Vec<f64>,
}

/// The columns of `--nodes-out`.
pub const NODES_HEADER: &str = "s_m,t_s,x_m,y_m,n_m,mu_rad,speed_mps,vx_mps,vy_mps,omega_radps,sideslip_rad,delta_rad,duty,ddelta_radps,dduty_per_s";

fn nodes_csv(sol: &racecars_mintime::MinTimeSolution, track: &racecars_track::Track) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# racecars minimum-time optimum: {} nodes, h {:.6} m, track length {:.6} m, lap {:.6} s, model {}",
        sol.z.len(),
        sol.h,
        sol.track_length,
        sol.lap_time,
        sol.model
    );
    out.push_str(NODES_HEADER);
    out.push('\n');
    for (k, n) in sol.nodes().iter().enumerate() {
        let z = &sol.z[k];
        let smp = track.sample(n.s_m);
        let p = smp.position - smp.normal * n.n_m;
        let _ = writeln!(
            out,
            "{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
            n.s_m,
            n.t_s,
            p.x,
            p.y,
            n.n_m,
            z[1],
            n.speed_mps,
            z[2],
            z[3],
            z[4],
            n.sideslip_rad,
            z[5],
            z[6],
            z[7],
            z[8]
        );
    }
    out
}

/// Reads `--nodes-out` back as the node variables of a solution (for a warm start).
fn read_nodes(path: &std::path::Path) -> anyhow::Result<racecars_mintime::MinTimeSolution> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut z = Vec::new();
    let mut s = Vec::new();
    let mut header = false;
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header {
            anyhow::ensure!(
                line == NODES_HEADER,
                "{}:{}: expected the header `{NODES_HEADER}`",
                path.display(),
                i + 1
            );
            header = true;
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}: not a row of numbers", path.display(), i + 1))?;
        anyhow::ensure!(
            v.len() == 15 && v.iter().all(|x| x.is_finite()),
            "{}:{}: expected 15 finite numbers, got {}",
            path.display(),
            i + 1,
            v.len()
        );
        s.push(v[0]);
        z.push([v[4], v[5], v[7], v[8], v[9], v[11], v[12], v[13], v[14]]);
    }
    anyhow::ensure!(
        z.len() >= 3,
        "{}: {} nodes, need 3",
        path.display(),
        z.len()
    );
    Ok(racecars_mintime::MinTimeSolution::from_nodes(s, z))
}

/// Runs `vcu plan`, printing to `out`.
pub fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    let loaded = racecars_track::from_file(&args.track)?;
    let track = loaded.track;
    let car = CarParams::from_file(&args.car)?;
    let mut config = match (&args.preset, &args.config) {
        (Some(name), config) => {
            let preset =
                racecars_nmpc::Preset::from_file(racecars_vcu_runtime::setup::preset_path(name))?;
            racecars_vcu_runtime::setup::planner_config(config.as_deref(), &preset)?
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
    anyhow::ensure!(
        args.method == Method::MinTime
            || (args.nodes_out.is_none()
                && args.warm_start.is_none()
                && args.problem_out.is_none()),
        "--nodes-out, --warm-start and --problem-out are for --method min-time"
    );
    let mut min_time = None;
    let (plan, search, spacing_m, margin_m) = match (args.method, config.geometry.lambda) {
        (Method::MinTime, lambda) => {
            let mt = &config.min_time;
            let sol = match &args.warm_start {
                Some(path) => racecars_mintime::solve_from(&track, &car, mt, &read_nodes(path)?),
                None => racecars_mintime::solve(&track, &car, mt),
            }
            .with_context(|| {
                format!(
                    "the minimum-time lap of {} on {}",
                    args.car.display(),
                    args.track.display()
                )
            })?;
            let mut plan = sol.to_plan(&track);
            plan.lambda = match lambda {
                Lambda::Fixed(l) => l,
                Lambda::Auto => 0.5,
            };
            let (h, margin) = (sol.h, mt.margin_m);
            min_time = Some(sol);
            (plan, Vec::new(), h, margin)
        }
        (Method::QuasiSteady, Lambda::Fixed(l)) => (
            planner.plan(&track, &corridor, l, None)?,
            Vec::new(),
            corridor.spacing(),
            planner.margin(),
        ),
        (Method::QuasiSteady, Lambda::Auto) => {
            let a = planner.plan_auto(&track, &corridor)?;
            (a.plan, a.evaluations, corridor.spacing(), planner.margin())
        }
    };
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let min_time_report = match &min_time {
        Some(sol) => {
            if let Some(path) = &args.nodes_out {
                std::fs::write(path, nodes_csv(sol, &track))
                    .with_context(|| format!("{}: cannot write", path.display()))?;
            }
            let problem = racecars_mintime::MinTimeProblem::new(&track, &car, &config.min_time)?;
            if let Some(path) = &args.problem_out {
                let text = serde_json::to_string_pretty(&problem.export())?;
                std::fs::write(path, text)
                    .with_context(|| format!("{}: cannot write", path.display()))?;
            }
            Some(MinTimeReport {
                model: sol.model,
                converged: sol.converged,
                stop: sol.stop.name(),
                intervals: sol.z.len(),
                spacing_m: sol.h,
                margin_m: config.min_time.margin_m,
                max_violation: sol.max_violation,
                init_s: sol.init_s,
                warm_start: args.warm_start.as_ref().map(|p| p.display().to_string()),
                slip_bounds_rad: problem.slip_bounds(),
                resimulation: racecars_mintime::resimulate(&track, &car, sol),
                history_s: sol.history.clone(),
            })
        }
        None => None,
    };
    if let Some(path) = &args.out {
        let text = raceline_csv(&plan, &args.track.display().to_string());
        std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let reference = racecars_planner::Reference::new(&plan, config.speed.v_min_mps)?;
    let (_, start_offset_m, start_heading_rad) =
        racecars_lab::lockstep::start_on_line(&reference, &track);
    let report = Report {
        start_offset_m,
        start_heading_rad,
        track: args.track.display().to_string(),
        car: car.name.clone(),
        lambda: plan.lambda,
        lambda_auto: config.geometry.lambda == Lambda::Auto,
        lambda_search: search,
        points: plan.points.len(),
        spacing_m,
        track_length_m: track.length(),
        length_m: plan.length,
        lap_time_s: plan.limit_time,
        profile_lap_time_s: plan.profile_time,
        speed_mode: match args.method {
            Method::MinTime => "min_time",
            Method::QuasiSteady => plan.speed_mode.map_or("qp", |m| m.name()),
        },
        max_kappa_radpm: plan.max_curvature(),
        max_speed_mps: plan.points.iter().fold(0.0, |a, p| a.max(p.vx)),
        a_y_max_mps2: limits.a_y_max,
        v_limit_mps: limits.v_limit,
        margin_m,
        solve_ms,
        geometry_ms: plan.report.geometry_seconds * 1e3,
        speed_ms: plan.report.speed_seconds * 1e3,
        qp_solves: plan.report.geometry.qp_solves,
        out: args.out.as_ref().map(|p| p.display().to_string()),
        method: match args.method {
            Method::MinTime => "min-time",
            Method::QuasiSteady => "quasi-steady",
        },
        iterations: min_time.as_ref().map(|s| s.iterations),
        solve_s: min_time.as_ref().map(|s| s.solve_s + s.init_s),
        max_sideslip_rad: min_time.as_ref().map(|s| s.max_sideslip),
        min_time: min_time_report,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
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
            if report.min_time.is_some() {
                format!("{:.4} s (the dynamic model's optimum)", report.lap_time_s)
            } else {
                format!(
                    "{:.3} s (a_y,max {:.2} m/s^2, V_limit {:.2} m/s)",
                    report.lap_time_s, report.a_y_max_mps2, report.v_limit_mps
                )
            },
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
            if report.min_time.is_some() {
                format!("{:.1} ms (initial guess and SQP)", report.solve_ms)
            } else {
                format!(
                    "{:.1} ms ({} geometry QPs in the final plan)",
                    report.solve_ms, report.qp_solves
                )
            },
        ),
    ];
    for (k, v) in rows {
        writeln!(out, "  {k:<18} {v}")?;
    }
    if let Some(m) = &report.min_time {
        let rows = [
            ("method", format!("min-time ({} slip model)", m.model)),
            (
                "SQP",
                format!(
                    "{} iterations, {:.2} s, stopped on {} ({}), violation {:.1e}",
                    report.iterations.unwrap_or(0),
                    report.solve_s.unwrap_or(0.0),
                    m.stop,
                    if m.converged {
                        "converged"
                    } else {
                        "NOT converged"
                    },
                    m.max_violation
                ),
            ),
            (
                "max sideslip",
                format!("{:.3} rad", report.max_sideslip_rad.unwrap_or(0.0)),
            ),
            (
                "re-simulated",
                format!(
                    "per interval {:.2} mm max; open loop {:.1} mm max over the lap",
                    m.resimulation.interval_max_m * 1e3,
                    m.resimulation.open_loop_max_m * 1e3
                ),
            ),
        ];
        for (k, v) in rows {
            writeln!(out, "  {k:<18} {v}")?;
        }
        if !m.converged {
            writeln!(
                out,
                "  warning: the SQP did not converge ({}); the lap time is that of its last iterate",
                m.stop
            )?;
        }
    }
    if let Some(p) = &report.out {
        writeln!(out, "  {:<18} {p}", "raceline")?;
    }
    Ok(())
}
