//! Planner settings: `configs/planner/*.toml` (schema and defaults in
//! `configs/planner/default.toml`). Every key is optional (a missing one takes the default
//! below); unknown keys are errors; errors name the file, the line and the key.

use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use crate::qp::SolverKind;

/// Why a planner file was rejected: the file, and the line and column or the key (the
/// workspace's one TOML error type).
pub use racecars_config::ConfigError;

/// lambda of the geometry QP: a number in [0, 1] or chosen automatically.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lambda {
    /// This value.
    Fixed(f64),
    /// The value whose global plan has the shortest minimum-time lap (a 1-D search).
    Auto,
}

/// `[geometry]`: the global geometry QP (section 3.2.1).
#[derive(Debug, Clone, PartialEq)]
pub struct GeometryConfig {
    /// Mix of curvature (1) and length (0).
    pub lambda: Lambda,
    /// Distance kept from each border beyond half the car's width, metres.
    pub safety_margin_m: f64,
    /// Sample spacing along the centre line, metres.
    pub spacing_m: f64,
    /// Largest number of QPs (Gauss-Newton / Levenberg-Marquardt steps).
    pub max_qps: u32,
    /// Stop when no alpha moves by more than this (fraction of the width).
    pub step_tolerance: f64,
    /// Solver of the closed-lap QPs (Clarabel; the banded solver takes open QPs only).
    pub solver: SolverKind,
}

/// `[horizon]`: the receding-horizon geometry QP.
#[derive(Debug, Clone, PartialEq)]
pub struct HorizonConfig {
    /// Samples in the horizon (4..=1000).
    pub samples: usize,
    /// Spacing, metres.
    pub spacing_m: f64,
    /// Weight of the heading match at the start (1: as much as a kink at an interior sample).
    pub heading_weight: f64,
    /// A car outside the shrunk corridor is led back within this distance, metres.
    pub reentry_m: f64,
    /// The speed profile starts at the global plan's speed where the car lags it by at most
    /// this much, and at the car's speed plus this much where it lags more (after a stop or
    /// a pass), m/s.
    pub catch_up_mps: f64,
    /// QPs per plan (1 = one real-time Gauss-Newton step from the global line).
    pub max_qps: u32,
    /// Solver of the horizon QPs.
    pub solver: SolverKind,
}

/// What the speed profile is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SpeedMode {
    /// The velocity-profile QP of eq 3.29.
    Qp,
    /// A constant speed (section 3.2.2).
    Constant,
    /// The forward/backward-pass minimum-time profile with the friction ellipse.
    Limit,
}

impl SpeedMode {
    /// "qp", "constant" or "limit".
    pub fn name(self) -> &'static str {
        match self {
            SpeedMode::Qp => "qp",
            SpeedMode::Constant => "constant",
            SpeedMode::Limit => "limit",
        }
    }
}

/// `[speed]`: velocity profile (section 3.2.2) and the limits (see [`crate::VehicleLimits`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedConfig {
    /// Which profile the plan carries.
    pub mode: SpeedMode,
    /// V_limit, m/s; None: the car's top speed at full duty.
    pub v_limit_mps: Option<f64>,
    /// Speed of the constant mode, m/s.
    pub constant_speed_mps: f64,
    /// Constant mode only: never above the minimum-time profile at the car's limit (false:
    /// the thesis's constant target everywhere, section 3.2.2, which leaves the track where
    /// the target is beyond what the tyres hold).
    pub constant_capped: bool,
    /// a_y,max as a fraction of the car's tyre limit.
    pub a_y_scale: f64,
    /// a_y,max in m/s^2 (overrides `a_y_scale`).
    pub a_y_max_mps2: Option<f64>,
    /// Scale of the motor force in the acceleration limit.
    pub accel_scale: f64,
    /// Scale of the deceleration limit.
    pub decel_scale: f64,
    /// W_DeltaV of eq 3.29, per metre: the QP minimises `W_dv int (dV/ds)^2 ds`.
    pub w_dv: f64,
    /// W_V of eq 3.29: `W_v int (V - V_limit)^2 ds`.
    pub w_v: f64,
    /// Speeds below this are raised to it when times are computed, m/s.
    pub v_min_mps: f64,
    /// Solver of the closed-lap velocity QP.
    pub solver: SolverKind,
}

/// `[min_time]`: the minimum-time optimal control problem (crate racecars-mintime, `vcu plan
/// --method min-time`, controller presets with `[speed] profile = "min_time"`); the
/// formulation is in that crate's documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinTimeConfig {
    /// Interval length along the centre line, m (rounded to divide the lap).
    pub spacing_m: f64,
    /// Distance kept from each border by every corner of the body, m (room for the tracking
    /// error of the controller that follows the plan).
    pub margin_m: f64,
    /// Lower bound of `1 - n kappa` (keeps the car off the centre of curvature where an inner
    /// border folds).
    pub min_radius_ratio: f64,
    /// Lower bound of v_x, m/s.
    pub v_min_mps: f64,
    /// Slip-angle bounds as a fraction of each tyre's limit angle (its peak, or 95 % of the
    /// supremum for a curve without a peak).
    pub slip_bound_scale: f64,
    /// An absolute slip-angle bound for both axles, rad, instead of the tyres' limit angles.
    pub slip_angle_max_rad: Option<f64>,
    /// Weight of the rate regularisation, s/m.
    pub rate_weight: f64,
    /// SQP iterations at most.
    pub max_iterations: u32,
    /// Stop when the largest scaled step is below this.
    pub tolerance: f64,
    /// Eigenvalue floor of each node's Hessian block, in scaled variables.
    pub hessian_floor: f64,
}

impl Default for MinTimeConfig {
    fn default() -> Self {
        MinTimeConfig {
            spacing_m: 0.04,
            margin_m: 0.0,
            min_radius_ratio: 0.2,
            v_min_mps: 0.3,
            slip_bound_scale: 1.0,
            slip_angle_max_rad: None,
            rate_weight: 1e-4,
            max_iterations: 80,
            tolerance: 1e-6,
            hessian_floor: 1e-6,
        }
    }
}

/// All planner settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    /// `[geometry]`.
    pub geometry: GeometryConfig,
    /// `[horizon]`.
    pub horizon: HorizonConfig,
    /// `[speed]`.
    pub speed: SpeedConfig,
    /// `[min_time]`.
    pub min_time: MinTimeConfig,
}

/// The shipped `configs/planner/default.toml` (must equal [`PlannerConfig::default`]; tested).
pub const DEFAULT_TOML: &str = include_str!("../../../configs/planner/default.toml");

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            geometry: GeometryConfig {
                lambda: Lambda::Fixed(0.5),
                safety_margin_m: 0.01,
                spacing_m: 0.02,
                max_qps: 30,
                step_tolerance: 1e-4,
                solver: SolverKind::Clarabel,
            },
            horizon: HorizonConfig {
                samples: 100,
                spacing_m: 0.02,
                heading_weight: 1.0,
                reentry_m: 0.3,
                catch_up_mps: 0.1,
                max_qps: 2,
                solver: SolverKind::Banded,
            },
            speed: SpeedConfig {
                mode: SpeedMode::Qp,
                v_limit_mps: None,
                constant_speed_mps: 1.0,
                constant_capped: false,
                a_y_scale: 1.0,
                a_y_max_mps2: None,
                accel_scale: 1.0,
                decel_scale: 1.0,
                w_dv: 1e-3,
                w_v: 1.0,
                v_min_mps: 0.05,
                solver: SolverKind::Clarabel,
            },
            min_time: MinTimeConfig::default(),
        }
    }
}

type Num = Spanned<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    geometry: Option<RawGeometry>,
    horizon: Option<RawHorizon>,
    speed: Option<RawSpeed>,
    min_time: Option<RawMinTime>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMinTime {
    spacing_m: Option<Num>,
    margin_m: Option<Num>,
    min_radius_ratio: Option<Num>,
    v_min_mps: Option<Num>,
    slip_bound_scale: Option<Num>,
    slip_angle_max_rad: Option<Num>,
    rate_weight: Option<Num>,
    max_iterations: Option<Spanned<i64>>,
    tolerance: Option<Num>,
    hessian_floor: Option<Num>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawLambda {
    Number(f64),
    Text(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGeometry {
    lambda: Option<Spanned<RawLambda>>,
    safety_margin_m: Option<Num>,
    spacing_m: Option<Num>,
    max_qps: Option<Spanned<i64>>,
    step_tolerance: Option<Num>,
    solver: Option<Spanned<SolverKind>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHorizon {
    samples: Option<Spanned<i64>>,
    spacing_m: Option<Num>,
    heading_weight: Option<Num>,
    reentry_m: Option<Num>,
    catch_up_mps: Option<Num>,
    max_qps: Option<Spanned<i64>>,
    solver: Option<Spanned<SolverKind>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpeed {
    mode: Option<SpeedMode>,
    v_limit_mps: Option<Num>,
    constant_speed_mps: Option<Num>,
    constant_capped: Option<bool>,
    a_y_scale: Option<Num>,
    a_y_max_mps2: Option<Num>,
    accel_scale: Option<Num>,
    decel_scale: Option<Num>,
    w_dv: Option<Num>,
    w_v: Option<Num>,
    v_min_mps: Option<Num>,
    solver: Option<Spanned<SolverKind>>,
}

use racecars_config::line_col;

struct Checker<'a> {
    file: &'a str,
    text: &'a str,
}

impl Checker<'_> {
    fn err(&self, key: &str, span: std::ops::Range<usize>, problem: String) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            line: Some(line_col(self.text, span.start).0),
            key: key.to_string(),
            problem,
        }
    }

    /// A finite number with `lo <= x` (or `lo < x` when `strict`) and `x <= hi`.
    fn num(
        &self,
        key: &str,
        v: &Option<Num>,
        default: f64,
        lo: f64,
        strict: bool,
        hi: f64,
    ) -> Result<f64, ConfigError> {
        let Some(v) = v else { return Ok(default) };
        let x = *v.get_ref();
        let above = if strict { x > lo } else { x >= lo };
        if !(x.is_finite() && above && x <= hi) {
            let range = if strict {
                format!("({lo}, {hi}]")
            } else {
                format!("[{lo}, {hi}]")
            };
            return Err(self.err(key, v.span(), format!("must be in {range}, got {x}")));
        }
        Ok(x)
    }

    fn count(
        &self,
        key: &str,
        v: &Option<Spanned<i64>>,
        default: u64,
        lo: i64,
        hi: i64,
    ) -> Result<u64, ConfigError> {
        let Some(v) = v else { return Ok(default) };
        let x = *v.get_ref();
        if !(lo..=hi).contains(&x) {
            return Err(self.err(key, v.span(), format!("must be in {lo}..={hi}, got {x}")));
        }
        Ok(x as u64)
    }
}

impl PlannerConfig {
    /// Parses a planner file; `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let raw: RawFile = racecars_config::parse(text, source_name)?;
        let c = Checker {
            file: source_name,
            text,
        };
        let d = PlannerConfig::default();
        let inf = f64::INFINITY;

        let geometry = match raw.geometry {
            None => d.geometry.clone(),
            Some(g) => {
                let lambda = match &g.lambda {
                    None => d.geometry.lambda,
                    Some(l) => match l.get_ref() {
                        RawLambda::Number(x) if (0.0..=1.0).contains(x) => Lambda::Fixed(*x),
                        RawLambda::Text(t) if t == "auto" => Lambda::Auto,
                        RawLambda::Number(x) => {
                            return Err(c.err(
                                "geometry.lambda",
                                l.span(),
                                format!("must be in [0, 1] or \"auto\", got {x}"),
                            ));
                        }
                        RawLambda::Text(t) => {
                            return Err(c.err(
                                "geometry.lambda",
                                l.span(),
                                format!("must be in [0, 1] or \"auto\", got {t:?}"),
                            ));
                        }
                    },
                };
                GeometryConfig {
                    lambda,
                    safety_margin_m: c.num(
                        "geometry.safety_margin_m",
                        &g.safety_margin_m,
                        d.geometry.safety_margin_m,
                        0.0,
                        false,
                        inf,
                    )?,
                    spacing_m: c.num(
                        "geometry.spacing_m",
                        &g.spacing_m,
                        d.geometry.spacing_m,
                        0.0,
                        true,
                        inf,
                    )?,
                    max_qps: c.count(
                        "geometry.max_qps",
                        &g.max_qps,
                        d.geometry.max_qps as u64,
                        1,
                        1000,
                    )? as u32,
                    step_tolerance: c.num(
                        "geometry.step_tolerance",
                        &g.step_tolerance,
                        d.geometry.step_tolerance,
                        0.0,
                        true,
                        1.0,
                    )?,
                    solver: match &g.solver {
                        None => d.geometry.solver,
                        Some(s) if *s.get_ref() == SolverKind::Banded => {
                            return Err(c.err(
                                "geometry.solver",
                                s.span(),
                                "the closed lap is periodic: only \"clarabel\" solves it".into(),
                            ));
                        }
                        Some(s) => *s.get_ref(),
                    },
                }
            }
        };
        let horizon = match raw.horizon {
            None => d.horizon.clone(),
            Some(h) => HorizonConfig {
                samples: c.count(
                    "horizon.samples",
                    &h.samples,
                    d.horizon.samples as u64,
                    4,
                    1000,
                )? as usize,
                spacing_m: c.num(
                    "horizon.spacing_m",
                    &h.spacing_m,
                    d.horizon.spacing_m,
                    0.0,
                    true,
                    inf,
                )?,
                heading_weight: c.num(
                    "horizon.heading_weight",
                    &h.heading_weight,
                    d.horizon.heading_weight,
                    0.0,
                    false,
                    inf,
                )?,
                reentry_m: c.num(
                    "horizon.reentry_m",
                    &h.reentry_m,
                    d.horizon.reentry_m,
                    0.0,
                    true,
                    inf,
                )?,
                catch_up_mps: c.num(
                    "horizon.catch_up_mps",
                    &h.catch_up_mps,
                    d.horizon.catch_up_mps,
                    0.0,
                    false,
                    inf,
                )?,
                max_qps: c.count(
                    "horizon.max_qps",
                    &h.max_qps,
                    d.horizon.max_qps as u64,
                    1,
                    100,
                )? as u32,
                solver: h.solver.map_or(d.horizon.solver, |s| *s.get_ref()),
            },
        };
        let speed = match raw.speed {
            None => d.speed.clone(),
            Some(s) => {
                let opt = |key: &str, v: &Option<Num>| -> Result<Option<f64>, ConfigError> {
                    match v {
                        None => Ok(None),
                        Some(_) => c.num(key, v, 0.0, 0.0, true, inf).map(Some),
                    }
                };
                SpeedConfig {
                    mode: s.mode.unwrap_or(d.speed.mode),
                    v_limit_mps: opt("speed.v_limit_mps", &s.v_limit_mps)?,
                    constant_speed_mps: c.num(
                        "speed.constant_speed_mps",
                        &s.constant_speed_mps,
                        d.speed.constant_speed_mps,
                        0.0,
                        true,
                        inf,
                    )?,
                    constant_capped: s.constant_capped.unwrap_or(d.speed.constant_capped),
                    a_y_scale: c.num(
                        "speed.a_y_scale",
                        &s.a_y_scale,
                        d.speed.a_y_scale,
                        0.0,
                        true,
                        inf,
                    )?,
                    a_y_max_mps2: opt("speed.a_y_max_mps2", &s.a_y_max_mps2)?,
                    accel_scale: c.num(
                        "speed.accel_scale",
                        &s.accel_scale,
                        d.speed.accel_scale,
                        0.0,
                        true,
                        inf,
                    )?,
                    decel_scale: c.num(
                        "speed.decel_scale",
                        &s.decel_scale,
                        d.speed.decel_scale,
                        0.0,
                        true,
                        inf,
                    )?,
                    w_dv: c.num("speed.w_dv", &s.w_dv, d.speed.w_dv, 0.0, false, inf)?,
                    w_v: c.num("speed.w_v", &s.w_v, d.speed.w_v, 0.0, true, inf)?,
                    v_min_mps: c.num(
                        "speed.v_min_mps",
                        &s.v_min_mps,
                        d.speed.v_min_mps,
                        0.0,
                        true,
                        inf,
                    )?,
                    solver: match &s.solver {
                        None => d.speed.solver,
                        Some(v) if *v.get_ref() == SolverKind::Banded => {
                            return Err(c.err(
                                "speed.solver",
                                v.span(),
                                "the closed lap is periodic: only \"clarabel\" solves it".into(),
                            ));
                        }
                        Some(v) => *v.get_ref(),
                    },
                }
            }
        };
        let min_time = match raw.min_time {
            None => d.min_time,
            Some(m) => {
                let dm = d.min_time;
                MinTimeConfig {
                    spacing_m: c.num(
                        "min_time.spacing_m",
                        &m.spacing_m,
                        dm.spacing_m,
                        0.001,
                        false,
                        1.0,
                    )?,
                    margin_m: c.num(
                        "min_time.margin_m",
                        &m.margin_m,
                        dm.margin_m,
                        0.0,
                        false,
                        1.0,
                    )?,
                    min_radius_ratio: c.num(
                        "min_time.min_radius_ratio",
                        &m.min_radius_ratio,
                        dm.min_radius_ratio,
                        0.0,
                        true,
                        0.99,
                    )?,
                    v_min_mps: c.num(
                        "min_time.v_min_mps",
                        &m.v_min_mps,
                        dm.v_min_mps,
                        0.0,
                        true,
                        inf,
                    )?,
                    slip_bound_scale: c.num(
                        "min_time.slip_bound_scale",
                        &m.slip_bound_scale,
                        dm.slip_bound_scale,
                        0.0,
                        true,
                        10.0,
                    )?,
                    slip_angle_max_rad: match &m.slip_angle_max_rad {
                        None => None,
                        Some(_) => Some(c.num(
                            "min_time.slip_angle_max_rad",
                            &m.slip_angle_max_rad,
                            0.0,
                            0.0,
                            true,
                            1.5,
                        )?),
                    },
                    rate_weight: c.num(
                        "min_time.rate_weight",
                        &m.rate_weight,
                        dm.rate_weight,
                        0.0,
                        false,
                        inf,
                    )?,
                    max_iterations: c.count(
                        "min_time.max_iterations",
                        &m.max_iterations,
                        dm.max_iterations as u64,
                        1,
                        10_000,
                    )? as u32,
                    tolerance: c.num(
                        "min_time.tolerance",
                        &m.tolerance,
                        dm.tolerance,
                        0.0,
                        true,
                        1.0,
                    )?,
                    hessian_floor: c.num(
                        "min_time.hessian_floor",
                        &m.hessian_floor,
                        dm.hessian_floor,
                        0.0,
                        true,
                        1.0,
                    )?,
                }
            }
        };
        Ok(PlannerConfig {
            geometry,
            horizon,
            speed,
            min_time,
        })
    }

    /// Reads and parses a planner file; errors name `path`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let (text, name) = racecars_config::read(path.as_ref())?;
        Self::from_toml_str(&text, &name)
    }
}
