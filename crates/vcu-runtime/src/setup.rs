//! What the VCU drives with, loaded and checked once at start: the car, the track, the
//! controller preset, the planner's settings and its global plan (with the minimum-time lap for
//! a `min_time` preset), the avoidance's settings and the estimator's.
//!
//! Every way of driving builds its controller from a [`Setup`]: `vcu run` (the service),
//! `vcu simulate`, `vcu race` and the lab's tools (which add a simulated world beside it) and
//! `vcu replay` (from the files a recording attached). The simulator's settings are not here:
//! the on-car service links no simulator.
//!
//! The plan's speed profile follows the preset: `profile = "constant"` -> the planner's
//! constant-speed mode at the target; `"optimal"` with `limit_mps` -> the velocity QP of eq 3.29
//! with that V_limit; `"optimal"` without a limit (the `race` preset) -> the forward/backward
//! minimum-time profile at the car's own limit; `min_time` -> the minimum-time lap of
//! `racecars-mintime`.

use anyhow::{Context, Result};
use racecars_avoid::AvoidConfig;
use racecars_model::CarParams;
use racecars_nmpc::{Preset, SpeedProfile};
use racecars_planner::{GlobalPlanner, PlannerConfig, Reference, SpeedMode, VehicleLimits};
use racecars_track::Track;
use std::path::{Path, PathBuf};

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
        // global plan is the minimum-time lap (`Setup::load`).
        SpeedProfile::Optimal { limit_mps: None } | SpeedProfile::MinTime => {
            cfg.speed.mode = SpeedMode::Limit
        }
    }
    Ok(cfg)
}

/// The avoidance settings file: `file`, else configs/avoid/default.toml when it exists, else
/// none (the built-in defaults).
pub fn avoid_file(file: Option<&Path>) -> Option<PathBuf> {
    let own = Path::new("configs/avoid/default.toml");
    file.map(Path::to_path_buf)
        .or_else(|| own.exists().then(|| own.to_path_buf()))
}

/// The options of a [`Setup`] beyond car, track, preset and planner file.
#[derive(Debug, Clone, Default)]
pub struct SetupOptions {
    /// Drive the preset at this constant speed instead of its own profile, m/s (capped where
    /// the car's tyres cannot hold it).
    pub constant_speed: Option<f64>,
    /// Drive at this fraction of the car's speed limit, in (0, 1].
    pub pace: Option<f64>,
    /// Avoidance settings file.
    pub avoid_config: Option<PathBuf>,
    /// Avoid obstacles (`vcu run`: always, they come with the estimates; the lab's tools:
    /// when the scene has obstacles).
    pub avoid: bool,
    /// Use exactly the planner and avoidance files given (none: the built-in defaults), with
    /// no look-up of configs/planner/<preset>.toml or configs/avoid/default.toml (`vcu
    /// replay`: the recording says which files there were).
    pub exact_files: bool,
}

/// Everything the VCU's controller is built from, loaded and checked.
pub struct Setup {
    /// The car.
    pub car: CarParams,
    /// The track.
    pub track: Track,
    /// The controller preset.
    pub preset: Preset,
    /// The global plan's reference.
    pub reference: Reference,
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
    /// The EKF's settings when the VCU estimates the state with it (`vcu run`'s
    /// `[estimator]`, `vcu simulate --estimator ekf`); none: the pass-through.
    pub estimator: Option<racecars_estimation::EkfConfig>,
}

impl Setup {
    /// Load car, track, preset and planner settings; plan the lap.
    pub fn load(
        track: &Path,
        car: &Path,
        preset: &str,
        planner: Option<&Path>,
        opts: &SetupOptions,
    ) -> Result<Setup> {
        let mut files = vec![
            ("track", track.to_path_buf()),
            ("car", car.to_path_buf()),
            ("preset", preset_path(preset)),
        ];
        let car = CarParams::from_file(car)?;
        let track = racecars_track::from_file(track)?.track;
        let mut preset = Preset::from_file(preset_path(preset))?;
        if let Some(v) = opts.constant_speed {
            anyhow::ensure!(
                v.is_finite() && v > 0.0 && v <= 10.0,
                "--speed must be in (0, 10] m/s, got {v}"
            );
            preset.speed = SpeedProfile::Constant { target_mps: v };
        }
        let planner_file = if opts.exact_files {
            planner.map(Path::to_path_buf)
        } else {
            planner_file(planner, &preset)
        };
        let mut pcfg = planner_config_from(planner_file.as_deref(), &preset)?;
        files.extend(planner_file.map(|p| ("planner", p)));
        // `--speed`: a constant target the car can hold, capped where its tyres cannot.
        pcfg.speed.constant_capped |= opts.constant_speed.is_some();
        if let Some(p) = opts.pace {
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
                opts.pace.is_none(),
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
        let avoid = if opts.avoid {
            let file = if opts.exact_files {
                opts.avoid_config.clone()
            } else {
                avoid_file(opts.avoid_config.as_deref())
            };
            let cfg = match &file {
                Some(p) => AvoidConfig::from_file(p)?,
                None => AvoidConfig::default(),
            };
            files.extend(file.map(|p| ("avoid", p)));
            Some(cfg)
        } else {
            None
        };
        Ok(Setup {
            car,
            track,
            preset,
            reference,
            plan,
            planner_config: pcfg,
            limits,
            avoid,
            files,
            estimator: None,
        })
    }

    /// A receding-horizon planner for this track and plan.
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

    /// The controller of this setup around `tracker`: the global plan's reference, the
    /// replanner when `replan`, the avoidance when it is on.
    pub fn controller<T: racecars_control::Tracker>(
        &self,
        tracker: T,
        replan: bool,
    ) -> Result<racecars_control::Controller<T>> {
        let mut ctl = racecars_control::Controller::new(tracker, self.reference.clone(), &self.car);
        if replan {
            ctl = ctl.with_replanner(self.replanner()?);
        }
        if let Some(a) = self.avoidance()? {
            ctl = ctl.with_avoidance(a);
        }
        Ok(ctl.with_narrowed_borders(self.preset.track.avoidance_corridor))
    }
}
