//! Re-simulation of a minimum-time solution in time: the check that the optimum is a
//! trajectory of the car's time-domain model and not an artefact of the spatial discretisation.

use nalgebra::SVector;
use racecars_model::{AugmentedModel, CarParams, rk4_substeps};
use racecars_track::Track;
use serde::Serialize;

use crate::MinTimeSolution;
use crate::spatial::{DDELTA, DDUTY, DELTA, DUTY, MU, N, OMEGA, VX, VY};

/// How far the time-domain model strays from the planned path under the optimum's inputs.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Resimulation {
    /// Each interval re-simulated alone, from the planned state at its start for the planned
    /// time with the planned rates (the time-domain AugmentedModel, RK4 with 1 ms substeps):
    /// the largest distance between where it ends and the next planned node, m.
    pub interval_max_m: f64,
    /// The same, the largest speed difference, m/s.
    pub interval_max_speed_mps: f64,
    /// The whole lap open loop from the first node: the largest distance from the planned node
    /// at the planned time, m, and where it first exceeds 1 cm (centre-line s, m; `None` if
    /// never). Open loop at the limit amplifies every rounding difference, so this measures how
    /// far the optimum can be flown blind.
    pub open_loop_max_m: f64,
    /// See `open_loop_max_m`.
    pub open_loop_1cm_at_s: Option<f64>,
}

fn global_state(track: &Track, s: f64, z: &[f64; 9]) -> SVector<f64, 8> {
    let smp = track.sample(s);
    let p = smp.position - smp.normal * z[N];
    let theta = smp.tangent.y.atan2(smp.tangent.x);
    SVector::from([
        p.x,
        p.y,
        theta + z[MU],
        z[VX],
        z[VY],
        z[OMEGA],
        z[DELTA],
        z[DUTY],
    ])
}

fn substeps(dt: f64) -> usize {
    ((dt / 1e-3).ceil() as usize).max(1)
}

/// Re-simulates `sol` with `car`'s time-domain model (see [`Resimulation`]).
pub fn resimulate(track: &Track, car: &CarParams, sol: &MinTimeSolution) -> Resimulation {
    let m = AugmentedModel::new(car);
    let nn = sol.z.len();
    let mut r = Resimulation {
        interval_max_m: 0.0,
        interval_max_speed_mps: 0.0,
        open_loop_max_m: 0.0,
        open_loop_1cm_at_s: None,
    };
    let mut open = global_state(track, sol.s[0], &sol.z[0]);
    for k in 0..nn {
        let kn = (k + 1) % nn;
        let dt = sol.interval_time[k];
        let u = SVector::from([sol.z[k][DDELTA], sol.z[k][DDUTY]]);
        let n = substeps(dt);
        let x0 = global_state(track, sol.s[k], &sol.z[k]);
        let x1 = rk4_substeps(&m, &x0, &u, dt, n);
        let target = global_state(track, sol.s[kn], &sol.z[kn]);
        let d = (x1[0] - target[0]).hypot(x1[1] - target[1]);
        r.interval_max_m = r.interval_max_m.max(d);
        r.interval_max_speed_mps = r
            .interval_max_speed_mps
            .max((x1[3] - target[3]).abs().max((x1[4] - target[4]).abs()));
        open = rk4_substeps(&m, &open, &u, dt, n);
        let e = (open[0] - target[0]).hypot(open[1] - target[1]);
        if e.is_finite() {
            r.open_loop_max_m = r.open_loop_max_m.max(e);
        } else {
            r.open_loop_max_m = f64::INFINITY;
        }
        if (e > 0.01 || !e.is_finite()) && r.open_loop_1cm_at_s.is_none() {
            r.open_loop_1cm_at_s = Some(sol.s[kn]);
        }
    }
    r
}
