//! `vcu bench avoid` and `vcu bench step`: the obstacle avoidance's own step, and the whole
//! control step with obstacles (avoidance + horizon QPs + NMPC). Run them in release:
//! `cargo run --release -p racecars-vcu -- bench avoid` / `-- bench step --obstacles 3`.
//!
//! - `avoid`: the car on the global plan of the default track at 4 mm steps along the lap, with
//!   1-3 parked obstacles kept 0.6, 1.1 and 1.6 m ahead of it on alternating sides, so every
//!   step has threats on the grid (the worst case: the DP and the borders run every time);
//!   rows for grid sizes from the thesis's 30 x 8 to 50 x 14.
//! - `step`: `vcu simulate`'s closed loop (lock-step, noise-free plant) for `--laps` laps with
//!   `--obstacles` parked cars spread over the lap on alternating sides; every control step is
//!   timed around `Controller::step` by the wall clock and by the thread's CPU clock (the
//!   figure preemption on a shared machine does not inflate).

use anyhow::{Context, Result};
use racecars_avoid::{AvoidConfig, Avoider, EgoState, HorizonSpec, ObstacleState};
use racecars_control::{Controller, NmpcTracker, thread_cpu_seconds};
use racecars_lab::lockstep::{Extras, Scenario, StartAt};
use racecars_nmpc::SlipNmpc;
use racecars_protocol::{Command, Timestamp};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `vcu bench avoid`.
#[derive(Debug, clap::Args)]
pub struct AvoidArgs {
    /// Track file.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Car parameter file.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// Steps per row.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `vcu bench step`.
#[derive(Debug, clap::Args)]
pub struct StepArgs {
    /// Track file.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Car parameter file.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// Controller preset.
    #[arg(long, default_value = "race")]
    pub preset: String,
    /// Parked obstacle cars spread over the lap (0..=16).
    #[arg(long, default_value_t = 3)]
    pub obstacles: usize,
    /// Laps to drive.
    #[arg(long, default_value_t = 3)]
    pub laps: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize)]
struct AvoidRow {
    lines: usize,
    nodes: usize,
    obstacles: usize,
    steps: usize,
    median_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    cpu_median_ms: f64,
    cpu_p99_ms: f64,
    /// Steps whose grid was occupied (all of them, by construction).
    active_steps: usize,
}

#[derive(Debug, Serialize)]
struct AvoidReport {
    track: String,
    rows: Vec<AvoidRow>,
}

fn ms(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    1e3 * crate::output::percentile(v, q)
}

/// A parked car-sized obstacle at arc length `s`, `off` right of the centre line.
fn parked(track: &racecars_track::Track, id: u32, s: f64, off: f64) -> ObstacleState {
    let p = track.position(s) + track.normal(s) * off;
    let t = track.tangent(s);
    ObstacleState {
        id,
        x: p.x,
        y: p.y,
        yaw: t.y.atan2(t.x),
        vx: 0.0,
        vy: 0.0,
        length: 0.1,
        width: 0.05,
    }
}

/// `vcu bench avoid`.
pub fn bench_avoid(args: &AvoidArgs, out: &mut dyn Write) -> Result<()> {
    let setup = Scenario::load(
        &args.track,
        &args.car,
        "constant_mid",
        None,
        None,
        StartAt::Line,
    )?;
    let track = &setup.track;
    let pc = &setup.planner_config;
    let horizon = HorizonSpec {
        samples: pc.horizon.samples,
        spacing_m: pc.horizon.spacing_m,
    };
    let margin = 0.5 * setup.limits.car_width + pc.geometry.safety_margin_m;
    let mut rows = Vec::new();
    for (lines, nodes, count) in [
        (30, 8, 3),
        (40, 14, 1),
        (40, 14, 2),
        (40, 14, 3),
        (50, 14, 3),
    ] {
        // Lines cover the planner's 2 m horizon whatever their number.
        let cfg = AvoidConfig {
            lines,
            nodes,
            line_spacing_m: 2.0 / lines as f64,
            ..AvoidConfig::default()
        };
        let mut avoider = Avoider::new(
            &cfg,
            setup.car.body.length_m,
            setup.car.body.width_m,
            margin,
            setup.limits.a_y_max,
            horizon.samples,
        );
        let (mut wall, mut cpu) = (
            Vec::with_capacity(args.steps),
            Vec::with_capacity(args.steps),
        );
        let mut active = 0;
        let mut obstacles = Vec::with_capacity(3);
        for i in 0..args.steps {
            let s = (i as f64 * 0.004).rem_euclid(track.length());
            let alpha = setup.plan.alpha_at(s);
            let p = track.point_at(s, alpha);
            let t = track.tangent(s);
            let car = EgoState {
                x: p.x,
                y: p.y,
                yaw: t.y.atan2(t.x),
                vx: setup.plan.speed_at(s),
                s,
                offset: track.offset_of_alpha(s, alpha),
            };
            obstacles.clear();
            for (k, (ahead, off)) in [(0.6, 0.06), (1.1, -0.06), (1.6, 0.05)]
                .into_iter()
                .take(count)
                .enumerate()
            {
                obstacles.push(parked(track, k as u32 + 1, s + ahead, off));
            }
            let (w0, c0) = (Instant::now(), thread_cpu_seconds());
            let o = avoider.step(track, &car, &setup.plan, &obstacles, &horizon);
            let (c1, w1) = (thread_cpu_seconds(), Instant::now());
            active += usize::from(o.active);
            wall.push((w1 - w0).as_secs_f64());
            cpu.push(c1 - c0);
        }
        rows.push(AvoidRow {
            lines,
            nodes,
            obstacles: count,
            steps: args.steps,
            median_ms: ms(&mut wall, 0.5),
            p99_ms: ms(&mut wall, 0.99),
            max_ms: ms(&mut wall, 1.0),
            cpu_median_ms: ms(&mut cpu, 0.5),
            cpu_p99_ms: ms(&mut cpu, 0.99),
            active_steps: active,
        });
    }
    let report = AvoidReport {
        track: args.track.display().to_string(),
        rows,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
        return Ok(());
    }
    writeln!(
        out,
        "vcu bench avoid: {} ({} steps a row, every one with its obstacles on the grid)",
        report.track, args.steps
    )?;
    writeln!(
        out,
        "  lines  nodes  obstacles   median ms   p99 ms   max ms   CPU median   CPU p99"
    )?;
    for r in &report.rows {
        writeln!(
            out,
            "  {:>5}  {:>5}  {:>9}   {:>9.4}   {:>6.4}   {:>6.3}   {:>10.4}   {:>7.4}",
            r.lines,
            r.nodes,
            r.obstacles,
            r.median_ms,
            r.p99_ms,
            r.max_ms,
            r.cpu_median_ms,
            r.cpu_p99_ms
        )?;
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct StepReport {
    track: String,
    preset: String,
    obstacles: usize,
    steps: usize,
    median_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    cpu_median_ms: f64,
    cpu_p99_ms: f64,
    cpu_max_ms: f64,
    /// The same over the steps with obstacles on the grid.
    active_steps: usize,
    active_median_ms: f64,
    active_p99_ms: f64,
    active_cpu_p99_ms: f64,
    /// Steps over the 10 ms sample time (wall clock).
    over_ts: usize,
    collisions: u64,
    off_track_steps: u64,
    lap_times_s: Vec<f64>,
}

/// `vcu bench step`.
pub fn bench_step(args: &StepArgs, out: &mut dyn Write) -> Result<()> {
    anyhow::ensure!(
        args.obstacles <= racecars_avoid::MAX_OBSTACLES,
        "--obstacles takes 0..={}",
        racecars_avoid::MAX_OBSTACLES
    );
    anyhow::ensure!(args.laps > 0, "--laps must be at least 1");
    // A scene of parked cars spread over the lap, written where `vcu simulate` reads scenes.
    let track_len = racecars_track::from_file(&args.track)?.track.length();
    let mut scene = String::from("description = \"vcu bench step\"\n");
    for k in 0..args.obstacles {
        let s = track_len * (k as f64 + 0.5) / args.obstacles as f64;
        let off = if k % 2 == 0 { 0.05 } else { -0.05 };
        scene += &format!("[[obstacles]]\ns_m = {s:.4}\noffset_m = {off}\n");
    }
    let dir = std::env::temp_dir().join(format!("racecars-bench-step-{}", std::process::id()));
    std::fs::create_dir_all(&dir).context("temp dir")?;
    let scene_path = dir.join("scene.toml");
    std::fs::write(&scene_path, scene).context("writing the scene")?;
    let setup = Scenario::load_with(
        &args.track,
        &args.car,
        &args.preset,
        None,
        None,
        StartAt::Line,
        &Extras {
            scene: Some(scene_path),
            avoid_config: None,
            no_avoid: false,
            always: true,
            exact_files: false,
            constant_speed: None,
            pace: None,
        },
    );
    let _ = std::fs::remove_dir_all(&dir);
    let setup = setup?;
    let tracker = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
    let ts = setup.preset.sample_time_s;
    let mut ctl = Controller::new(tracker, setup.reference.clone(), &setup.car);
    if let Some(a) = setup.avoidance()? {
        ctl = ctl.with_avoidance(a);
    }
    let mut world = setup.world()?;
    let mut obstacles = Vec::with_capacity(racecars_avoid::MAX_OBSTACLES);
    let max_steps = (60.0 * f64::from(args.laps) / ts) as usize;
    let (mut wall, mut cpu) = (Vec::with_capacity(max_steps), Vec::with_capacity(max_steps));
    let (mut a_wall, mut a_cpu) = (Vec::new(), Vec::new());
    let mut seq = 0;
    while world.stats().lap_times_s.len() < args.laps as usize && wall.len() < max_steps {
        let t = world.time();
        let m = world.car();
        racecars_control::obstacles_into(world.obstacle_list(), &mut obstacles);
        let (w0, c0) = (Instant::now(), thread_cpu_seconds());
        let o = ctl.step(t, &m, &setup.track, &obstacles);
        let (c1, w1) = (thread_cpu_seconds(), Instant::now());
        let (w, c) = ((w1 - w0).as_secs_f64(), c1 - c0);
        wall.push(w);
        cpu.push(c);
        if o.avoid.active {
            a_wall.push(w);
            a_cpu.push(c);
        }
        seq += 1;
        world.command(&Command {
            seq,
            steering: o.answer.steering,
            duty_cycle: o.answer.duty_cycle,
            estimate_seq: seq,
            issue_time: Timestamp::from_secs_f64(t),
        });
        world.advance_to(t + ts);
    }
    let over_ts = wall.iter().filter(|&&w| w > ts).count();
    let r = StepReport {
        track: args.track.display().to_string(),
        preset: args.preset.clone(),
        obstacles: args.obstacles,
        steps: wall.len(),
        median_ms: ms(&mut wall, 0.5),
        p99_ms: ms(&mut wall, 0.99),
        max_ms: ms(&mut wall, 1.0),
        cpu_median_ms: ms(&mut cpu, 0.5),
        cpu_p99_ms: ms(&mut cpu, 0.99),
        cpu_max_ms: ms(&mut cpu, 1.0),
        active_steps: a_wall.len(),
        active_median_ms: ms(&mut a_wall, 0.5),
        active_p99_ms: ms(&mut a_wall, 0.99),
        active_cpu_p99_ms: ms(&mut a_cpu, 0.99),
        over_ts,
        collisions: world.stats().collisions,
        off_track_steps: world.stats().off_track_steps,
        lap_times_s: world.stats().lap_times_s.clone(),
    };
    if args.json {
        crate::output::print_json(out, &r)?;
        return Ok(());
    }
    writeln!(
        out,
        "vcu bench step: {} with {} parked obstacles, preset {}, {} steps ({} with obstacles on the grid)",
        r.track, r.obstacles, r.preset, r.steps, r.active_steps
    )?;
    writeln!(
        out,
        "  steps              median ms   p99 ms   max ms   CPU median   CPU p99"
    )?;
    writeln!(
        out,
        "  all                {:>9.3}   {:>6.3}   {:>6.3}   {:>10.3}   {:>7.3}",
        r.median_ms, r.p99_ms, r.max_ms, r.cpu_median_ms, r.cpu_p99_ms
    )?;
    writeln!(
        out,
        "  avoiding           {:>9.3}   {:>6.3}        -            -   {:>7.3}",
        r.active_median_ms, r.active_p99_ms, r.active_cpu_p99_ms
    )?;
    writeln!(
        out,
        "  over Ts: {}   collisions: {}   off-track plant steps: {}   laps: {:?}",
        r.over_ts, r.collisions, r.off_track_steps, r.lap_times_s
    )?;
    Ok(())
}
