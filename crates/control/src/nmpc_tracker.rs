//! The NMPC (thesis section 3.3) and its no-slip baseline as [`Tracker`]s.

use crate::controller::{CarMeasurement, Tracker, TrackerAnswer};
use racecars_nmpc::{Measurement, Nmpc, Reference, StageReference, StepStatus, TrackingModel};
use racecars_planner::TrajectoryPoint;

/// Thread CPU time, s (`CLOCK_THREAD_CPUTIME_ID`), 0 where the clock is not available.
pub fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
}

/// An NMPC with its reference buffer.
pub struct NmpcTracker<M: TrackingModel<NX>, const NX: usize> {
    nmpc: Nmpc<M, NX>,
    reference: Reference,
    cpu_at_prepare: f64,
    reference_ok: bool,
}

impl<M: TrackingModel<NX>, const NX: usize> NmpcTracker<M, NX> {
    /// Wrap a controller.
    pub fn new(nmpc: Nmpc<M, NX>) -> Self {
        let reference = Reference::new(nmpc.horizon());
        NmpcTracker {
            nmpc,
            reference,
            cpu_at_prepare: 0.0,
            reference_ok: false,
        }
    }

    /// The controller.
    pub fn nmpc(&self) -> &Nmpc<M, NX> {
        &self.nmpc
    }
}

impl<M: TrackingModel<NX>, const NX: usize> Tracker for NmpcTracker<M, NX> {
    fn horizon(&self) -> usize {
        self.nmpc.horizon()
    }

    fn ts(&self) -> f64 {
        self.nmpc.sample_time()
    }

    fn prepare(&mut self, reference: &[TrajectoryPoint]) {
        self.cpu_at_prepare = thread_cpu_seconds();
        for (st, p) in self.reference.stages_mut().iter_mut().zip(reference) {
            *st = StageReference {
                x: p.x,
                y: p.y,
                phi: p.phi,
                v: p.vx,
                kappa: p.kappa,
                full: p
                    .state
                    .map(|f| [f.phi, f.vx, f.vy, f.omega, f.delta, f.duty]),
            };
        }
        // A refused reference leaves the previous one, shifted, in use (the NMPC's rule).
        self.reference_ok = self.nmpc.prepare(&self.reference).is_ok();
    }

    fn feedback(&mut self, m: &CarMeasurement) -> TrackerAnswer {
        let r = self.nmpc.feedback(&Measurement {
            x: m.x,
            y: m.y,
            yaw: m.yaw,
            vx: m.vx,
            vy: m.vy,
            yaw_rate: m.yaw_rate,
        });
        let cpu = thread_cpu_seconds() - self.cpu_at_prepare;
        TrackerAnswer {
            steering: r.command.steering,
            duty_cycle: r.command.duty_cycle,
            prepare_s: r.timings.preparation.as_secs_f64(),
            feedback_s: r.timings.feedback.as_secs_f64(),
            cpu_s: cpu.max(0.0),
            qp_iterations: r.qp_iterations,
            fallback: !matches!(r.status, StepStatus::Solved) || !self.reference_ok,
            border_slack_m: r.border_slack_m,
        }
    }

    fn reset(&mut self) {
        self.nmpc.reset();
    }

    fn position_covariance(&self, k: usize) -> Option<[f64; 3]> {
        (k <= self.nmpc.horizon()).then(|| self.nmpc.position_covariance(k))
    }

    fn set_state_std(&mut self, std: Option<[f64; 6]>) {
        self.nmpc.set_state_std(std);
    }

    fn set_borders(&mut self, borders: &[racecars_nmpc::StageBorder]) {
        for (b, new) in self.reference.borders_mut().iter_mut().zip(borders) {
            *b = *new;
        }
    }

    /// Both models start their state with X, Y, phi and the forward speed (v_x of the slip
    /// model, v of the no-slip one).
    fn predicted(&self, k: usize) -> Option<[f64; 4]> {
        (k <= self.nmpc.horizon()).then(|| {
            let x = self.nmpc.predicted_state(k);
            [x[0], x[1], x[2], x[3]]
        })
    }
}
