//! `vcu simulate`: simulator + planner + NMPC in one process, in lock-step, as fast as the
//! machine goes (no sockets): the closed loop for tests, experiments and researchers.
//!
//! Each control step (the preset's Ts): the car's true state (or the fake VPU's noisy one, with
//! `--sim-config`) goes to the controller; its command goes to the simulated car, which is then
//! integrated at 1 kHz for Ts. The plan is the global closed lap of the planner, made once at
//! start; its speed profile follows the preset: `profile = "constant"` -> the planner's
//! constant-speed mode at the target; `"optimal"` with `limit_mps` -> the velocity QP of eq 3.29
//! with that V_limit; `"optimal"` without a limit (the `race` preset) -> the forward/backward
//! minimum-time profile at the car's own limit.
//!
//! When the laps are done (or `--max-time` is reached) the car brakes to a standstill along its
//! line, as `vcu run` ends (the controller's finish mode), unless `--no-brake-at-end`; the
//! report's `braking` has the braking's time, distance and off-track steps.

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use racecars_control::{NmpcTracker, RunReport, Tracker};
use racecars_lab::lockstep::{
    AvoidReport, Extras, GridRequest, LoopOptions, LoopResult, Scenario, StartAt, run_loop,
};
use racecars_model::CarParams;
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use racecars_telemetry::Recorder;
use racecars_telemetry::vcu::VcuRecord;
use std::io::Write;
use std::path::PathBuf;

/// Which model the tracker runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelKind {
    /// The lateral-slip model of the thesis (8 states).
    Slip,
    /// The no-slip baseline (eq 2.16-2.19, 6 states with the actuators).
    Kinematic,
}

impl ModelKind {
    /// Its name in reports and recordings.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Slip => "slip",
            ModelKind::Kinematic => "kinematic",
        }
    }
}

/// Arguments of `vcu simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Track file.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Car parameter file.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// The simulated car, when it differs from `--car` (the one the planner and the NMPC know):
    /// model mismatch, e.g. a plant with combined slip (`configs/cars/orca_ellipse.toml`)
    /// under a controller that assumes pure slip.
    #[arg(long, value_name = "FILE")]
    pub plant_car: Option<PathBuf>,
    /// Controller preset: a name in configs/controllers/ or a file.
    #[arg(long, default_value = "constant_low")]
    pub preset: String,
    /// Laps to drive.
    #[arg(long, default_value_t = 3)]
    pub laps: u32,
    /// Tracker model.
    #[arg(long, value_enum, default_value = "slip")]
    pub model: ModelKind,
    /// Planner settings (configs/planner/*.toml); default: configs/planner/<preset>.toml when
    /// it exists, else the built-in defaults. The preset's speed mode overrides its
    /// `[speed] mode`.
    #[arg(long)]
    pub planner: Option<PathBuf>,
    /// Simulator settings (start pose, plant delay, battery, fake-VPU noise, obstacles).
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Where the car starts: on the planned line at the start (`line`, the default: a race
    /// starts on its racing line), or where the simulator settings put it (`config`: the
    /// `[start]` section, the centre line by default).
    #[arg(long, value_enum, default_value = "line")]
    pub start: StartAt,
    /// Feed the controller the fake VPU's estimates (noise, latency, dropouts of the sim
    /// config) instead of the true state.
    #[arg(long)]
    pub estimates: bool,
    /// With --estimates: the VCU's state estimator (`ekf`: the EKF with its default settings,
    /// fusing the fake VPU's poses with the commands; `vpu`, the default here: the fake VPU's
    /// estimate as it is, as before the EKF existed, so that earlier results reproduce).
    #[arg(long, value_enum)]
    pub estimator: Option<racecars_vcu_runtime::config::EstimatorKind>,
    /// Give up after this much simulated time, s (default: 60 s per lap).
    #[arg(long)]
    pub max_time: Option<f64>,
    /// Write every step (time, car, reference, command) to this CSV file.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Record every step to this MCAP file (Foxglove's schemas; `vcu replay`, `vcu report`
    /// and `vcu export` read it).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the live view and its e-stop on this address (port 0: any; the address and the
    /// token are printed on stderr); the run is then paced in real time. Loopback only unless
    /// --insecure.
    #[arg(long, value_name = "ADDR")]
    pub web: Option<std::net::SocketAddr>,
    /// With --web: serve a non-loopback address.
    #[arg(long)]
    pub insecure: bool,
    /// Replan over the horizon every step from the car's state (the receding-horizon QPs of
    /// section 3.2, joined to the global line) instead of following the global plan alone.
    #[arg(long)]
    pub replan: bool,
    /// Obstacle scene (configs/obstacles/*.toml): its cars replace the simulator settings'
    /// `[[obstacles]]`.
    #[arg(long)]
    pub obstacles: Option<PathBuf>,
    /// Obstacle-avoidance settings (default: configs/avoid/default.toml when it exists, else
    /// the built-in defaults). Avoidance runs whenever the scene has obstacles.
    #[arg(long)]
    pub avoid_config: Option<PathBuf>,
    /// Drive as if the track were empty even with obstacles (to see what avoidance prevents).
    #[arg(long)]
    pub no_avoid: bool,
    /// Write the avoidance's grid of one step (lines, nodes, occupied nodes, the new path, the
    /// narrowed borders, the horizon plan, the obstacles) and the obstacles' boxes along the
    /// run to this JSON file, for `vcu plot --grid` (Figures 5.3-5.6).
    #[arg(long)]
    pub grid_out: Option<PathBuf>,
    /// The step `--grid-out` shows (default: the first with an obstacle on the grid).
    #[arg(long)]
    pub grid_step: Option<u64>,
    /// Drive the preset's weights and horizon at this constant speed, m/s, capped where the
    /// car's tyres cannot hold it (the planner's `constant_capped`; the thesis's constant
    /// presets hold their target everywhere). The planner's settings are the preset's.
    #[arg(long)]
    pub speed: Option<f64>,
    /// Drive at this fraction of the car's speed limit, in (0, 1]: the plan's speed at every
    /// point scaled by it (as `vcu run --pace` drives a slower car of a race).
    #[arg(long, value_name = "F")]
    pub pace: Option<f64>,
    /// End on the step that completes the last lap, without braking to a standstill along
    /// the line first (the runs of figures made before the finish mode).
    #[arg(long)]
    pub no_brake_at_end: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The report of `vcu simulate`.
#[derive(Debug, serde::Serialize)]
pub struct SimulateReport {
    /// Preset name.
    pub preset: String,
    /// "slip" or "kinematic".
    pub model: &'static str,
    /// Horizon N.
    #[serde(rename = "N")]
    pub horizon: usize,
    /// Laps, errors, off-track steps, step times.
    #[serde(flatten)]
    pub run: RunReport,
    /// Control step time by the thread's CPU clock, ms.
    pub step_cpu_ms: racecars_control::Percentiles,
    /// Steps on a fallback (failed QP or refused reference).
    pub fallback_steps: u64,
    /// The planner's minimum-time lap estimate on its path, s.
    pub limit_lap_s: f64,
    /// The lap time of the plan's speed profile, s.
    pub plan_lap_s: f64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// Smallest distance between the car's body and any obstacle's body, m (none without
    /// obstacles).
    pub min_gap_m: Option<f64>,
    /// Steps with a threat on the grid (the horizon plan in narrowed borders was followed).
    pub avoidance_steps: u64,
    /// Avoidance's counters and the time of its step, ms (none when it is off).
    pub avoidance: Option<AvoidReport>,
    /// With a preset's `[track] violation_probability`: the promised border-violation rate
    /// per side against the observed one (none without).
    pub calibration: Option<racecars_lab::calibration::CalibrationReport>,
}

/// [`run_loop`] with the command's options; also returns the tracker's horizon.
fn drive<T: Tracker>(
    setup: &Scenario,
    tracker: T,
    args: &Args,
    max_time: f64,
    trace: Option<&mut dyn Write>,
    recorder: Option<&mut Recorder<VcuRecord>>,
    web: Option<&mut racecars_vcu_runtime::web::Publisher>,
) -> Result<(LoopResult, usize)> {
    let n = tracker.horizon();
    let opts = LoopOptions {
        laps: args.laps,
        max_time,
        estimates: args.estimates,
        replan: args.replan,
        grid: args.grid_out.as_ref().map(|p| GridRequest {
            step: args.grid_step,
            path: p.clone(),
        }),
        keep_path: false,
        brake_at_end: !args.no_brake_at_end,
    };
    let r = run_loop(setup, tracker, &opts, trace, recorder, web)?;
    Ok((r, n))
}

/// Run `vcu simulate`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    if args.laps == 0 {
        bail!("--laps must be at least 1");
    }
    let mut setup = Scenario::load_with(
        &args.track,
        &args.car,
        &args.preset,
        args.planner.as_deref(),
        args.sim_config.as_deref(),
        args.start,
        &Extras {
            scene: args.obstacles.clone(),
            avoid_config: args.avoid_config.clone(),
            no_avoid: args.no_avoid,
            always: false,
            exact_files: false,
            constant_speed: args.speed,
            pace: args.pace,
        },
    )?;
    if let Some(p) = &args.plant_car {
        setup.plant_car = Some(CarParams::from_file(p)?);
    }
    if args.estimator == Some(racecars_vcu_runtime::config::EstimatorKind::Ekf) {
        if !args.estimates {
            bail!("--estimator ekf fuses the fake VPU's poses: it needs --estimates");
        }
        setup.estimator = Some(racecars_estimation::EkfConfig::default());
    }
    let max_time = args.max_time.unwrap_or(60.0 * f64::from(args.laps));
    let mut trace_file = match &args.trace {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let trace = trace_file.as_mut().map(|w| w as &mut dyn Write);
    let mut recorder = match &args.record {
        Some(p) => Some(racecars_vcu_runtime::record::start(
            p,
            &setup,
            &racecars_vcu_runtime::record::SpecArgs {
                command: "simulate",
                model: args.model.name(),
                replan: args.replan,
                constant_speed: args.speed,
            },
            0,
        )?),
        None => None,
    };
    let mut web = args
        .web
        .map(|addr| {
            racecars_vcu_runtime::record::start_web(
                &setup,
                addr,
                args.insecure,
                "; paced in real time",
            )
        })
        .transpose()?;
    let wall = std::time::Instant::now();
    let (r, horizon) = match args.model {
        ModelKind::Slip => {
            let t = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
            drive(
                &setup,
                t,
                args,
                max_time,
                trace,
                recorder.as_mut(),
                web.as_mut(),
            )?
        }
        ModelKind::Kinematic => {
            let t = NmpcTracker::new(KinematicNmpc::new(&setup.car, &setup.preset)?);
            drive(
                &setup,
                t,
                args,
                max_time,
                trace,
                recorder.as_mut(),
                web.as_mut(),
            )?
        }
    };
    if let (Some(rec), Some(p)) = (recorder, &args.record) {
        racecars_vcu_runtime::record::finish(rec, p)?;
    }
    if let Some(w) = trace_file.as_mut() {
        w.flush()?;
    }
    let report = SimulateReport {
        preset: setup.preset.name.clone(),
        model: args.model.name(),
        horizon,
        run: r.run,
        step_cpu_ms: r.cpu,
        fallback_steps: r.fallbacks,
        limit_lap_s: setup.plan.limit_time,
        plan_lap_s: setup.plan.profile_time,
        sim_time_s: r.sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        min_gap_m: r.min_gap_m,
        avoidance_steps: r.avoidance.as_ref().map_or(0, |a| a.stats.avoidance_steps),
        avoidance: r.avoidance,
        calibration: r.calibration,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
    } else {
        print_table(&report, out)?;
    }
    Ok(())
}

pub use crate::output::write_lap_table;

fn print_table(r: &SimulateReport, out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "vcu simulate: preset {} on the {} model, N = {}",
        r.preset, r.model, r.horizon
    )?;
    write_lap_table(&r.run.laps, out)?;
    writeln!(out, "  completed laps        {}", r.run.completed_laps)?;
    writeln!(out, "  off-track steps       {}", r.run.off_track_steps)?;
    writeln!(out, "  collisions            {}", r.run.collisions)?;
    if let Some(b) = &r.run.braking {
        let line = crate::output::braking_line(b);
        writeln!(out, "  braking at the end    {line}")?;
    }
    if let Some(g) = r.min_gap_m {
        writeln!(out, "  min gap to obstacles  {:.4} m", g)?;
    }
    if let Some(c) = &r.calibration {
        writeln!(
            out,
            "  border margin         promised {:.4} per side, observed {:.4} (left {:.4}, right {:.4}; +- {:.4}) over {} stages, mean sigma {:.2} mm",
            c.violation_probability,
            c.observed,
            c.observed_left,
            c.observed_right,
            c.standard_error,
            c.samples,
            1e3 * c.sigma_mean_m
        )?;
    }
    if let Some(a) = &r.avoidance {
        writeln!(
            out,
            "  avoidance             {} steps on the grid, {} blocked, {} stopping, {} failed plans",
            a.stats.avoidance_steps,
            a.stats.blocked_steps,
            a.stats.stop_steps,
            a.stats.plan_failures
        )?;
        writeln!(
            out,
            "  avoid step [ms]       median {:.3}  p99 {:.3}   horizon plan median {:.3}  p99 {:.3}",
            a.avoid_ms.median, a.avoid_ms.p99, a.plan_ms.median, a.plan_ms.p99
        )?;
    }
    writeln!(
        out,
        "  max lateral offset    {:.3} m",
        r.run.max_lateral_offset_m
    )?;
    writeln!(out, "  fallback steps        {}", r.fallback_steps)?;
    writeln!(
        out,
        "  plan lap / limit lap  {:.3} s / {:.3} s",
        r.plan_lap_s, r.limit_lap_s
    )?;
    let s = r.run.step_ms;
    writeln!(
        out,
        "  step time [ms]        median {:.3}  p99 {:.3}  max {:.3} (CPU median {:.3}  p99 {:.3})",
        s.median, s.p99, s.max, r.step_cpu_ms.median, r.step_cpu_ms.p99
    )?;
    writeln!(
        out,
        "  simulated / wall     {:.2} s / {:.2} s",
        r.sim_time_s, r.wall_time_s
    )?;
    Ok(())
}
