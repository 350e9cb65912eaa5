//! Vehicle models of the 1:43 race car (RaceCars thesis, sections 2.1-2.3 and 3.3).
//!
//! # Models
//!
//! | model | thesis | state | input |
//! | --- | --- | --- | --- |
//! | [`KinematicModel`] (no slip) | eq 2.16-2.19 | `[X, Y, phi, v]` | `[delta, D]` |
//! | [`DynamicModel`] (lateral slip, Pacejka) | eq 2.35-2.45 | `[X, Y, phi, v_x, v_y, omega]` | `[delta, D]` |
//! | [`AugmentedModel`] (the NMPC's) | eq 3.31-3.44 | `[X, Y, phi, v_x, v_y, omega, delta, D]` | `[d delta/dt, dD/dt]` |
//!
//! Each implements [`OdeModel`]: `f(x, u)` and its exact Jacobians, computed by forward-mode
//! automatic differentiation of the same generic code (a stack-allocated dual number), so they
//! cannot drift from `f`. [`rk4_step`] and [`rk4_step_with_sensitivities`] integrate any
//! [`OdeModel`] with fixed-size `nalgebra` types and no allocation. State and input indices are
//! the associated constants of each model (`DynamicModel::VX`, `AugmentedModel::STEERING`, ...).
//!
//! # Units
//!
//! SI throughout: positions in m in the track frame, heading `phi` in rad (counter-clockwise
//! from the X axis), velocities `v_x`, `v_y` in m/s in the body frame (x forward, y left), yaw
//! rate `omega` in rad/s, steering `delta` in rad (positive turns left), duty cycle `D` in [-1, 1].
//! Forces are in N inside the models. [`CarParams`] loads a TOML file
//! (`configs/cars/thesis.toml`, `configs/cars/orca.toml`); the thesis's Table 2.1 is per unit
//! mass and is multiplied by m on loading ([`DrivetrainUnits::PerMass`]), ORCA's values are
//! forces already.
//!
//! # Low speed
//!
//! The slip model is singular at `v_x = 0` (the slip angles divide by `v_x`) and stiff just
//! above it: its largest eigenvalue grows like `1 / v_x` (about `-70 / v_x` 1/s for the thesis
//! set, `-50 / v_x` for ORCA), so one explicit RK4 step of the NMPC's 10 ms goes unstable below
//! 0.25 m/s (thesis) or 0.18 m/s (ORCA). And the printed rolling resistance `-C_r0` would push
//! a car at rest backwards. The treatment chosen, all of it smooth so the NMPC's
//! linearisations stay sane:
//!
//! - Rolling resistance `C_r0 tanh(v_x / eps)`, `eps = 0.05 m/s` (`[low_speed]
//!   rolling_eps_mps`): odd, zero at rest, equal to `C_r0` to 1e-10 above 0.6 m/s (so the top
//!   speed is unchanged); and `C_r2 v_x^2` is written `C_r2 v_x |v_x|` (C1). Its price: with
//!   `0 < D < C_r0 / C_m1` the car creeps at a few cm/s instead of sticking.
//! - Accelerations blended between the slip model and the no-slip model, with the quintic
//!   smoothstep weight ([`DynamicModel::blend_weight`], C2 in `v_x`) over
//!   `v_x` in [0.15, 0.50] m/s (`blend_lo_mps`, `blend_hi_mps`). The no-slip branch, written in
//!   the dynamic model's states, drives `omega` and `v_y` onto the values at which both slip
//!   angles vanish, `omega* = v_x tan(delta) / l` and `v_y* = l_r omega*`: it follows their
//!   change with `v_x` and relaxes onto them with `tau = 20 ms` (`kinematic_tau_s`);
//!   `v_x' = (F_rx + F_fric) / m`. It divides by nothing and is right in reverse too. The slip
//!   angles are evaluated only where the weight is positive (`v_x > 0.15 m/s`), so they are
//!   never singular.
//!
//! Why these numbers: with them one RK4 step of 10 ms is stable on the dynamic model at every
//! speed for both sets (largest `|lambda| dt` 1.6 for the thesis set, at 0.41 m/s, and 1.1 for
//! ORCA; RK4's real-axis limit is 2.79; the relaxation adds `dt / tau = 0.5`). For a 20 ms step
//! take 2 substeps ([`rk4_substeps_with_sensitivities`]). The blend ends at 0.5 m/s, the
//! thesis's lowest target speed, and below it the slip model and the no-slip model differ by
//! the slip correction `K v^2 / l` of at most 3 % (thesis) and 4.5 % (ORCA) in radius, so the blend
//! changes little; ORCA's own code uses a similar fix (it linearises at 0.3-0.5 m/s in alexliniger/MPCC).
//!
//! So a car at rest with `D = 0` stays exactly at rest (`f = 0`), with `D > 0` it moves forward,
//! and below 0.15 m/s the dynamic model is the no-slip model (tests/behaviour.rs).
//!
//! The [`KinematicModel`] uses Table 2.1's `C1 = 0.5`, `C2 = 17.06 1/m` when the file gives them
//! (the thesis file does). Note that `1 / 17.06 = 58.6 mm`, while Table 2.2's `l_f + l_r =
//! 61.3 mm`: its circles are 4.4 % tighter than the dynamic model's no-slip limit.
//! [`KinematicModel::geometric`] uses the geometry instead.
//!
//! # Useful derived quantities
//!
//! [`CarParams::max_speed`] (straight-line top speed at a duty cycle: 4.20 m/s for ORCA and
//! 3.00 m/s for the thesis set at D = 1), [`CarParams::duty_for_speed`],
//! [`CarParams::longitudinal_force`], [`Pacejka::peak_force`],
//! [`CarParams::lateral_acceleration_limit`] (8.8 m/s^2 ORCA) and
//! [`CarParams::understeer_gradient`] (ORCA understeers, the thesis's Table 2.3 oversteers, with
//! a critical speed of 2.9 m/s, just under its top speed).
//!
//! # Errata followed (docs/ERRATA.md)
//!
//! - eq 2.39 / 3.36: `v_y' = (F_ry + F_fy cos delta - m v_x omega) / m` (printed `- F_fx cos delta`).
//! - eq 2.40 / 3.37: `F_fy` (printed `F_fl`).
//! - eq 2.41-2.42 / 3.40-3.41: `alpha_f` in the front force, `alpha_r` in the rear (printed `alpha_i`).
//! - eq 3.43: `alpha_r = atan((omega l_r - v_y) / v_x)` (printed `phi l_r`).
//! - eq 2.43: `F_rx` is a force, m times Table 2.1's bracket; Table 2.2's mass is 0.0467 kg.
//! - Table 2.1: `C_r0 = 0.1 m/s^2`, `C_r2 = 0.6 1/m` (units printed swapped).
#![warn(missing_docs)]

pub mod body;
mod dual;
mod dynamic;
mod integrate;
mod kinematic;
mod ode;
mod params;
mod state;
mod tyre;

pub use dual::{Dual, Real};
pub use dynamic::{
    AugmentedInput, AugmentedModel, AugmentedState, DynamicInput, DynamicModel, DynamicState,
};
pub use integrate::{
    rk4_step, rk4_step_with_sensitivities, rk4_substeps, rk4_substeps_with_sensitivities,
};
pub use kinematic::{KinematicInput, KinematicModel, KinematicState};
pub use ode::OdeModel;
pub use params::{
    Body, Bounds, CarParams, Chassis, CombinedSlip, Drivetrain, DrivetrainUnits, GRAVITY,
    Kinematic, Limits, LowSpeed, ORCA_TOML, ParamError, THESIS_TOML, Tyres,
};
pub use state::CarState;
pub use tyre::Pacejka;
