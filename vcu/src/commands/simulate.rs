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

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use racecars_avoid::AvoidConfig;
use racecars_control::{
    CarMeasurement, Controller, NmpcTracker, RunReport, RunStats, Tracker, controller,
};
use racecars_model::CarParams;
use racecars_nmpc::{KinematicNmpc, Preset, SlipNmpc, SpeedProfile};
use racecars_planner::{GlobalPlanner, PlannerConfig, Reference, SpeedMode, VehicleLimits};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::SceneConfig;
use racecars_simulator::{SimConfig, World};
use racecars_telemetry::Recorder;
use racecars_telemetry::vcu::VcuRecord;
use racecars_track::Track;
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Where the simulated car starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StartAt {
    /// On the plan at the start/finish line (s = 0), along its heading.
    Line,
    /// As the simulator settings say.
    Config,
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
    pub estimator: Option<crate::commands::run::config::EstimatorKind>,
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
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Resolve a preset name to configs/controllers/NAME.toml, or take it as a path.
pub fn preset_path(name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.extension().is_some() || p.components().count() > 1 {
        p.to_path_buf()
    } else {
        Path::new("configs/controllers").join(format!("{name}.toml"))
    }
}

/// The planner settings file a preset uses: `base`, else configs/planner/<preset>.toml when
/// it exists, else none (the built-in defaults).
pub fn planner_file(base: Option<&Path>, preset: &Preset) -> Option<PathBuf> {
    let own = Path::new("configs/planner").join(format!("{}.toml", preset.name));
    base.map(Path::to_path_buf)
        .or_else(|| own.exists().then_some(own))
}

/// The planner settings for a preset: `base`, else configs/planner/<preset>.toml when it
/// exists, else the defaults; with the preset's speed profile (see the module documentation).
pub fn planner_config(base: Option<&Path>, preset: &Preset) -> Result<PlannerConfig> {
    planner_config_from(planner_file(base, preset).as_deref(), preset)
}

/// The planner settings from exactly this file (none: the defaults) with the preset's speed
/// profile.
fn planner_config_from(file: Option<&Path>, preset: &Preset) -> Result<PlannerConfig> {
    let mut cfg = match file {
        Some(p) => PlannerConfig::from_file(p)?,
        None => PlannerConfig::default(),
    };
    match preset.speed {
        SpeedProfile::Constant { target_mps } => {
            cfg.speed.mode = SpeedMode::Constant;
            cfg.speed.constant_speed_mps = target_mps;
        }
        SpeedProfile::Optimal { limit_mps: Some(v) } => {
            cfg.speed.mode = SpeedMode::Qp;
            cfg.speed.v_limit_mps = Some(v);
        }
        // The quasi-steady limit profile stays for the receding horizon and obstacles; the
        // global plan is the minimum-time lap (`Setup::load_with`).
        SpeedProfile::Optimal { limit_mps: None } | SpeedProfile::MinTime => {
            cfg.speed.mode = SpeedMode::Limit
        }
    }
    Ok(cfg)
}

/// Where the plan crosses the start line, in the simulator's `[start]` terms: arc length,
/// offset to the right of the centre line and heading relative to the track's tangent.
pub fn start_on_line(reference: &Reference, track: &Track) -> (f64, f64, f64) {
    let p = reference.at_time(reference.time_at_s(0.0));
    let pr = track.project(racecars_track::Vec2::new(p.x, p.y), Some(0.0));
    let t = track.tangent(pr.s);
    let dphi = p.phi - t.y.atan2(t.x);
    let heading = dphi - std::f64::consts::TAU * (dphi / std::f64::consts::TAU).round();
    (pr.s, pr.offset, heading)
}

/// Everything a lock-step run needs, loaded and checked.
pub struct Setup {
    /// The car.
    pub car: CarParams,
    /// The track.
    pub track: Track,
    /// The controller preset.
    pub preset: Preset,
    /// The global plan's reference.
    pub reference: Reference,
    /// Simulator settings.
    pub sim: SimConfig,
    /// The global plan.
    pub plan: racecars_planner::Plan,
    /// The planner settings it was made with.
    pub planner_config: PlannerConfig,
    /// The car's limits as the planner sees them.
    pub limits: VehicleLimits,
    /// Obstacle-avoidance settings, when avoidance is on.
    pub avoid: Option<AvoidConfig>,
    /// The files it was loaded from, by role (`track`, `car`, `preset`, `planner`, `avoid`;
    /// a role without a file used the built-in defaults): what a recording attaches.
    pub files: Vec<(&'static str, PathBuf)>,
    /// The simulated car when it differs from the car the controller knows (a sim-to-real
    /// scenario: model mismatch); none: the same car.
    pub plant_car: Option<CarParams>,
    /// The EKF's settings when the VCU estimates the state with it (`vcu run`'s
    /// `[estimator]`, `vcu simulate --estimator ekf`); none: the pass-through.
    pub estimator: Option<racecars_estimation::EkfConfig>,
}

impl Setup {
    /// A receding-horizon planner for this track and plan (issue 3's horizon planner).
    fn horizon_planner(&self) -> Result<racecars_planner::HorizonPlanner> {
        let weights = racecars_planner::GeometryWeights::for_track(
            &self.track,
            self.plan.lambda,
            self.planner_config.geometry.spacing_m,
        )?;
        Ok(racecars_planner::HorizonPlanner::new(
            &self.track,
            &self.planner_config,
            &self.limits,
            weights,
        )?)
    }

    /// A receding-horizon replanner towards the global plan.
    pub fn replanner(&self) -> Result<racecars_control::Replanner> {
        Ok(racecars_control::Replanner::new(
            self.horizon_planner()?,
            self.plan.clone(),
            self.planner_config.speed.v_min_mps,
        ))
    }

    /// Obstacle avoidance with its own horizon planner, when it is on.
    pub fn avoidance(&self) -> Result<Option<racecars_control::Avoidance>> {
        let Some(cfg) = &self.avoid else {
            return Ok(None);
        };
        let pc = &self.planner_config;
        let horizon = racecars_avoid::HorizonSpec {
            samples: pc.horizon.samples,
            spacing_m: pc.horizon.spacing_m,
        };
        let margin = 0.5 * self.limits.car_width + pc.geometry.safety_margin_m;
        let avoider = racecars_avoid::Avoider::new(
            cfg,
            self.car.body.length_m,
            self.car.body.width_m,
            margin,
            self.limits.a_y_max,
            horizon.samples,
        );
        let mut limits = self.limits.clone();
        limits.a_y_max *= cfg.plan_a_y_scale;
        let weights = racecars_planner::GeometryWeights::for_track(
            &self.track,
            self.plan.lambda,
            pc.geometry.spacing_m,
        )?;
        let planner = racecars_planner::HorizonPlanner::new(&self.track, pc, &limits, weights)?;
        Ok(Some(racecars_control::Avoidance::new(
            avoider,
            planner,
            horizon,
            self.plan.clone(),
            &self.car,
            pc.speed.v_min_mps,
        )))
    }

    /// The simulated world, with the plan as the racing line of obstacles that drive it.
    pub fn world(&self) -> Result<World> {
        let points: Vec<(f64, f64, f64)> =
            self.plan.points.iter().map(|p| (p.x, p.y, p.vx)).collect();
        let line = racecars_simulator::RacingLine::from_points(&self.track, &points)
            .map_err(|e| anyhow::anyhow!("the plan as a racing line: {e}"))?;
        Ok(World::with_racing_line(
            self.plant_car.as_ref().unwrap_or(&self.car),
            self.track.clone(),
            &self.sim,
            Some(line),
        )?)
    }
}

/// The avoidance settings file: `file`, else configs/avoid/default.toml when it exists, else
/// none (the built-in defaults).
pub fn avoid_file(file: Option<&Path>) -> Option<PathBuf> {
    let own = Path::new("configs/avoid/default.toml");
    file.map(Path::to_path_buf)
        .or_else(|| own.exists().then(|| own.to_path_buf()))
}

impl Setup {
    /// Load car, track, preset, planner and simulator settings; plan the lap.
    pub fn load(
        track: &Path,
        car: &Path,
        preset: &str,
        planner: Option<&Path>,
        sim: Option<&Path>,
        start: StartAt,
    ) -> Result<Setup> {
        Self::load_with(track, car, preset, planner, sim, start, &Extras::default())
    }

    /// [`Setup::load`] with an obstacle scene and the avoidance settings.
    #[allow(clippy::too_many_arguments)]
    pub fn load_with(
        track: &Path,
        car: &Path,
        preset: &str,
        planner: Option<&Path>,
        sim: Option<&Path>,
        start: StartAt,
        extras: &Extras,
    ) -> Result<Setup> {
        let mut files = vec![
            ("track", track.to_path_buf()),
            ("car", car.to_path_buf()),
            ("preset", preset_path(preset)),
        ];
        let car = CarParams::from_file(car)?;
        let track = racecars_track::from_file(track)?.track;
        let mut preset = Preset::from_file(preset_path(preset))?;
        if let Some(v) = extras.constant_speed {
            anyhow::ensure!(
                v.is_finite() && v > 0.0 && v <= 10.0,
                "--speed must be in (0, 10] m/s, got {v}"
            );
            preset.speed = SpeedProfile::Constant { target_mps: v };
        }
        let planner_file = if extras.exact_files {
            planner.map(Path::to_path_buf)
        } else {
            planner_file(planner, &preset)
        };
        let mut pcfg = planner_config_from(planner_file.as_deref(), &preset)?;
        files.extend(planner_file.map(|p| ("planner", p)));
        // `--speed`: a constant target the car can hold, capped where its tyres cannot.
        pcfg.speed.constant_capped |= extras.constant_speed.is_some();
        if let Some(p) = extras.pace {
            anyhow::ensure!(
                p.is_finite() && p > 0.0 && p <= 1.0,
                "the pace must be in (0, 1], got {p}"
            );
            // Every point's speed limit scaled by the pace: V_max(kappa) of eq 3.30 is
            // min(sqrt(a_y,max / |kappa|), V_limit), so a_y,max by its square, V_limit by it.
            let base = VehicleLimits::new(&car, &pcfg.speed)?;
            pcfg.speed.a_y_max_mps2 = Some(base.a_y_max * p * p);
            pcfg.speed.v_limit_mps = Some(base.v_limit * p);
        }
        let limits = VehicleLimits::new(&car, &pcfg.speed)?;
        let mut gp = GlobalPlanner::new(&pcfg, &limits);
        let mut plan = gp.plan_track(&track).context("planning the lap")?;
        if preset.speed == SpeedProfile::MinTime {
            anyhow::ensure!(
                extras.pace.is_none(),
                "--pace does not apply to a min_time preset (its plan is the car's own optimum)"
            );
            let sol = racecars_mintime::solve(&track, &car, &pcfg.min_time)
                .context("the minimum-time lap")?;
            anyhow::ensure!(
                sol.max_violation < 1e-4,
                "the minimum-time lap violates its constraints by {:.2e} after {} SQP iterations",
                sol.max_violation,
                sol.iterations
            );
            tracing::info!(
                lap_s = sol.lap_time,
                iterations = sol.iterations,
                converged = sol.converged,
                solve_s = sol.solve_s,
                "minimum-time plan"
            );
            let lambda = plan.lambda;
            plan = sol.to_plan(&track);
            // The receding horizon's geometry objective (obstacles) keeps the planner's mix.
            plan.lambda = lambda;
        }
        let reference = Reference::new(&plan, pcfg.speed.v_min_mps)?;
        let mut sim = match sim {
            Some(p) => SimConfig::from_file(p)?,
            None => SimConfig::default(),
        };
        if start == StartAt::Line {
            (sim.start.s_m, sim.start.offset_m, sim.start.heading_rad) =
                start_on_line(&reference, &track);
        }
        if let Some(scene) = &extras.scene {
            sim.obstacles = SceneConfig::from_file(scene)?.obstacles;
        }
        let avoid = if (sim.obstacles.is_empty() && !extras.always) || extras.no_avoid {
            None
        } else {
            let file = if extras.exact_files {
                extras.avoid_config.clone()
            } else {
                avoid_file(extras.avoid_config.as_deref())
            };
            let cfg = match &file {
                Some(p) => AvoidConfig::from_file(p)?,
                None => AvoidConfig::default(),
            };
            files.extend(file.map(|p| ("avoid", p)));
            Some(cfg)
        };
        Ok(Setup {
            car,
            track,
            preset,
            reference,
            sim,
            plan,
            planner_config: pcfg,
            limits,
            avoid,
            files,
            plant_car: None,
            estimator: None,
        })
    }
}

/// The options of `vcu simulate` beyond car, track and preset (obstacles, avoidance, a
/// constant speed), for it and the tools built on it.
#[derive(Debug, Clone, Default)]
pub struct Extras {
    /// Drive the preset at this constant speed instead of its own profile, m/s.
    pub constant_speed: Option<f64>,
    /// Drive at this fraction of the car's speed limit (`vcu run --pace`, `vcu simulate
    /// --pace`).
    pub pace: Option<f64>,
    /// Scene file replacing the simulator settings' obstacles.
    pub scene: Option<PathBuf>,
    /// Avoidance settings file.
    pub avoid_config: Option<PathBuf>,
    /// Drive as if the track were empty.
    pub no_avoid: bool,
    /// Avoid even when the simulator settings have no obstacles (`vcu run`: they come with
    /// the estimates).
    pub always: bool,
    /// Use exactly the planner and avoidance files given (none: the built-in defaults), with
    /// no look-up of configs/planner/<preset>.toml or configs/avoid/default.toml (`vcu
    /// replay`: the recording says which files there were).
    pub exact_files: bool,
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
}

/// Avoidance in a `vcu simulate` report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AvoidReport {
    /// Counters.
    #[serde(flatten)]
    pub stats: racecars_control::AvoidStats,
    /// The avoider's step (threats, grid, DP, borders), ms over all steps.
    pub avoid_ms: racecars_control::Percentiles,
    /// The horizon plan in the narrowed borders, ms over the steps with a threat.
    pub plan_ms: racecars_control::Percentiles,
}

/// The simulated car's true state as the controller takes it.
pub fn measured(c: &racecars_simulator::CarState) -> CarMeasurement {
    CarMeasurement {
        x: c.x,
        y: c.y,
        yaw: c.yaw,
        vx: c.vx,
        vy: c.vy,
        yaw_rate: c.yaw_rate,
        steering: c.steering,
        duty_cycle: c.duty_cycle,
    }
}

/// How [`run_loop`] runs.
pub struct LoopOptions {
    /// Laps to drive.
    pub laps: u32,
    /// Give up after this much simulated time, s.
    pub max_time: f64,
    /// Feed the fake VPU's estimates instead of the truth (through the setup's estimator).
    pub estimates: bool,
    /// Replan over the horizon every step.
    pub replan: bool,
    /// Write one step's avoidance grid.
    pub grid: Option<GridRequest>,
    /// Keep the true state of every step in [`LoopResult::path`].
    pub keep_path: bool,
}

/// Which step's avoidance grid to write, and where.
pub struct GridRequest {
    /// The step (none: the first with an obstacle on the grid).
    pub step: Option<u64>,
    /// The JSON file.
    pub path: PathBuf,
}

/// The avoidance's state after one step, as JSON for `vcu plot --grid`: the grid (lines,
/// nodes, free or occupied, the new path's node), the narrowed borders of the planner's
/// samples, the horizon plan, the car and the obstacles.
fn grid_snapshot<T: Tracker>(
    setup: &Setup,
    ctl: &Controller<T>,
    step: u64,
    t: f64,
    m: &CarMeasurement,
    s: f64,
    obstacles: &[racecars_avoid::ObstacleState],
) -> serde_json::Value {
    let Some(a) = ctl.avoidance() else {
        return serde_json::json!({ "step": step, "t": t });
    };
    let av = a.avoider();
    let n = av.config().nodes;
    let track = &setup.track;
    let mut nodes = Vec::new();
    let mut path = Vec::new();
    for (k, line) in av.lines().iter().enumerate() {
        for j in 0..n {
            let p = av.node_positions()[k * n + j];
            nodes.push(serde_json::json!([p.x, p.y, line.free & (1 << j) != 0]));
        }
        if k < av.outcome().path_lines {
            let p = av.node_positions()[k * n + line.path_node];
            path.push([p.x, p.y]);
        }
    }
    let pc = &setup.planner_config;
    let margin = 0.5 * setup.limits.car_width + pc.geometry.safety_margin_m;
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for i in 0..pc.horizon.samples {
        let si = s + i as f64 * pc.horizon.spacing_m;
        let smp = track.sample(si);
        let w = smp.width_left + smp.width_right;
        let (mut lo, mut hi) = (margin / w, 1.0 - margin / w);
        if let Some(nw) = av.outcome().narrowings.iter().find(|nw| nw.index == i) {
            (lo, hi) = (nw.lo, nw.hi);
        }
        let (r, l) = (smp.point_at(lo), smp.point_at(hi));
        right.push([r.x, r.y]);
        left.push([l.x, l.y]);
    }
    let plan: Vec<[f64; 2]> = a.last_plan().points.iter().map(|p| [p.x, p.y]).collect();
    let boxes: Vec<[f64; 5]> = obstacles
        .iter()
        .map(|o| [o.x, o.y, o.yaw, o.length, o.width])
        .collect();
    serde_json::json!({
        "step": step,
        "t": t,
        "car": [m.x, m.y, m.yaw, setup.car.body.length_m, setup.car.body.width_m],
        "nodes": nodes,
        "nodes_per_line": n,
        "path": path,
        "border_left": left,
        "border_right": right,
        "plan": plan,
        "obstacles": boxes,
        "blocked": av.outcome().blocked.map(|b| b.stop_s),
    })
}

/// What [`run_loop`] measured.
pub struct LoopResult {
    /// Laps, errors, step times.
    pub run: RunReport,
    /// Control step CPU time, ms.
    pub cpu: racecars_control::Percentiles,
    /// Steps on a fallback.
    pub fallbacks: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Smallest body gap to an obstacle, m.
    pub min_gap_m: Option<f64>,
    /// Avoidance, when on.
    pub avoidance: Option<AvoidReport>,
    /// With [`LoopOptions::keep_path`]: after each step, the time and the true state (t, x,
    /// y, yaw, v_x, v_y, yaw rate) and whether the car was off the track.
    pub path: Vec<([f64; 7], bool)>,
}

/// Run the closed loop with `tracker` until `laps` laps or `max_time`.
pub fn run_loop<T: Tracker>(
    setup: &Setup,
    tracker: T,
    opts: &LoopOptions,
    mut trace: Option<&mut dyn Write>,
    mut recorder: Option<&mut Recorder<VcuRecord>>,
    mut web: Option<&mut crate::web::Publisher>,
) -> Result<LoopResult> {
    let LoopOptions {
        laps,
        max_time,
        estimates,
        replan,
        ref grid,
        keep_path,
    } = *opts;
    let mut path = Vec::new();
    let grid = grid.as_ref();
    let ts = tracker.ts();
    let mut world = setup.world()?;
    let (s0, _) = world.car_on_track();
    let mut stats = RunStats::new(setup.track.length(), 0.0, s0, laps as usize + 1);
    let mut cpu = racecars_control::Histogram::new();
    let mut avoid_h = racecars_control::Histogram::new();
    let mut plan_h = racecars_control::Histogram::new();
    let mut ctl = Controller::new(tracker, setup.reference.clone(), &setup.car);
    if replan {
        ctl = ctl.with_replanner(setup.replanner()?);
    }
    if let Some(a) = setup.avoidance()? {
        ctl = ctl.with_avoidance(a);
    }
    let mut obstacles = Vec::with_capacity(racecars_avoid::MAX_OBSTACLES);
    let mut snapshot: Option<serde_json::Value> = None;
    let mut obstacle_track: Vec<[f64; 6]> = Vec::new();
    let mut fallbacks = 0u64;
    let mut seq = 0u64;
    let mut last_estimate: Option<(CarMeasurement, racecars_protocol::ObstacleList)> = None;
    // The fake VPU stamps simulated time: the capture time is on the step clock already.
    let mut filter = crate::estimator::StateFilter::new(&setup.car, setup.estimator);
    let geom = super::record::BorderGeometry::of(setup);
    // One record a step, filled once, then copied to the recorder and the web view.
    let mut scratch = (recorder.is_some() || web.is_some())
        .then(|| Box::new(super::record::new_record(setup, ctl.tracker().horizon())));
    // With a web view the run is paced in real time, so that a person can watch it.
    let wall_start = std::time::Instant::now();
    let mut last_steering = setup.car.limits.steering_rad.clamp(0.0);
    let mut was_stopped = false;
    if let Some(w) = trace.as_deref_mut() {
        writeln!(
            w,
            "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,yaw_rate_radps,x_ref_m,y_ref_m,v_ref_mps,steering_rad,duty_cycle,s_m,offset_m,e_rr_m,step_ms,avoid_active,avoid_blocked,avoid_stop,gap_m,off_track,obstacle_x_m,obstacle_y_m"
        )?;
    }
    while stats.completed_laps() < laps as usize && world.time() < max_time {
        let t = world.time();
        let car = world.car();
        let truth = measured(&car);
        let m = if estimates {
            while let Some(e) = world.pop_estimate() {
                filter.on_estimate(&e, e.capture_time.as_secs_f64());
                let m = CarMeasurement::from_estimate(&e, truth.steering, truth.duty_cycle);
                last_estimate = Some((m, e.obstacles));
            }
            match &last_estimate {
                Some((m, list)) => {
                    racecars_control::obstacles_into(list, &mut obstacles);
                    filter.state(t, m)
                }
                None => {
                    racecars_control::obstacles_into(world.obstacle_list(), &mut obstacles);
                    truth
                }
            }
        } else {
            racecars_control::obstacles_into(world.obstacle_list(), &mut obstacles);
            truth
        };
        // The web view's e-stop: D = 0 with the steering held, the controller idle (as in `vcu
        // run`), latched until released; the controller starts afresh after it.
        let estop = web.as_deref().is_some_and(crate::web::Publisher::estop);
        let step_start = std::time::Instant::now();
        let out = if estop {
            racecars_control::StepOutcome {
                answer: racecars_control::TrackerAnswer {
                    steering: last_steering,
                    duty_cycle: setup.car.limits.duty_cycle.clamp(0.0),
                    ..Default::default()
                },
                ..Default::default()
            }
        } else {
            if was_stopped {
                ctl.reset();
            }
            ctl.step(t, &m, &setup.track, &obstacles)
        };
        was_stopped = estop;
        let step_s = step_start.elapsed().as_secs_f64();
        if let Some(g) = grid {
            if seq.is_multiple_of(50) {
                for o in world.obstacle_list().iter() {
                    obstacle_track.push([t, o.pose.x, o.pose.y, o.pose.yaw, o.length, o.width]);
                }
            }
            let wanted = g.step.map_or(out.avoid.active, |k| k == seq);
            if snapshot.is_none() && wanted {
                snapshot = Some(grid_snapshot(setup, &ctl, seq, t, &m, out.s, &obstacles));
            }
        }
        fallbacks += u64::from(out.answer.fallback);
        cpu.record(out.answer.cpu_s);
        avoid_h.record(out.avoid.avoid_s);
        if out.avoid.active {
            plan_h.record(out.avoid.plan_s);
        }
        seq += 1;
        if let Some(w) = web.as_deref_mut() {
            if estop {
                w.stop_sent();
            } else {
                w.released();
            }
        }
        let (steering, duty_cycle) = (out.answer.steering, out.answer.duty_cycle);
        last_steering = steering;
        filter.on_command(t, steering, duty_cycle);
        world.command(&Command {
            seq,
            steering,
            duty_cycle,
            estimate_seq: seq,
            issue_time: Timestamp::from_secs_f64(t),
        });
        let collisions = world.stats().collisions;
        world.advance_to(t + ts);
        let new_collisions = world.stats().collisions - collisions;
        if keep_path {
            let c = world.car();
            path.push((
                [world.time(), c.x, c.y, c.yaw, c.vx, c.vy, c.yaw_rate],
                world.is_off_track(),
            ));
        }
        if let Some(slot) = scratch.as_deref_mut() {
            let st = &mut slot.step;
            st.step = seq - 1;
            st.t_s = t;
            st.driving = !estop;
            st.measured = super::record::state(&m);
            st.latency_s = None;
            st.state = st.measured;
            st.frame_seq = 0;
            st.capture_time_ns = 0;
            super::record::obstacles_into(&obstacles, &mut st.obstacles);
            st.overrun = false;
            st.command = racecars_telemetry::CommandRecord {
                seq,
                steering,
                duty_cycle,
                estimate_seq: seq,
            };
            st.off_track = world.is_off_track();
            st.truth = Some(super::record::state(&measured(&world.car())));
            filter.take_received(&mut st.received, &mut st.received_dropped);
            super::record::fill_controller(slot, &geom, &setup.track, &ctl, &out);
            let ph = &mut slot.step.phases_ms;
            ph.step = step_s * 1e3;
            ph.reference = (ph.step - ph.prepare - ph.feedback - ph.avoid - ph.plan).max(0.0);
            // Lock-step: wait for the writer rather than lose a record.
            if let Some(r) = recorder.as_deref_mut()
                && let Some(mut buf) = r.slot_waiting()
            {
                buf.copy_from(slot);
                r.commit(buf);
            }
            if let Some(w) = web.as_deref_mut() {
                let laps = stats.laps();
                let counters = crate::web::counters(0, 0, 0, 0, 0, seq, 0, 0);
                w.publish(|s| {
                    s.record.copy_from(slot);
                    s.laps.clear();
                    let n = laps.len().min(s.laps.capacity());
                    s.laps.extend_from_slice(&laps[..n]);
                    s.counters = counters;
                });
            }
        }
        filter.clear_received();
        if web.is_some() {
            let due = wall_start + std::time::Duration::from_secs_f64(world.time());
            if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        // The step is judged where the car really is (truth), not where the estimate says.
        let (s_true, off_true) = world.car_on_track();
        let judged = racecars_control::StepOutcome {
            s: s_true,
            offset: off_true,
            ..out
        };
        controller::record(
            &mut stats,
            world.time(),
            &judged,
            world.is_off_track(),
            new_collisions,
        );
        if let Some(w) = trace.as_deref_mut() {
            let r = ctl.last_reference().first().copied().unwrap_or_default();
            // The obstacle nearest the car (its centre), for plots of a pass.
            let nearest = world.obstacle_list().iter().min_by(|a, b| {
                let d =
                    |o: &racecars_protocol::Obstacle| (o.pose.x - car.x).hypot(o.pose.y - car.y);
                d(a).total_cmp(&d(b))
            });
            writeln!(
                w,
                "{:.3},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.5},{:.5},{:.4},{},{},{},{:.4},{},{:.5},{:.5}",
                t,
                car.x,
                car.y,
                car.yaw,
                car.vx,
                car.vy,
                car.yaw_rate,
                r.x,
                r.y,
                r.vx,
                out.answer.steering,
                out.answer.duty_cycle,
                out.s,
                out.offset,
                out.e_rr,
                (out.answer.prepare_s + out.answer.feedback_s) * 1e3,
                u8::from(out.avoid.active),
                u8::from(out.avoid.blocked),
                u8::from(out.avoid.stop),
                world.gap().unwrap_or(f64::INFINITY),
                u8::from(world.is_off_track()),
                nearest.map_or(f64::NAN, |o| o.pose.x),
                nearest.map_or(f64::NAN, |o| o.pose.y),
            )?;
        }
    }
    if let Some(g) = grid {
        let mut v = snapshot.with_context(|| match g.step {
            Some(k) => format!("--grid-step {k}: the run ended before that step"),
            None => "--grid-out: no step had an obstacle on the grid".to_string(),
        })?;
        v["obstacle_track"] = serde_json::json!(obstacle_track);
        std::fs::write(&g.path, serde_json::to_string(&v)?)
            .with_context(|| format!("writing {}", g.path.display()))?;
    }
    let avoidance = ctl.avoidance().map(|a| AvoidReport {
        stats: *a.stats(),
        avoid_ms: (&avoid_h).into(),
        plan_ms: (&plan_h).into(),
    });
    Ok(LoopResult {
        run: stats.report(),
        cpu: racecars_control::Percentiles::from(&cpu),
        fallbacks,
        sim_time: world.time(),
        min_gap_m: world.stats().min_gap_m,
        avoidance,
        path,
    })
}

/// [`run_loop`] with the command's options; also returns the tracker's horizon.
fn drive<T: Tracker>(
    setup: &Setup,
    tracker: T,
    args: &Args,
    max_time: f64,
    trace: Option<&mut dyn Write>,
    recorder: Option<&mut Recorder<VcuRecord>>,
    web: Option<&mut crate::web::Publisher>,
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
    };
    let r = run_loop(setup, tracker, &opts, trace, recorder, web)?;
    Ok((r, n))
}

/// Run `vcu simulate`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    if args.laps == 0 {
        bail!("--laps must be at least 1");
    }
    let mut setup = Setup::load_with(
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
    if args.estimator == Some(crate::commands::run::config::EstimatorKind::Ekf) {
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
        Some(p) => Some(super::record::start(
            p,
            &setup,
            &super::record::SpecArgs {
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
        .map(|addr| super::record::start_web(&setup, addr, args.insecure, "; paced in real time"))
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
        super::record::finish(rec, p)?;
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
    };
    if args.json {
        serde_json::to_writer_pretty(&mut *out, &report)?;
        writeln!(out)?;
    } else {
        print_table(&report, out)?;
    }
    Ok(())
}

/// The lap table both `vcu simulate` and `vcu run` print: time and E_rr per lap.
pub fn write_lap_table(laps: &[racecars_control::LapRecord], out: &mut dyn Write) -> Result<()> {
    writeln!(out, "  lap   time [s]   E_rr mean [cm]   E_rr max [cm]")?;
    for (i, l) in laps.iter().enumerate() {
        writeln!(
            out,
            "  {:>3}   {:>8.3}   {:>14.2}   {:>13.2}",
            i + 1,
            l.time_s,
            l.err_mean_m * 100.0,
            l.err_max_m * 100.0
        )?;
    }
    Ok(())
}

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
    if let Some(g) = r.min_gap_m {
        writeln!(out, "  min gap to obstacles  {:.4} m", g)?;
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
