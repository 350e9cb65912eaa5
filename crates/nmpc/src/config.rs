//! Controller presets (`configs/controllers/*.toml`): horizon, sample time, weights, speed
//! mode, rate bounds, fallback, QP settings. A preset is independent of the car: the input
//! bounds come from the car's parameter set when the controller is built.

use std::ops::Range;
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use crate::qp::QpSettings;

/// Why a preset (or a preset and car pair) was rejected. Every variant names the file (or
/// the preset's name for a preset built in code) and, where there is one, the key and line
/// (the workspace's one TOML error type).
pub use racecars_config::ConfigError;

/// Where the speed reference comes from (thesis section 3.2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpeedProfile {
    /// The planner's velocity profile (eq 3.29-3.30), limited to `limit_mps` (`V_limit`);
    /// `None`: the car's own top speed.
    Optimal {
        /// `V_limit` \[m/s\], or the car's top speed.
        limit_mps: Option<f64>,
    },
    /// The minimum-time lap of the car's dynamic model (crate racecars-mintime, the planner
    /// file's `[min_time]`): its path, speed and full state, tracked as feed-forward. Not in
    /// the thesis.
    MinTime,
    /// A constant target speed \[m/s\] (`V_const` of section 4.3-4.4).
    Constant {
        /// The target \[m/s\].
        target_mps: f64,
    },
}

/// What the steering and duty-cycle states are pulled towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActuatorReference {
    /// Zero, as the thesis does (section 3.3): the weights on delta and D then pull the car
    /// off the path in a steady turn.
    Zero,
    /// The steady-state values of the reference: the no-slip steering for its curvature and
    /// the duty cycle that holds its speed on a straight (this crate's default).
    Feedforward,
}

/// Bounds on the input rates (the augmented model's inputs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateBounds {
    /// Largest `|d delta / dt|` \[rad/s\].
    pub steering_radps: f64,
    /// Largest `|dD / dt|` \[1/s\].
    pub duty_per_s: f64,
}

/// The track's borders in the NMPC (the preset's `[track]` table): a soft row per stage
/// (see [`crate::Nmpc`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackRows {
    /// Whether the borders are rows of the QP (`borders`, default true). Off: the NMPC only
    /// tracks its reference, as the thesis's did.
    pub enabled: bool,
    /// L1 penalty per metre of a border's violation (`soft_l1`, before `weights.scale`).
    /// Large enough to be exact: the border holds whenever it can.
    pub soft_l1: f64,
    /// L2 penalty per square metre (`soft_l2`, before `weights.scale`).
    pub soft_l2: f64,
    /// Room kept beyond the body on each side \[m\] (`margin_m`), before the uncertainty's.
    pub margin_m: f64,
    /// The probability that a border row's stage is violated, per side, that the margin
    /// from the state's uncertainty is set for (`violation_probability`; none: no such
    /// margin). The margin is `z sqrt(n' Sigma_k n)` with `z` its normal quantile.
    pub violation_probability: Option<f64>,
    /// The standard deviations of `[X, Y, phi, v_x, v_y, omega]` assumed for the state when
    /// the estimator gives none (`state_std`: the pass-through of the VPU's estimate, measured
    /// offline with `vpu eval`; none: no margin then).
    pub state_std: Option<[f64; 6]>,
    /// The model's error as white noise on `[X, Y, phi, v_x, v_y, omega]` per square root of a
    /// second (`process_std`; default the EKF's: 0.005 m, 0.01 rad, 0.2 m/s^2 twice, 1
    /// rad/s^2): it grows the covariance along the horizon by `diag(process_std^2) Ts` a
    /// stage.
    pub process_std: [f64; 6],
    /// Whether the avoidance's narrowed corridor replaces the borders while a threat is on
    /// the grid (`avoidance_corridor`, default false: measured, it made contacts more
    /// frequent; the horizon plan around the obstacles is tracked inside the track's borders).
    pub avoidance_corridor: bool,
}

impl Default for TrackRows {
    /// Borders on, `soft_l1` 1e4 /m, `soft_l2` 1e6 /m^2, no extra margin, no uncertainty
    /// margin.
    fn default() -> Self {
        Self {
            enabled: true,
            soft_l1: 1e4,
            soft_l2: 1e6,
            margin_m: 0.0,
            violation_probability: None,
            state_std: None,
            process_std: [0.005, 0.005, 0.01, 0.2, 0.2, 1.0],
            avoidance_corridor: false,
        }
    }
}

/// A controller preset.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    /// Short name (`constant_low`, ...).
    pub name: String,
    /// Where the values come from (thesis section and tables).
    pub source: String,
    /// Horizon N (stages).
    pub horizon: usize,
    /// Sample time Ts \[s\].
    pub sample_time_s: f64,
    /// Stage weights Q on `[X, Y, phi, v_x, v_y, omega, delta, D]` (eq 3.47).
    pub q: [f64; 8],
    /// Input weights R on `[d delta, d D]`.
    pub r: [f64; 2],
    /// Terminal weights W on the states.
    pub w: [f64; 8],
    /// Multiplies Q, R and W (1 for the thesis's values as printed).
    pub weight_scale: f64,
    /// The steering and duty-cycle references.
    pub actuator_reference: ActuatorReference,
    /// Speed reference mode.
    pub speed: SpeedProfile,
    /// Input-rate bounds; `None`: the car's `limits.steering_rate_radps` and
    /// `limits.duty_rate_per_s`.
    pub rates: Option<RateBounds>,
    /// Steps of the shifted previous solution applied after a failed QP before the motor is
    /// cut (k).
    pub fallback_steps: u32,
    /// QP solver settings.
    pub qp: QpSettings,
    /// The track's borders as rows of the QP.
    pub track: TrackRows,
}

// ---------------------------------------------------------------------------------------------
// File layout.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPreset {
    name: String,
    source: String,
    #[serde(rename = "N")]
    horizon: Spanned<i64>,
    #[serde(rename = "Ts")]
    sample_time_s: Spanned<f64>,
    speed: RawSpeed,
    weights: RawWeights,
    rates: Option<RawRates>,
    fallback: Option<RawFallback>,
    solver: Option<RawSolver>,
    track: Option<RawTrack>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrack {
    borders: Option<bool>,
    soft_l1: Option<Spanned<f64>>,
    soft_l2: Option<Spanned<f64>>,
    margin_m: Option<Spanned<f64>>,
    violation_probability: Option<Spanned<f64>>,
    state_std: Option<Spanned<Vec<f64>>>,
    process_std: Option<Spanned<Vec<f64>>>,
    avoidance_corridor: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpeed {
    profile: Spanned<String>,
    target_mps: Option<Spanned<f64>>,
    limit_mps: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWeights {
    // Vecs, not fixed arrays: serde's arrays ignore extra elements.
    #[serde(rename = "Q")]
    q: Spanned<Vec<f64>>,
    #[serde(rename = "R")]
    r: Spanned<Vec<f64>>,
    #[serde(rename = "W")]
    w: Spanned<Vec<f64>>,
    scale: Option<Spanned<f64>>,
    actuator_reference: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRates {
    steering_radps: Spanned<f64>,
    duty_per_s: Spanned<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFallback {
    steps: Spanned<i64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    max_iterations: Option<Spanned<i64>>,
    tolerance: Option<Spanned<f64>>,
}

/// 1-based line of byte `offset` in `text`.
fn line_of(text: &str, offset: usize) -> usize {
    racecars_config::line_col(text, offset).0
}

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
}

impl Ctx<'_> {
    fn invalid(&self, span: Range<usize>, key: &str, problem: String) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            line: Some(line_of(self.text, span.start)),
            key: key.to_string(),
            problem,
        }
    }

    fn array<const N: usize>(
        &self,
        v: &Spanned<Vec<f64>>,
        key: &str,
        positive: bool,
    ) -> Result<[f64; N], ConfigError> {
        let vals = v.get_ref();
        if vals.len() != N {
            return Err(self.invalid(
                v.span(),
                key,
                format!("expected {N} values, found {}", vals.len()),
            ));
        }
        let mut out = [0.0; N];
        for (i, &x) in vals.iter().enumerate() {
            let ok = x.is_finite() && if positive { x > 0.0 } else { x >= 0.0 };
            if !ok {
                let want = if positive { "positive" } else { "nonnegative" };
                return Err(self.invalid(
                    v.span(),
                    key,
                    format!("value {} is {x}, expected a finite {want} number", i + 1),
                ));
            }
            out[i] = x;
        }
        Ok(out)
    }

    fn nonnegative(&self, v: &Spanned<f64>, key: &str) -> Result<f64, ConfigError> {
        let x = *v.get_ref();
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(
                v.span(),
                key,
                format!("{x} is not a finite nonnegative number"),
            ))
        }
    }

    fn positive(&self, v: &Spanned<f64>, key: &str) -> Result<f64, ConfigError> {
        let x = *v.get_ref();
        if x.is_finite() && x > 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(
                v.span(),
                key,
                format!("{x} is not a finite positive number"),
            ))
        }
    }
}

impl Preset {
    /// Parses a preset from TOML text; `source_name` (usually the path) names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Preset, ConfigError> {
        let raw: RawPreset = racecars_config::parse(text, source_name)?;
        let cx = Ctx {
            text,
            file: source_name,
        };
        let n = *raw.horizon.get_ref();
        if !(1..=1000).contains(&n) {
            return Err(cx.invalid(raw.horizon.span(), "N", format!("{n} is not in 1..=1000")));
        }
        let ts = cx.positive(&raw.sample_time_s, "Ts")?;
        let speed = match raw.speed.profile.get_ref().as_str() {
            "constant" => {
                let Some(t) = &raw.speed.target_mps else {
                    return Err(cx.invalid(
                        raw.speed.profile.span(),
                        "speed.target_mps",
                        "missing: a constant profile needs a target".to_string(),
                    ));
                };
                if let Some(l) = &raw.speed.limit_mps {
                    return Err(cx.invalid(
                        l.span(),
                        "speed.limit_mps",
                        "only for profile = \"optimal\"".to_string(),
                    ));
                }
                SpeedProfile::Constant {
                    target_mps: cx.positive(t, "speed.target_mps")?,
                }
            }
            "optimal" => {
                if let Some(t) = &raw.speed.target_mps {
                    return Err(cx.invalid(
                        t.span(),
                        "speed.target_mps",
                        "only for profile = \"constant\"".to_string(),
                    ));
                }
                SpeedProfile::Optimal {
                    limit_mps: match &raw.speed.limit_mps {
                        Some(l) => Some(cx.positive(l, "speed.limit_mps")?),
                        None => None,
                    },
                }
            }
            "min_time" => {
                for (v, key) in [
                    (&raw.speed.target_mps, "speed.target_mps"),
                    (&raw.speed.limit_mps, "speed.limit_mps"),
                ] {
                    if let Some(v) = v {
                        return Err(cx.invalid(
                            v.span(),
                            key,
                            "not for profile = \"min_time\"".to_string(),
                        ));
                    }
                }
                SpeedProfile::MinTime
            }
            other => {
                return Err(cx.invalid(
                    raw.speed.profile.span(),
                    "speed.profile",
                    format!("\"{other}\" is none of \"optimal\", \"constant\", \"min_time\""),
                ));
            }
        };
        let wts = &raw.weights;
        let q = cx.array::<8>(&wts.q, "weights.Q", false)?;
        let r = cx.array::<2>(&wts.r, "weights.R", true)?;
        let w = cx.array::<8>(&wts.w, "weights.W", false)?;
        let weight_scale = match &wts.scale {
            Some(s) => cx.positive(s, "weights.scale")?,
            None => 1.0,
        };
        let actuator_reference = match &wts.actuator_reference {
            None => ActuatorReference::Feedforward,
            Some(a) => match a.get_ref().as_str() {
                "zero" => ActuatorReference::Zero,
                "feedforward" => ActuatorReference::Feedforward,
                other => {
                    return Err(cx.invalid(
                        a.span(),
                        "weights.actuator_reference",
                        format!("\"{other}\" is neither \"zero\" nor \"feedforward\""),
                    ));
                }
            },
        };
        let rates = match &raw.rates {
            None => None,
            Some(rr) => Some(RateBounds {
                steering_radps: cx.positive(&rr.steering_radps, "rates.steering_radps")?,
                duty_per_s: cx.positive(&rr.duty_per_s, "rates.duty_per_s")?,
            }),
        };
        let fallback_steps = match &raw.fallback {
            None => DEFAULT_FALLBACK_STEPS,
            Some(f) => {
                let k = *f.steps.get_ref();
                if !(0..=1000).contains(&k) {
                    return Err(cx.invalid(
                        f.steps.span(),
                        "fallback.steps",
                        format!("{k} is not in 0..=1000"),
                    ));
                }
                k as u32
            }
        };
        let mut qp = default_qp_settings();
        if let Some(s) = &raw.solver {
            if let Some(m) = &s.max_iterations {
                let v = *m.get_ref();
                if !(1..=1000).contains(&v) {
                    return Err(cx.invalid(
                        m.span(),
                        "solver.max_iterations",
                        format!("{v} is not in 1..=1000"),
                    ));
                }
                qp.max_iterations = v as u32;
            }
            if let Some(t) = &s.tolerance {
                let v = cx.positive(t, "solver.tolerance")?;
                qp.tol_stationarity = v;
                qp.tol_equality = v;
                qp.tol_complementarity = v;
            }
        }
        let mut track = TrackRows::default();
        if let Some(t) = &raw.track {
            if let Some(b) = t.borders {
                track.enabled = b;
            }
            if let Some(v) = &t.soft_l1 {
                track.soft_l1 = cx.positive(v, "track.soft_l1")?;
            }
            if let Some(v) = &t.soft_l2 {
                track.soft_l2 = cx.nonnegative(v, "track.soft_l2")?;
            }
            if let Some(v) = &t.margin_m {
                track.margin_m = cx.nonnegative(v, "track.margin_m")?;
            }
            if let Some(v) = &t.violation_probability {
                let p = *v.get_ref();
                if !(p > 0.0 && p < 0.5) {
                    return Err(cx.invalid(
                        v.span(),
                        "track.violation_probability",
                        format!("{p} is not in (0, 0.5)"),
                    ));
                }
                track.violation_probability = Some(p);
            }
            if let Some(v) = &t.state_std {
                track.state_std = Some(cx.array::<6>(v, "track.state_std", false)?);
            }
            if let Some(b) = t.avoidance_corridor {
                track.avoidance_corridor = b;
            }
            if let Some(v) = &t.process_std {
                track.process_std = cx.array::<6>(v, "track.process_std", false)?;
            }
        }
        Ok(Preset {
            name: raw.name,
            source: raw.source,
            horizon: n as usize,
            sample_time_s: ts,
            q,
            r,
            w,
            weight_scale,
            actuator_reference,
            speed,
            rates,
            fallback_steps,
            qp,
            track,
        })
    }

    /// Reads and parses a preset file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Preset, ConfigError> {
        let (text, name) = racecars_config::read(path.as_ref())?;
        Preset::from_toml_str(&text, &name)
    }

    /// The checks of [`Preset::from_toml_str`] on a preset built or changed in code (the
    /// errors name the preset, without lines).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &str, problem: String| ConfigError::Invalid {
            file: format!("preset `{}`", self.name),
            line: None,
            key: key.to_string(),
            problem,
        };
        if !(1..=1000).contains(&self.horizon) {
            return Err(bad("N", format!("{} is not in 1..=1000", self.horizon)));
        }
        if !(self.sample_time_s.is_finite() && self.sample_time_s > 0.0) {
            return Err(bad("Ts", format!("{} is not positive", self.sample_time_s)));
        }
        let nonneg = |v: &[f64]| v.iter().all(|x| x.is_finite() && *x >= 0.0);
        if !nonneg(&self.q) {
            return Err(bad(
                "weights.Q",
                format!("{:?} has a negative or non-finite value", self.q),
            ));
        }
        if !nonneg(&self.w) {
            return Err(bad(
                "weights.W",
                format!("{:?} has a negative or non-finite value", self.w),
            ));
        }
        if !self.r.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Err(bad("weights.R", format!("{:?} must be positive", self.r)));
        }
        if !(self.weight_scale.is_finite() && self.weight_scale > 0.0) {
            return Err(bad(
                "weights.scale",
                format!("{} is not positive", self.weight_scale),
            ));
        }
        if let Some(r) = &self.rates {
            for (key, v) in [
                ("rates.steering_radps", r.steering_radps),
                ("rates.duty_per_s", r.duty_per_s),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(key, format!("{v} is not positive")));
                }
            }
        }
        match self.speed {
            SpeedProfile::Constant { target_mps: v }
            | SpeedProfile::Optimal { limit_mps: Some(v) }
                if !(v.is_finite() && v > 0.0) =>
            {
                return Err(bad("speed", format!("{v} m/s is not positive")));
            }
            _ => {}
        }
        let t = &self.track;
        if !(t.soft_l1.is_finite() && t.soft_l1 > 0.0) {
            return Err(bad(
                "track.soft_l1",
                format!("{} is not positive", t.soft_l1),
            ));
        }
        for (key, v) in [("track.soft_l2", t.soft_l2), ("track.margin_m", t.margin_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, format!("{v} is not a finite nonnegative number")));
            }
        }
        if !t.process_std.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(bad(
                "track.process_std",
                format!("{:?} has a negative or non-finite value", t.process_std),
            ));
        }
        if let Some(sd) = t.state_std
            && !sd.iter().all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(bad(
                "track.state_std",
                format!("{sd:?} has a negative or non-finite value"),
            ));
        }
        if let Some(p) = t.violation_probability
            && !(p > 0.0 && p < 0.5)
        {
            return Err(bad(
                "track.violation_probability",
                format!("{p} is not in (0, 0.5)"),
            ));
        }
        let s = &self.qp;
        if s.max_iterations > 1000
            || !(s.tol_stationarity > 0.0 && s.tol_equality > 0.0 && s.tol_complementarity > 0.0)
        {
            return Err(bad("solver", format!("{s:?} is out of range")));
        }
        Ok(())
    }
}

/// Fallback steps when a preset does not set `[fallback] steps`: 10 steps (0.1 s at the
/// thesis's Ts) of the previous plan, about what the car travels in its own length at 1 m/s.
pub const DEFAULT_FALLBACK_STEPS: u32 = 10;

/// The QP settings of a preset without a `[solver]` table: a tolerance of 1e-6 (one SQP step
/// per sample is far less exact than that) and at most 30 interior-point iterations.
pub fn default_qp_settings() -> QpSettings {
    QpSettings {
        max_iterations: 30,
        tol_stationarity: 1e-6,
        tol_equality: 1e-6,
        tol_complementarity: 1e-6,
        ..QpSettings::default()
    }
}

/// The standard normal's upper quantile: `z` with `P(Z > z) = p`, for `0 < p < 0.5` (to
/// about 1e-9, by bisection on `erfc`).
pub fn normal_upper_quantile(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if 0.5 * erfc(mid / std::f64::consts::SQRT_2) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The complementary error function, by its continued fraction for large `x` and the Taylor
/// series of `erf` for small (relative error below 1e-12 on `[0, 30]`).
pub fn erfc(x: f64) -> f64 {
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    if x < 2.0 {
        // erf(x) = 2/sqrt(pi) sum (-1)^n x^(2n+1) / (n! (2n+1))
        let mut term = x;
        let mut sum = x;
        let x2 = x * x;
        for n in 1..200 {
            term *= -x2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        1.0 - 2.0 / std::f64::consts::PI.sqrt() * sum
    } else {
        // erfc(x) = exp(-x^2)/sqrt(pi) * 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...))))
        let mut f = x;
        for n in (1..120).rev() {
            f = x + (n as f64 * 0.5) / f;
        }
        (-x * x).exp() / std::f64::consts::PI.sqrt() / f
    }
}

#[cfg(test)]
mod quantile_tests {
    use super::*;

    #[test]
    fn normal_quantiles_and_erfc() {
        // Tabulated values of the standard normal.
        for (p, z) in [
            (0.05, 1.6448536270),
            (0.01, 2.3263478740),
            (0.001, 3.0902323062),
            (0.25, 0.6744897502),
        ] {
            assert!(
                (normal_upper_quantile(p) - z).abs() < 1e-8,
                "p {p}: {}",
                normal_upper_quantile(p)
            );
        }
        // Both branches of erfc meet at 2.
        assert!((erfc(2.0 - 1e-12) - erfc(2.0)).abs() < 1e-12);
        assert!((erfc(1.0) - 0.157_299_207_050_285_13).abs() < 1e-14);
        assert!((erfc(3.0) - 2.209_049_699_858_544e-5).abs() < 1e-17);
    }
}
