//! `vcu bench loop`: the closed loop over sockets, see [`super::bench_loop`].
//!
//! `vcu bench nmpc [--json]`: the NMPC's step time (preparation + feedback) in closed loop on
//! the simulator, for N in {20, 25, 30, 35, 40, 50} at Ts = 0.01 s, for the slip model and
//! the no-slip baseline. Run it in release:
//! `cargo run --release -p racecars-vcu -- bench nmpc`.
//!
//! The plant is the simulator's World (the dynamic model behind the actuator limits, 1 kHz,
//! no noise) on the track's centre line at a constant speed (1.0 m/s by default, the thesis's
//! "constant, intermediate" case, preset `constant_mid` with N changed). Each step is timed
//! around `prepare` and `feedback` only (not the reference, not the plant) by the wall clock
//! and by the thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`): the machine is shared and
//! preempts, so the p99 is read on CPU time. The first steps (the start) are timed too.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use racecars_model::CarParams;
use racecars_nmpc::reference::fill_along_path;
use racecars_nmpc::{
    KinematicNmpc, Measurement, Nmpc, PathPoint, Preset, Reference, SlipNmpc, StepStatus,
    TrackingModel,
};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::config::StartConfig;
use racecars_simulator::{SimConfig, World};
use racecars_track::{Track, Vec2};
use serde::Serialize;

/// Arguments of `vcu bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to benchmark.
    #[command(subcommand)]
    pub what: What,
}

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// NMPC step time in closed loop, both models, N = 20 ... 50.
    Nmpc(NmpcArgs),
    /// The service over loopback: `vcu run` + `racecars-sim` as processes, datagram in ->
    /// command out latency, overruns at 100 Hz, over N laps.
    Loop(super::bench_loop::Args),
    /// The obstacle avoidance's step (threats, grid, DP, borders) for grid sizes 30 x 8 to
    /// 50 x 14 with 1-3 obstacles on the grid.
    Avoid(super::bench_avoid::AvoidArgs),
    /// The whole control step with parked obstacles (avoidance + horizon QPs + NMPC) in
    /// closed loop.
    Step(super::bench_avoid::StepArgs),
    /// The service left running with faults on loopback: RSS, step p99 and counters sampled
    /// every minute.
    Soak(super::bench_soak::SoakArgs),
    /// What `--record` costs: the service over loopback for N minutes without recording,
    /// then N minutes with it; step p99 ratio, dropped records, file size.
    Record(super::bench_record::RecordArgs),
    /// The minimum-time planner's solve time on a track, each car cold and warm.
    MinTime(super::bench_min_time::MinTimeArgs),
}

/// Arguments of `vcu bench nmpc`.
#[derive(Debug, clap::Args)]
pub struct NmpcArgs {
    /// Track file.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/tracks/default.csv"
    )]
    pub track: PathBuf,
    /// Car parameter file.
    #[arg(long, value_name = "FILE", default_value = "configs/cars/thesis.toml")]
    pub car: PathBuf,
    /// Controller preset (its N is replaced by each of the benchmark's).
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/controllers/constant_mid.toml"
    )]
    pub preset: PathBuf,
    /// Reference speed along the centre line [m/s].
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Control steps per row (1000 steps = 10 s, a lap of the default track at 1 m/s).
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Horizons to run (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "20,25,30,35,40,50")]
    pub horizons: Vec<usize>,
    /// Pin the benchmark thread to this CPU (Linux).
    #[arg(long, value_name = "CPU")]
    pub cpu: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One row: a model at one horizon.
#[derive(Debug, Serialize)]
struct Row {
    model: &'static str,
    #[serde(rename = "N")]
    n: usize,
    steps: usize,
    median_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    cpu_median_ms: f64,
    cpu_p99_ms: f64,
    cpu_max_ms: f64,
    /// Share of steps over 5 ms (wall clock), %.
    over_5ms_pct: f64,
    preparation_median_ms: f64,
    feedback_median_ms: f64,
    qp_iterations_median: f64,
    qp_iterations_max: u32,
    /// Steps not solved (fallback or stop).
    not_solved: usize,
    /// Mean distance between the reference's stage 0 and the car [m] (a sanity check).
    err_mean_m: f64,
    off_track_steps: u64,
}

#[derive(Debug, Serialize)]
struct Report {
    track: String,
    car: String,
    preset: String,
    reference: String,
    ts_s: f64,
    cpu_pinned: Option<usize>,
    rows: Vec<Row>,
}

fn pin_to(cpu: usize) -> anyhow::Result<()> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET and sched_setaffinity only
    // touch the set we own, for the calling thread (pid 0).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            anyhow::bail!(
                "cannot pin to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    Ok(())
}

use crate::output::percentile;

fn centre(track: &Track, s: f64) -> PathPoint {
    let p = track.position(s);
    let t = track.tangent(s);
    PathPoint {
        x: p.x,
        y: p.y,
        phi: t.y.atan2(t.x),
        kappa: track.curvature(s),
    }
}

/// One closed-loop run; returns the row.
fn run_one<M: TrackingModel<NX>, const NX: usize>(
    mut nmpc: Nmpc<M, NX>,
    car: &CarParams,
    track: &Track,
    speed: f64,
    steps: usize,
) -> anyhow::Result<Row> {
    let n = nmpc.horizon();
    let ts = nmpc.sample_time();
    let cfg = SimConfig {
        start: StartConfig {
            speed_mps: speed,
            ..StartConfig::default()
        },
        ..SimConfig::default()
    };
    let mut world = World::new(car, track.clone(), &cfg).context("simulator")?;
    let mut reference = Reference::new(n);
    let mut s_hint = 0.0;
    let (mut wall, mut cpu, mut prep, mut fb) = (
        Vec::with_capacity(steps),
        Vec::with_capacity(steps),
        Vec::with_capacity(steps),
        Vec::with_capacity(steps),
    );
    let mut iters = Vec::with_capacity(steps);
    let mut not_solved = 0;
    let mut err_sum = 0.0;
    for i in 0..steps {
        let c = world.car();
        let (px, py) = if i == 0 {
            (c.x, c.y)
        } else {
            let x1 = nmpc.predicted_state(1);
            (x1[0], x1[1])
        };
        s_hint = track.project(Vec2::new(px, py), Some(s_hint)).s;
        fill_along_path(&mut reference, s_hint, ts, |s| centre(track, s), |_| speed);
        let m = Measurement {
            x: c.x,
            y: c.y,
            yaw: c.yaw,
            vx: c.vx,
            vy: c.vy,
            yaw_rate: c.yaw_rate,
        };
        let cpu0 = racecars_control::thread_cpu_seconds();
        let t0 = Instant::now();
        let prepared = nmpc.prepare(&reference);
        let r = nmpc.feedback(&m);
        let dt = t0.elapsed().as_secs_f64();
        let dcpu = racecars_control::thread_cpu_seconds() - cpu0;
        prepared.context("reference refused")?;
        wall.push(dt * 1e3);
        cpu.push(dcpu * 1e3);
        prep.push(r.timings.preparation.as_secs_f64() * 1e3);
        fb.push(r.timings.feedback.as_secs_f64() * 1e3);
        iters.push(r.qp_iterations as f64);
        if r.status != StepStatus::Solved {
            not_solved += 1;
        }
        let r0 = reference.stages()[0];
        err_sum += (r0.x - c.x).hypot(r0.y - c.y);
        world.command(&Command {
            seq: i as u64,
            steering: r.command.steering,
            duty_cycle: r.command.duty_cycle,
            estimate_seq: 0,
            issue_time: Timestamp::from_secs_f64(world.time()),
        });
        world.advance_to((i + 1) as f64 * ts);
    }
    let over = wall.iter().filter(|&&t| t > 5.0).count();
    for v in [&mut wall, &mut cpu, &mut prep, &mut fb, &mut iters] {
        v.sort_by(f64::total_cmp);
    }
    Ok(Row {
        model: M::NAME,
        n,
        steps,
        median_ms: percentile(&wall, 0.5),
        p99_ms: percentile(&wall, 0.99),
        max_ms: percentile(&wall, 1.0),
        cpu_median_ms: percentile(&cpu, 0.5),
        cpu_p99_ms: percentile(&cpu, 0.99),
        cpu_max_ms: percentile(&cpu, 1.0),
        over_5ms_pct: 100.0 * over as f64 / steps.max(1) as f64,
        preparation_median_ms: percentile(&prep, 0.5),
        feedback_median_ms: percentile(&fb, 0.5),
        qp_iterations_median: percentile(&iters, 0.5),
        qp_iterations_max: percentile(&iters, 1.0) as u32,
        not_solved,
        err_mean_m: err_sum / steps.max(1) as f64,
        off_track_steps: world.stats().off_track_steps,
    })
}

fn bench_nmpc(args: &NmpcArgs, out: &mut impl Write) -> anyhow::Result<()> {
    if let Some(cpu) = args.cpu {
        pin_to(cpu)?;
    }
    anyhow::ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed must be positive"
    );
    anyhow::ensure!(args.steps > 0, "--steps must be positive");
    let track = racecars_track::from_file(&args.track)
        .with_context(|| format!("loading {}", args.track.display()))?
        .track;
    let car = CarParams::from_file(&args.car)?;
    let base = Preset::from_file(&args.preset)?;
    let mut rows = Vec::new();
    for model in ["slip", "kinematic"] {
        for &n in &args.horizons {
            let mut preset = base.clone();
            preset.horizon = n;
            let row = if model == "slip" {
                run_one(
                    SlipNmpc::new(&car, &preset)?,
                    &car,
                    &track,
                    args.speed,
                    args.steps,
                )?
            } else {
                run_one(
                    KinematicNmpc::new(&car, &preset)?,
                    &car,
                    &track,
                    args.speed,
                    args.steps,
                )?
            };
            rows.push(row);
        }
    }
    let report = Report {
        track: args.track.display().to_string(),
        car: car.name.clone(),
        preset: base.name.clone(),
        reference: format!("centre line, constant {} m/s", args.speed),
        ts_s: base.sample_time_s,
        cpu_pinned: args.cpu,
        rows,
    };
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &report).context("writing JSON")?;
        writeln!(out)?;
        return Ok(());
    }
    writeln!(
        out,
        "NMPC step (prepare + feedback), closed loop on {} ({}), car {}, preset {} with N varied, Ts {} s, {} steps per row{}",
        report.track,
        report.reference,
        report.car,
        report.preset,
        report.ts_s,
        args.steps,
        args.cpu
            .map(|c| format!(", pinned to CPU {c}"))
            .unwrap_or_default()
    )?;
    writeln!(
        out,
        "{:<10} {:>3} | {:>7} {:>7} {:>7} | {:>7} {:>7} | {:>6} | {:>6} {:>6} | {:>5} {:>4} | {:>6} {:>7} {:>5}",
        "model",
        "N",
        "median",
        "p99",
        "max",
        "cpu med",
        "cpu p99",
        ">5ms",
        "prep",
        "fb",
        "QP it",
        "max",
        "failed",
        "E_rr mm",
        "off"
    )?;
    writeln!(
        out,
        "{:<10} {:>3} | {:>7} {:>7} {:>7} | {:>7} {:>7} | {:>6} | {:>6} {:>6} | {:>5} {:>4} | {:>6} {:>7} {:>5}",
        "", "", "ms", "ms", "ms", "ms", "ms", "%", "ms", "ms", "med", "", "steps", "", "steps"
    )?;
    for r in &report.rows {
        writeln!(
            out,
            "{:<10} {:>3} | {:>7.3} {:>7.3} {:>7.3} | {:>7.3} {:>7.3} | {:>6.2} | {:>6.3} {:>6.3} | {:>5.0} {:>4} | {:>6} {:>7.2} {:>5}",
            r.model,
            r.n,
            r.median_ms,
            r.p99_ms,
            r.max_ms,
            r.cpu_median_ms,
            r.cpu_p99_ms,
            r.over_5ms_pct,
            r.preparation_median_ms,
            r.feedback_median_ms,
            r.qp_iterations_median,
            r.qp_iterations_max,
            r.not_solved,
            1e3 * r.err_mean_m,
            r.off_track_steps
        )?;
    }
    Ok(())
}

/// Runs `vcu bench`.
pub fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    match &args.what {
        What::Nmpc(a) => bench_nmpc(a, out),
        What::Loop(a) => super::bench_loop::run(a, out),
        What::Avoid(a) => super::bench_avoid::bench_avoid(a, out),
        What::Step(a) => super::bench_avoid::bench_step(a, out),
        What::Soak(a) => super::bench_soak::run(a, out),
        What::Record(a) => super::bench_record::run(a, out),
        What::MinTime(a) => super::bench_min_time::run(a, out),
    }
}
