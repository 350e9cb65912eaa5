//! Car parameters: the TOML schema, its validation, and the few derived quantities the
//! controllers and the planner need (top speed, tyre limits, lateral acceleration limit).

use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use crate::dual::Real;
use crate::tyre::Pacejka;

/// Gravitational acceleration used for static axle loads [m/s^2].
pub const GRAVITY: f64 = 9.81;

/// Why a parameter file was rejected. Every variant names the file; `Parse` and `Invalid` name
/// the line, `Invalid` also the key (`table.key`): the workspace's one TOML error type.
pub type ParamError = racecars_config::ConfigError;

/// Mass, inertia and geometry (thesis Table 2.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chassis {
    /// Mass m \[kg\].
    pub mass_kg: f64,
    /// Yaw moment of inertia I_z [kg m^2].
    pub yaw_inertia_kgm2: f64,
    /// Distance from the centre of gravity to the front axle l_f \[m\].
    pub lf_m: f64,
    /// Distance from the centre of gravity to the rear axle l_r \[m\].
    pub lr_m: f64,
}

impl Chassis {
    /// Wheelbase l = l_f + l_r \[m\].
    #[inline]
    pub fn wheelbase_m(&self) -> f64 {
        self.lf_m + self.lr_m
    }
}

/// How the drivetrain coefficients were written in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrivetrainUnits {
    /// Accelerations, as the thesis's Table 2.1 (C_m1 in m/s^2, ...): multiplied by the mass on
    /// loading.
    PerMass,
    /// Forces, as ORCA (C_m1 in N, ...): used as they are.
    Newton,
}

/// Motor and resistance coefficients, always stored as forces:
/// `F_rx = C_m1 D - C_m2 D v_x` and `F_fric = -C_r0 - C_r2 v_x^2` (ORCA's form of thesis eq 2.43).
///
/// Thesis Table 2.1 is written per unit mass (eq 2.19 is an acceleration) and its eq 2.43 is a
/// force, i.e. m times the bracket (docs/ERRATA.md); with `units = "per_mass"` every coefficient is
/// multiplied by `chassis.mass_kg` when the file is loaded, so the models hold one set of forces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drivetrain {
    /// C_m1 \[N\]: drive force per unit duty cycle at rest.
    pub cm1: f64,
    /// C_m2 [N s/m]: drive force lost per unit duty cycle and speed (back EMF).
    pub cm2: f64,
    /// C_r0 \[N\]: rolling resistance.
    pub cr0: f64,
    /// C_r2 [N s^2/m^2]: aerodynamic / quadratic drag.
    pub cr2: f64,
    /// The units the file used (informative; the fields above are always forces).
    pub units_in_file: DrivetrainUnits,
}

/// Lateral tyre models of the two axles (thesis Table 2.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tyres {
    /// Front axle, F_fy (eq 2.41).
    pub front: Pacejka,
    /// Rear axle, F_ry (eq 2.42).
    pub rear: Pacejka,
    /// How the rear axle's drive force and lateral force share its grip (`[tyres]
    /// combined_slip`; the thesis's model is [`CombinedSlip::Pure`]).
    pub combined: CombinedSlip,
}

/// Coupling of the driven (rear) axle's longitudinal and lateral forces, `[tyres]
/// combined_slip` in the car file. Not in the thesis (its outlook, section 6, asks for it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CombinedSlip {
    /// `"pure"` (default): the thesis's model, eq 2.41-2.43. The rear tyre keeps its whole
    /// lateral force however hard the motor pushes (ORCA's motor gives 1.65 times the rear
    /// tyre's peak force at rest).
    Pure,
    /// `"ellipse"`: a friction ellipse with the drive force taking priority. With the motor's
    /// force `F_m = C_m1 D - C_m2 D v_x` and the axle's longitudinal peak `F_x,max`
    /// (`longitudinal_peak_ratio` x `D_r`, default ratio 1), `z = F_m / F_x,max`:
    ///
    /// ```text
    /// F_rx,tyre = F_x,max z / (1 + z^4)^(1/4)              (smooth saturation at F_x,max)
    /// F_ry      = F_ry,pure sqrt(1 - (F_rx,tyre / F_x,max)^2)
    /// ```
    ///
    /// so `(F_rx,tyre / F_x,max)^2 + (F_ry / D_r)^2 <= 1` always (the pure force is at most
    /// `D_r`), with equality at the lateral peak. The saturation changes a drive force of half
    /// the peak by 1.5 %, and the root is never taken of 0 (`1 - z^2 / sqrt(1 + z^4) > 0`), so
    /// the model stays smooth and its Jacobians exact. Rolling resistance and drag are not
    /// tyre forces here and are not limited.
    Ellipse {
        /// `F_x,max` \[N\].
        longitudinal_peak_n: f64,
    },
}

impl CombinedSlip {
    /// `"pure"` or `"ellipse"`.
    pub fn name(&self) -> &'static str {
        match self {
            CombinedSlip::Pure => "pure",
            CombinedSlip::Ellipse { .. } => "ellipse",
        }
    }
}

/// Constants of the no-slip model (thesis eq 2.16-2.19, Table 2.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematic {
    /// C_1 = l_r / l [-]: the velocity's angle to the heading is C_1 delta.
    pub c1: f64,
    /// C_2 = 1 / l [1/m]: the yaw rate is v delta C_2.
    pub c2: f64,
}

/// A closed interval `[lo, hi]`, `lo < hi`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

impl Bounds {
    /// `v` clamped into the interval.
    #[inline]
    pub fn clamp(&self, v: f64) -> f64 {
        v.clamp(self.lo, self.hi)
    }

    /// Whether `lo <= v <= hi`.
    #[inline]
    pub fn contains(&self, v: f64) -> bool {
        (self.lo..=self.hi).contains(&v)
    }
}

/// Input ranges and rates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Steering angle delta \[rad\] (thesis eq 3.45).
    pub steering_rad: Bounds,
    /// Duty cycle D [-] (thesis eq 3.46).
    pub duty_cycle: Bounds,
    /// Largest |d delta / dt| [rad/s]: the servo's slew rate in the simulator, and the default
    /// bound on the augmented model's first input.
    pub steering_rate_radps: f64,
    /// Largest |dD/dt| [1/s].
    pub duty_rate_per_s: f64,
}

/// The car's footprint, for track limits and obstacles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Length \[m\].
    pub length_m: f64,
    /// Width \[m\].
    pub width_m: f64,
}

/// Numerical treatment of low speeds (see the crate documentation). Optional `[low_speed]`
/// table; every key defaults to [`LowSpeed::default`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowSpeed {
    /// Below this v_x [m/s] the dynamic model is purely kinematic.
    pub blend_lo_mps: f64,
    /// Above this v_x [m/s] the dynamic model is purely the slip model.
    pub blend_hi_mps: f64,
    /// Rolling resistance is `C_r0 tanh(v_x / rolling_eps_mps)` [m/s].
    pub rolling_eps_mps: f64,
    /// Time constant \[s\] with which the kinematic branch pulls v_y and omega onto the no-slip
    /// values.
    pub kinematic_tau_s: f64,
}

impl Default for LowSpeed {
    /// 0.15-0.50 m/s blend, 0.05 m/s rolling-resistance smoothing, 20 ms relaxation (reasons in
    /// the crate documentation).
    fn default() -> Self {
        Self {
            blend_lo_mps: 0.15,
            blend_hi_mps: 0.50,
            rolling_eps_mps: 0.05,
            kinematic_tau_s: 0.02,
        }
    }
}

/// Every parameter of one car, validated. Built by [`CarParams::from_toml_str`] or
/// [`CarParams::from_file`]; the fields are public for reading and for tests, and a value
/// built by hand is not checked.
#[derive(Clone, Debug, PartialEq)]
pub struct CarParams {
    /// Short name of the set.
    pub name: String,
    /// Where the values come from.
    pub source: String,
    /// Mass, inertia, geometry.
    pub chassis: Chassis,
    /// Motor and resistances, as forces.
    pub drivetrain: Drivetrain,
    /// Lateral tyre models.
    pub tyres: Tyres,
    /// No-slip model constants (given, or derived from the geometry).
    pub kinematic: Kinematic,
    /// Input ranges and rates.
    pub limits: Limits,
    /// Footprint.
    pub body: Body,
    /// Low-speed treatment.
    pub low_speed: LowSpeed,
}

/// The thesis parameter set as shipped in `configs/cars/thesis.toml`.
pub const THESIS_TOML: &str = include_str!("../../../configs/cars/thesis.toml");
/// The ORCA parameter set as shipped in `configs/cars/orca.toml`.
pub const ORCA_TOML: &str = include_str!("../../../configs/cars/orca.toml");

// ---------------------------------------------------------------------------------------------
// Raw file layout (spans kept so that validation errors can name the line).

type Num = Spanned<f64>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    name: String,
    source: String,
    chassis: RawChassis,
    drivetrain: RawDrivetrain,
    tyres: RawTyres,
    kinematic: Option<RawKinematic>,
    limits: RawLimits,
    body: RawBody,
    low_speed: Option<RawLowSpeed>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawChassis {
    mass_kg: Num,
    yaw_inertia_kgm2: Num,
    lf_m: Num,
    lr_m: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrivetrain {
    units: DrivetrainUnits,
    cm1: Num,
    cm2: Num,
    cr0: Num,
    cr2: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTyres {
    bf: Num,
    cf: Num,
    df: Num,
    br: Num,
    cr: Num,
    dr: Num,
    combined_slip: Option<Spanned<String>>,
    longitudinal_peak_ratio: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKinematic {
    c1: Option<Num>,
    c2: Option<Num>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    // A Vec, not [f64; 2]: serde's fixed arrays ignore extra elements.
    steering_rad: Spanned<Vec<f64>>,
    duty_cycle: Spanned<Vec<f64>>,
    steering_rate_radps: Num,
    duty_rate_per_s: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    length_m: Num,
    width_m: Num,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLowSpeed {
    blend_lo_mps: Option<Num>,
    blend_hi_mps: Option<Num>,
    rolling_eps_mps: Option<Num>,
    kinematic_tau_s: Option<Num>,
}

/// 1-based (line, column) of byte `offset` in `text`.
use racecars_config::line_col;

struct Checker<'a> {
    file: &'a str,
    text: &'a str,
}

impl Checker<'_> {
    fn invalid<T>(
        &self,
        key: &str,
        span: core::ops::Range<usize>,
        problem: String,
    ) -> Result<T, ParamError> {
        Err(ParamError::Invalid {
            file: self.file.to_owned(),
            line: Some(line_col(self.text, span.start).0),
            key: key.to_owned(),
            problem,
        })
    }

    fn finite(&self, key: &str, v: &Num) -> Result<f64, ParamError> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            self.invalid(key, v.span(), format!("must be a finite number, got {x}"))
        }
    }

    fn positive(&self, key: &str, v: &Num) -> Result<f64, ParamError> {
        let x = self.finite(key, v)?;
        if x > 0.0 {
            Ok(x)
        } else {
            self.invalid(key, v.span(), format!("must be > 0, got {x}"))
        }
    }

    fn in_open(&self, key: &str, v: &Num, lo: f64, hi: f64) -> Result<f64, ParamError> {
        let x = self.finite(key, v)?;
        if x > lo && x < hi {
            Ok(x)
        } else {
            self.invalid(key, v.span(), format!("must be in ({lo}, {hi}), got {x}"))
        }
    }

    /// `[lo, hi]` with finite ends, `lo < hi`, inside `[min, max]`.
    fn bounds(
        &self,
        key: &str,
        v: &Spanned<Vec<f64>>,
        min: f64,
        max: f64,
    ) -> Result<Bounds, ParamError> {
        let span = v.span();
        let &[lo, hi] = v.get_ref().as_slice() else {
            return self.invalid(
                key,
                span,
                format!("must be [lo, hi], got {} values", v.get_ref().len()),
            );
        };
        if !(lo.is_finite() && hi.is_finite()) {
            return self.invalid(
                key,
                span,
                format!("bounds must be finite, got [{lo}, {hi}]"),
            );
        }
        if lo >= hi {
            return self.invalid(
                key,
                span,
                format!("must be [lo, hi] with lo < hi, got [{lo}, {hi}]"),
            );
        }
        if lo < min || hi > max {
            return self.invalid(
                key,
                span,
                format!("must lie within [{min}, {max}], got [{lo}, {hi}]"),
            );
        }
        Ok(Bounds { lo, hi })
    }
}

impl CarParams {
    /// Parses and validates a parameter file. `source_name` (usually the path) is used in error
    /// messages only.
    ///
    /// Schema (also documented in `configs/cars/*.toml`): `name`, `source`;
    /// `[chassis] mass_kg, yaw_inertia_kgm2, lf_m, lr_m`;
    /// `[drivetrain] units ("per_mass" | "newton"), cm1, cm2, cr0, cr2`;
    /// `[tyres] bf, cf, df, br, cr, dr`; optional `[kinematic] c1, c2`;
    /// `[limits] steering_rad = [lo, hi], duty_cycle = [lo, hi], steering_rate_radps,
    /// duty_rate_per_s`; `[body] length_m, width_m`; optional
    /// `[low_speed] blend_lo_mps, blend_hi_mps, rolling_eps_mps, kinematic_tau_s`.
    /// Unknown keys are errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<CarParams, ParamError> {
        let raw: RawFile = racecars_config::parse(text, source_name)?;
        let ck = Checker {
            file: source_name,
            text,
        };

        let c = &raw.chassis;
        let chassis = Chassis {
            mass_kg: ck.positive("chassis.mass_kg", &c.mass_kg)?,
            yaw_inertia_kgm2: ck.positive("chassis.yaw_inertia_kgm2", &c.yaw_inertia_kgm2)?,
            lf_m: ck.positive("chassis.lf_m", &c.lf_m)?,
            lr_m: ck.positive("chassis.lr_m", &c.lr_m)?,
        };

        let t = &raw.tyres;
        let tyres = Tyres {
            front: Pacejka {
                b: ck.positive("tyres.bf", &t.bf)?,
                c: ck.positive("tyres.cf", &t.cf)?,
                d: ck.positive("tyres.df", &t.df)?,
            },
            rear: Pacejka {
                b: ck.positive("tyres.br", &t.br)?,
                c: ck.positive("tyres.cr", &t.cr)?,
                d: ck.positive("tyres.dr", &t.dr)?,
            },
            combined: CombinedSlip::Pure,
        };
        let mut tyres = tyres;
        let ratio = match &t.longitudinal_peak_ratio {
            Some(v) => ck.in_open("tyres.longitudinal_peak_ratio", v, 0.0, 3.0)?,
            None => 1.0,
        };
        if let Some(kind) = &t.combined_slip {
            tyres.combined = match kind.get_ref().as_str() {
                "pure" => CombinedSlip::Pure,
                "ellipse" => CombinedSlip::Ellipse {
                    longitudinal_peak_n: ratio * tyres.rear.peak_force(),
                },
                other => {
                    return ck.invalid(
                        "tyres.combined_slip",
                        kind.span(),
                        format!("must be \"pure\" or \"ellipse\", got \"{other}\""),
                    );
                }
            };
        }
        if t.longitudinal_peak_ratio.is_some() && tyres.combined == CombinedSlip::Pure {
            let v = t
                .longitudinal_peak_ratio
                .as_ref()
                .map(|v| v.span())
                .unwrap_or(0..0);
            return ck.invalid(
                "tyres.longitudinal_peak_ratio",
                v,
                "only applies with combined_slip = \"ellipse\"".to_owned(),
            );
        }
        // Beyond C = 2 the magic formula changes sign within |atan| < pi/2: not a tyre.
        for (key, v) in [("tyres.cf", &t.cf), ("tyres.cr", &t.cr)] {
            ck.in_open(key, v, 0.0, 2.0)?;
        }

        let l = &raw.limits;
        let half_pi = core::f64::consts::FRAC_PI_2;
        let limits = Limits {
            // Straight ahead must be allowed; |delta| < pi/2 keeps tan(delta) finite.
            steering_rad: ck.bounds("limits.steering_rad", &l.steering_rad, -half_pi, half_pi)?,
            // |D| <= 1.
            duty_cycle: ck.bounds("limits.duty_cycle", &l.duty_cycle, -1.0, 1.0)?,
            steering_rate_radps: ck
                .positive("limits.steering_rate_radps", &l.steering_rate_radps)?,
            duty_rate_per_s: ck.positive("limits.duty_rate_per_s", &l.duty_rate_per_s)?,
        };
        if !(limits.steering_rad.lo < 0.0 && limits.steering_rad.hi > 0.0) {
            return ck.invalid(
                "limits.steering_rad",
                l.steering_rad.span(),
                format!(
                    "must allow steering both ways (lo < 0 < hi), got [{}, {}]",
                    limits.steering_rad.lo, limits.steering_rad.hi
                ),
            );
        }
        if !(limits.duty_cycle.lo <= 0.0 && limits.duty_cycle.hi > 0.0) {
            return ck.invalid(
                "limits.duty_cycle",
                l.duty_cycle.span(),
                format!(
                    "must allow rest and forward drive (lo <= 0 < hi), got [{}, {}]",
                    limits.duty_cycle.lo, limits.duty_cycle.hi
                ),
            );
        }

        let d = &raw.drivetrain;
        let scale = match d.units {
            DrivetrainUnits::PerMass => chassis.mass_kg,
            DrivetrainUnits::Newton => 1.0,
        };
        let drivetrain = Drivetrain {
            cm1: scale * ck.positive("drivetrain.cm1", &d.cm1)?,
            cm2: scale * ck.positive("drivetrain.cm2", &d.cm2)?,
            cr0: scale * ck.positive("drivetrain.cr0", &d.cr0)?,
            cr2: scale * ck.positive("drivetrain.cr2", &d.cr2)?,
            units_in_file: d.units,
        };
        if drivetrain.cm1 * limits.duty_cycle.hi <= drivetrain.cr0 {
            return ck.invalid(
                "drivetrain.cm1",
                d.cm1.span(),
                format!(
                    "cm1 * duty_cycle.hi = {} does not overcome the rolling resistance cr0 = {}: the car cannot move",
                    d.cm1.get_ref() * limits.duty_cycle.hi,
                    d.cr0.get_ref()
                ),
            );
        }

        let wheelbase = chassis.wheelbase_m();
        let kinematic = match &raw.kinematic {
            None => Kinematic {
                c1: chassis.lr_m / wheelbase,
                c2: 1.0 / wheelbase,
            },
            Some(k) => Kinematic {
                c1: match &k.c1 {
                    Some(v) => ck.in_open("kinematic.c1", v, 0.0, 1.0)?,
                    None => chassis.lr_m / wheelbase,
                },
                c2: match &k.c2 {
                    Some(v) => ck.positive("kinematic.c2", v)?,
                    None => 1.0 / wheelbase,
                },
            },
        };

        let b = &raw.body;
        let body = Body {
            length_m: ck.positive("body.length_m", &b.length_m)?,
            width_m: ck.positive("body.width_m", &b.width_m)?,
        };

        let mut low_speed = LowSpeed::default();
        if let Some(ls) = &raw.low_speed {
            if let Some(v) = &ls.blend_lo_mps {
                low_speed.blend_lo_mps = ck.positive("low_speed.blend_lo_mps", v)?;
            }
            if let Some(v) = &ls.blend_hi_mps {
                low_speed.blend_hi_mps = ck.positive("low_speed.blend_hi_mps", v)?;
            }
            if let Some(v) = &ls.rolling_eps_mps {
                low_speed.rolling_eps_mps = ck.positive("low_speed.rolling_eps_mps", v)?;
            }
            if let Some(v) = &ls.kinematic_tau_s {
                low_speed.kinematic_tau_s = ck.positive("low_speed.kinematic_tau_s", v)?;
            }
            if low_speed.blend_hi_mps <= low_speed.blend_lo_mps {
                let (key, span) = match (&ls.blend_hi_mps, &ls.blend_lo_mps) {
                    (Some(v), _) => ("low_speed.blend_hi_mps", v.span()),
                    (None, Some(v)) => ("low_speed.blend_lo_mps", v.span()),
                    (None, None) => ("low_speed", 0..0),
                };
                return ck.invalid(
                    key,
                    span,
                    format!(
                        "blend_hi_mps ({}) must be greater than blend_lo_mps ({})",
                        low_speed.blend_hi_mps, low_speed.blend_lo_mps
                    ),
                );
            }
        }

        Ok(CarParams {
            name: raw.name,
            source: raw.source,
            chassis,
            drivetrain,
            tyres,
            kinematic,
            limits,
            body,
            low_speed,
        })
    }

    /// Reads and parses a parameter file; errors name `path`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<CarParams, ParamError> {
        let (text, name) = racecars_config::read(path.as_ref())?;
        Self::from_toml_str(&text, &name)
    }

    /// The thesis set (Tables 2.1-2.3), embedded from `configs/cars/thesis.toml`.
    pub fn thesis() -> CarParams {
        // The embedded file is not user input; the crate's tests load it.
        Self::from_toml_str(THESIS_TOML, "configs/cars/thesis.toml")
            .expect("the shipped thesis.toml is valid (tested)")
    }

    /// The ORCA set (Kyosho dNano identified at ETH), embedded from `configs/cars/orca.toml`.
    pub fn orca() -> CarParams {
        Self::from_toml_str(ORCA_TOML, "configs/cars/orca.toml")
            .expect("the shipped orca.toml is valid (tested)")
    }

    /// Longitudinal force on the car \[N\] at speed `vx` [m/s] and duty cycle `duty`:
    /// `F_rx + F_fric = C_m1 D - C_m2 D v_x - C_r0 tanh(v_x / eps) - C_r2 v_x |v_x|`
    /// (thesis eq 2.43 in ORCA's form, with the low-speed rolling resistance of the crate
    /// documentation). At full duty this is the acceleration force available at `vx`.
    #[inline]
    pub fn longitudinal_force(&self, vx: f64, duty: f64) -> f64 {
        longitudinal_force(&self.drivetrain, self.low_speed.rolling_eps_mps, vx, duty)
    }

    /// Straight-line steady speed [m/s] at duty cycle `duty`: the root of
    /// `longitudinal_force(v, duty) = 0` (0 for `duty <= 0`). The force decreases monotonically
    /// in `v` for `duty > 0`, so the root is unique; found by bisection to machine precision.
    pub fn max_speed(&self, duty: f64) -> f64 {
        if duty.is_nan() || duty <= 0.0 {
            return 0.0;
        }
        let d = &self.drivetrain;
        // Without rolling resistance the force is larger, so its root bounds ours from above.
        let (a, b) = (d.cr2, d.cm2 * duty);
        let mut hi = (-b + (b * b + 4.0 * a * d.cm1 * duty).sqrt()) / (2.0 * a);
        let mut lo = 0.0;
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.longitudinal_force(mid, duty) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// Duty cycle that holds speed `v` [m/s] on a straight (inverse of [`Self::max_speed`]);
    /// `None` where the motor cannot (`C_m1 - C_m2 v <= 0`). Not clamped to the duty limits.
    pub fn duty_for_speed(&self, v: f64) -> Option<f64> {
        let d = &self.drivetrain;
        let gain = d.cm1 - d.cm2 * v;
        let resist = d.cr0 * (v / self.low_speed.rolling_eps_mps).tanh() + d.cr2 * v * v.abs();
        (gain > 0.0).then(|| resist / gain)
    }

    /// Static normal loads (front, rear) \[N\]: `m g l_r / l` and `m g l_f / l`.
    pub fn static_axle_loads_n(&self) -> (f64, f64) {
        let c = &self.chassis;
        let w = c.mass_kg * GRAVITY / c.wheelbase_m();
        (w * c.lr_m, w * c.lf_m)
    }

    /// Largest steady lateral acceleration the tyres allow [m/s^2].
    ///
    /// In a steady turn (omega' = 0 in eq 2.40, cos delta ~ 1) `F_fy l_f = F_ry l_r` and
    /// `F_fy + F_ry = m a_y`, so the front axle carries `m a_y l_r / l` and the rear
    /// `m a_y l_f / l` (the split of the thesis's identification, eq 2.46-2.47). The axle that
    /// reaches its [`Pacejka::peak_force`] first sets the limit:
    /// `a_y,max = min(F_f,peak l / (m l_r), F_r,peak l / (m l_f))`, i.e. the smaller of the
    /// axles' peak force over their share of the weight, times g. ORCA: 8.8 m/s^2 (front-limited);
    /// thesis Table 2.3: 24 m/s^2 (rear-limited; docs/ERRATA.md explains why it is so high).
    pub fn lateral_acceleration_limit(&self) -> f64 {
        let c = &self.chassis;
        let l = c.wheelbase_m();
        let front = self.tyres.front.peak_force() * l / (c.mass_kg * c.lr_m);
        let rear = self.tyres.rear.peak_force() * l / (c.mass_kg * c.lf_m);
        front.min(rear)
    }

    /// Linear understeer gradient `K = (m / l) (l_r / C_f,alpha - l_f / C_r,alpha)`
    /// [rad per m/s^2], with the cornering stiffnesses `C_alpha = B C D`. In a steady turn of
    /// radius R at speed v, `delta = l / R + K v^2 / R` for small angles, so K > 0 (equivalently
    /// `l_f C_f,alpha < l_r C_r,alpha`) is understeer (the radius grows with speed) and K < 0
    /// oversteer (it shrinks). ORCA: +0.011 (understeer); thesis Table 2.3: -0.0071 (oversteer).
    pub fn understeer_gradient(&self) -> f64 {
        let c = &self.chassis;
        let cf = self.tyres.front.cornering_stiffness();
        let cr = self.tyres.rear.cornering_stiffness();
        c.mass_kg / c.wheelbase_m() * (c.lr_m / cf - c.lf_m / cr)
    }
}

/// See [`CarParams::longitudinal_force`]; generic so the models differentiate it exactly.
#[inline(always)]
pub(crate) fn longitudinal_force<T: Real>(d: &Drivetrain, eps: f64, vx: T, duty: T) -> T {
    duty * d.cm1 - duty * vx * d.cm2 - (vx / eps).tanh() * d.cr0 - vx * vx.abs() * d.cr2
}
