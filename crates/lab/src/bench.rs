//! Benchmark scenarios of `vcu bench` that run in-process.
//!
//! `nmpc`: the NMPC's step time (preparation + feedback) in closed loop on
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

use anyhow::Context;
use racecars_closed_loop::centre;
use racecars_model::CarParams;
use racecars_nmpc::reference::fill_along_path;
use racecars_nmpc::{
    KinematicNmpc, Measurement, Nmpc, Preset, Reference, SlipNmpc, StepStatus, TrackingModel,
};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::config::StartConfig;
use racecars_simulator::{SimConfig, World};
use racecars_track::{Track, Vec2};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// What `vcu bench nmpc` runs.
#[derive(Debug, Clone)]
pub struct NmpcBench {
    /// Track file.
    pub track: PathBuf,
    /// Car parameter file.
    pub car: PathBuf,
    /// Controller preset (its N is replaced by each of the benchmark's).
    pub preset: PathBuf,
    /// Reference speed along the centre line, m/s.
    pub speed: f64,
    /// Control steps per row.
    pub steps: usize,
    /// Horizons to run.
    pub horizons: Vec<usize>,
    /// The CPU the benchmark thread is pinned to (reported).
    pub cpu: Option<usize>,
}

/// Nearest-rank percentile of sorted values (NaN for none).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// One row: a model at one horizon, with or without the track's borders as rows of the QP.
#[derive(Debug, Serialize)]
pub struct Row {
    /// `slip` or `kinematic`.
    pub model: &'static str,
    /// The horizon.
    #[serde(rename = "N")]
    pub n: usize,
    /// Whether the track's borders were rows of the QP (filled every step at the predicted
    /// stages, as the controller does).
    pub borders: bool,
    /// Steps whose plan accepted a border violation (a soft slack above 0.1 mm).
    pub border_slack_steps: usize,
    /// Steps timed.
    pub steps: usize,
    /// Wall-clock step time, ms: median, p99, max.
    pub median_ms: f64,
    /// See `median_ms`.
    pub p99_ms: f64,
    /// See `median_ms`.
    pub max_ms: f64,
    /// The thread's CPU time per step, ms: median, p99, max.
    pub cpu_median_ms: f64,
    /// See `cpu_median_ms`.
    pub cpu_p99_ms: f64,
    /// See `cpu_median_ms`.
    pub cpu_max_ms: f64,
    /// Share of steps over 5 ms (wall clock), %.
    pub over_5ms_pct: f64,
    /// The preparation phase's median, ms.
    pub preparation_median_ms: f64,
    /// The feedback phase's median, ms.
    pub feedback_median_ms: f64,
    /// QP iterations per step: median and max.
    pub qp_iterations_median: f64,
    /// See `qp_iterations_median`.
    pub qp_iterations_max: u32,
    /// Steps not solved (fallback or stop).
    pub not_solved: usize,
    /// Mean distance between the reference's stage 0 and the car [m] (a sanity check).
    pub err_mean_m: f64,
    /// Plant steps off the track.
    pub off_track_steps: u64,
}

/// The benchmark's report.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The track file.
    pub track: String,
    /// The car's name.
    pub car: String,
    /// The preset's name.
    pub preset: String,
    /// What the reference is.
    pub reference: String,
    /// Sample time, s.
    pub ts_s: f64,
    /// The CPU the thread was pinned to.
    pub cpu_pinned: Option<usize>,
    /// One row per model and horizon.
    pub rows: Vec<Row>,
}

/// One closed-loop run; returns the row.
fn run_one<M: TrackingModel<NX>, const NX: usize>(
    mut nmpc: Nmpc<M, NX>,
    car: &CarParams,
    track: &Track,
    speed: f64,
    steps: usize,
    borders: bool,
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
    let mut slack_steps = 0;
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
        if borders {
            // As the controller does: at each stage's predicted position (the last plan one
            // sample on), the reference's before the first plan.
            let mut hint = s_hint;
            for k in 0..=n {
                let p = if i == 0 {
                    let r = reference.stages()[k];
                    Vec2::new(r.x, r.y)
                } else {
                    let x = nmpc.predicted_state((k + 1).min(n));
                    Vec2::new(x[0], x[1])
                };
                let (b, s) = racecars_control::stage_border(track, p, hint);
                hint = s;
                reference.borders_mut()[k] = b;
            }
        }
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
        if r.border_slack_m > 1e-4 {
            slack_steps += 1;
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
        borders,
        border_slack_steps: slack_steps,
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

/// Run the benchmark: every model at every horizon.
pub fn nmpc(args: &NmpcBench) -> anyhow::Result<Report> {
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
            for borders in [false, true] {
                let mut preset = base.clone();
                preset.horizon = n;
                preset.track.enabled = borders;
                let row = if model == "slip" {
                    run_one(
                        SlipNmpc::new(&car, &preset)?,
                        &car,
                        &track,
                        args.speed,
                        args.steps,
                        borders,
                    )?
                } else {
                    run_one(
                        KinematicNmpc::new(&car, &preset)?,
                        &car,
                        &track,
                        args.speed,
                        args.steps,
                        borders,
                    )?
                };
                rows.push(row);
            }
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
    Ok(report)
}
