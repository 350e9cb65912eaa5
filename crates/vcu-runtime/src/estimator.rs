//! The VCU's state estimator, one code path for `vcu run`, `vcu simulate` and `vcu replay`:
//! - `vpu` (pass-through): the VPU's latest estimate as it is, predicted over its latency by
//!   the caller (`vcu run`'s [`crate::predict`]);
//! - `ekf`: the extended Kalman filter of `racecars-estimation`, fusing every pose the VPU saw
//!   with the commands this VCU sent, at the poses' capture times; the controller gets its
//!   state predicted to the step's time (the EKF is its own latency compensation).
//!
//! **Capture times on the VCU's clock.** The EKF needs each pose's capture time on the step
//! clock, precisely: 10 ms of error at 3 m/s is 3 cm. The time a datagram is read is not it
//! (it may wait in the socket for up to a step). When the VPU's clock and the VCU's are
//! comparable ([`crate::predict::latency`]), the capture time is the step
//! clock's now minus the estimate's age on the shared clock, both taken at the same instant.
//! Otherwise (the simulator stamps simulated time) it is the capture stamp plus the clocks'
//! offset, estimated as the smallest `read time - capture stamp - the VPU's own part` seen
//! ([`ClockMap`]): the stamps keep their exact spacing, and the offset errs by the smallest
//! transit time (well under a millisecond on one machine).
//!
//! Every received estimate is kept for the step's record (at most
//! [`racecars_telemetry::MAX_RECEIVED`], the rest counted), with what the EKF made of it, so
//! that `vcu replay` can feed the same poses to the same filter and `vcu estimates` can
//! compare both filters with a simulator's truth.

use racecars_control::CarMeasurement;
use racecars_estimation::{Ekf, EkfConfig, Pose};
use racecars_model::CarParams;
use racecars_protocol::{StateEstimate, TrackingStatus};
use racecars_telemetry::{MAX_RECEIVED, ReceivedEstimate};

/// Maps the VPU's capture stamps onto the step clock when the clocks are not comparable: the
/// offset is the least `read - stamp - vpu_part` seen, allowed to rise by [`Self::DRIFT`]
/// (100 ppm: quartz clocks drift by tens) and restarted when a sample is more than
/// [`Self::JUMP_S`] away (a VPU or simulator restarted its clock).
#[derive(Debug, Clone, Copy, Default)]
pub struct ClockMap {
    offset: Option<f64>,
    at: f64,
}

impl ClockMap {
    /// Rise allowed per second of the step clock.
    pub const DRIFT: f64 = 1e-4;
    /// A sample this far from the offset restarts it, s.
    pub const JUMP_S: f64 = 0.5;

    /// The step-clock time of a capture stamped `stamp_s`, read at `read_s` after the VPU
    /// spent `vpu_part_s` on it.
    pub fn map(&mut self, stamp_s: f64, vpu_part_s: f64, read_s: f64) -> f64 {
        let sample = read_s - stamp_s - vpu_part_s;
        let o = match self.offset {
            Some(o) if (sample - o).abs() <= Self::JUMP_S => {
                (o + Self::DRIFT * (read_s - self.at).max(0.0)).min(sample)
            }
            _ => sample,
        };
        self.offset = Some(o);
        self.at = read_s;
        stamp_s + o
    }
}

/// The estimator of a run.
pub struct StateFilter {
    ekf: Option<Box<Ekf>>,
    clock: ClockMap,
    received: Vec<ReceivedEstimate>,
    dropped: u32,
}

impl StateFilter {
    /// `cfg`: the EKF's settings; none for the pass-through.
    pub fn new(car: &CarParams, cfg: Option<EkfConfig>) -> Self {
        StateFilter {
            ekf: cfg.map(|c| Box::new(Ekf::new(car, c))),
            clock: ClockMap::default(),
            received: Vec::with_capacity(MAX_RECEIVED),
            dropped: 0,
        }
    }

    /// The EKF, if it is one.
    pub fn ekf(&self) -> Option<&Ekf> {
        self.ekf.as_deref()
    }

    /// An estimate read at `read_s` (step clock); `age_s`: its age on a clock shared with the
    /// VPU, when there is one (see the module docs).
    pub fn on_estimate_read(&mut self, e: &StateEstimate, read_s: f64, age_s: Option<f64>) {
        let t = match age_s {
            Some(age) => read_s - age,
            None => {
                let part = e
                    .send_time
                    .seconds_since(e.capture_time)
                    .clamp(0.0, crate::predict::COMPARABLE_WITHIN_S);
                self.clock.map(e.capture_time.as_secs_f64(), part, read_s)
            }
        };
        self.on_estimate(e, t);
    }

    /// An estimate arrived; `t_capture` is its capture time on the step clock.
    pub fn on_estimate(&mut self, e: &StateEstimate, t_capture: f64) {
        let rec = ReceivedEstimate {
            frame_seq: e.frame_seq,
            capture_time_ns: e.capture_time.0,
            t_capture_s: t_capture,
            vpu: [e.pose.x, e.pose.y, e.pose.yaw, e.vx, e.vy, e.yaw_rate],
            seen: e.status == TrackingStatus::Tracking,
            fused: false,
            posterior: None,
        };
        self.on_received(rec);
    }

    /// A received estimate as recorded (`vcu replay`): fused as it was at the time. Returns
    /// the record with what the filter made of it now.
    pub fn on_received(&mut self, mut rec: ReceivedEstimate) -> ReceivedEstimate {
        if let Some(ekf) = self.ekf.as_deref_mut()
            && rec.seen
        {
            let v = rec.vpu;
            let pose = Pose {
                x: v[0],
                y: v[1],
                yaw: v[2],
            };
            rec.fused = ekf.on_pose(rec.t_capture_s, pose, Some([v[3], v[4], v[5]]));
            rec.posterior = rec
                .fused
                .then(|| ekf.posterior().map(|p| p.state))
                .flatten();
        }
        if self.received.len() < MAX_RECEIVED {
            self.received.push(rec);
        } else {
            self.dropped += 1;
        }
        rec
    }

    /// A command was sent at `t` (step clock).
    pub fn on_command(&mut self, t: f64, steering: f64, duty_cycle: f64) {
        if let Some(ekf) = self.ekf.as_deref_mut() {
            ekf.on_command(t, steering, duty_cycle);
        }
    }

    /// The EKF's state at `now` with the actuators of `passed` (the last command, as the
    /// pass-through gives them); `passed` itself for the pass-through or before the EKF's
    /// first pose.
    pub fn state(&self, now: f64, passed: &CarMeasurement) -> CarMeasurement {
        self.state_and_std(now, passed).0
    }

    /// [`StateFilter::state`] and [`StateFilter::state_std`] from one prediction of the EKF.
    fn state_and_std(
        &self,
        now: f64,
        passed: &CarMeasurement,
    ) -> (CarMeasurement, Option<[f64; 6]>) {
        match self.ekf.as_deref().and_then(|e| e.state_at(now)) {
            Some(e) => {
                let [x, y, yaw, vx, vy, w] = e.state;
                let m = CarMeasurement {
                    x,
                    y,
                    yaw,
                    vx,
                    vy,
                    yaw_rate: w,
                    ..*passed
                };
                (m, Some(e.std))
            }
            None => (*passed, None),
        }
    }

    /// The standard deviations of the EKF's state at `now` (`[X, Y, phi, v_x, v_y, omega]`);
    /// `None` for the pass-through or before the EKF's first pose.
    pub fn state_std(&self, now: f64) -> Option<[f64; 6]> {
        self.ekf
            .as_deref()
            .and_then(|e| e.state_at(now))
            .map(|e| e.std)
    }

    /// The state `vcu run` gives its controller (and `vcu replay` again): the EKF's at `now`
    /// once it has a pose, else the estimate `measured` predicted over its latency `lat` with
    /// `model` (the pass-through's latency compensation).
    pub fn controller_state(
        &self,
        now: f64,
        measured: &CarMeasurement,
        model: &racecars_model::DynamicModel,
        lat: f64,
    ) -> CarMeasurement {
        self.controller_state_and_std(now, measured, model, lat).0
    }

    /// [`StateFilter::controller_state`] and the EKF's standard deviations at `now` (none
    /// before its first pose or for the pass-through), from one prediction.
    pub fn controller_state_and_std(
        &self,
        now: f64,
        measured: &CarMeasurement,
        model: &racecars_model::DynamicModel,
        lat: f64,
    ) -> (CarMeasurement, Option<[f64; 6]>) {
        if self.ekf().is_some_and(|k| k.started()) {
            self.state_and_std(now, measured)
        } else {
            (crate::predict::predict(model, measured, lat), None)
        }
    }

    /// The estimates received since the last call, into a step record.
    pub fn take_received(&mut self, into: &mut Vec<ReceivedEstimate>, dropped: &mut u32) {
        into.clear();
        into.extend_from_slice(&self.received);
        *dropped = self.dropped;
        self.received.clear();
        self.dropped = 0;
    }

    /// Forget the received list (a step that records nothing).
    pub fn clear_received(&mut self) {
        self.received.clear();
        self.dropped = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::ClockMap;

    #[test]
    fn the_clock_map_keeps_the_stamps_spacing_and_the_least_offset() {
        let mut c = ClockMap::default();
        // Stamps every 10 ms on a clock 100 s behind; read 0.3 to 9.3 ms late.
        let late = [0.004, 0.0093, 0.0003, 0.006, 0.002];
        let mut mapped = Vec::new();
        for k in 0..50 {
            let stamp = 1.0 + 0.01 * k as f64;
            mapped.push(c.map(stamp, 0.0, stamp + 100.0 + late[k % 5]));
        }
        // After the earliest read (k = 2), every stamp maps to stamp + 100.0003 within the
        // drift allowance (100 ppm of half a second: 50 us).
        for (k, m) in mapped.iter().enumerate().skip(2) {
            let want = 1.0 + 0.01 * k as f64 + 100.0003;
            assert!((m - want).abs() < 6e-5, "{k}: {m} against {want}");
        }
        // A restarted clock (stamps from 0 again) restarts the offset.
        let m = c.map(0.0, 0.0, 101.5);
        assert!((m - 101.5).abs() < 1e-12);
    }

    /// The VCU's per-step use of the estimator allocates nothing: estimates in (more than a
    /// record holds), commands, the state, the record's copy.
    #[test]
    fn a_step_of_the_estimator_allocates_nothing() {
        use racecars_protocol::{Pose, StateEstimate, Timestamp, TrackingStatus};
        let car = racecars_model::CarParams::orca();
        let mut f = super::StateFilter::new(&car, Some(racecars_estimation::EkfConfig::default()));
        let mut into = Vec::with_capacity(racecars_telemetry::MAX_RECEIVED);
        let mut dropped = 0;
        let est = |k: u64| StateEstimate {
            frame_seq: k,
            capture_time: Timestamp::from_secs_f64(k as f64 * 0.01),
            send_time: Timestamp::from_secs_f64(k as f64 * 0.01 + 0.001),
            pose: Pose {
                x: k as f64 * 0.01,
                y: 0.0,
                yaw: 0.0,
            },
            vx: 1.0,
            vy: 0.0,
            yaw_rate: 0.0,
            variances: [0.0; 6],
            status: TrackingStatus::Tracking,
            obstacles: Default::default(),
            confidence: 1.0,
            car_id: 0,
        };
        let passed = racecars_control::CarMeasurement::default();
        for k in 0..300 {
            f.on_estimate_read(&est(k), 5.0 + k as f64 * 0.01, None);
            f.on_command(5.0 + k as f64 * 0.01, 0.0, 0.3);
            f.take_received(&mut into, &mut dropped);
        }
        let (n, ()) = racecars_testkit::allocations(|| {
            for k in 300..600 {
                let now = 5.0 + k as f64 * 0.01;
                f.on_estimate_read(&est(k), now, None);
                if k % 50 == 0 {
                    // A burst: more than a step's record holds.
                    for j in 0..20 {
                        f.on_estimate_read(&est(k), now, Some(0.001 * j as f64));
                    }
                }
                let m = f.state(now + 0.005, &passed);
                assert!(m.x.is_finite());
                f.on_command(now, 0.0, 0.3);
                f.take_received(&mut into, &mut dropped);
            }
        });
        assert_eq!(n, 0, "the estimator allocated {n} times");
    }
}
