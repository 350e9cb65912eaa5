//! The fake VPU: the estimates a camera and Kalman filter would deliver, made from the true
//! state with configurable noise, latency and dropouts. Frames are captured at `rate_hz` on the
//! simulation clock; a dropped frame still uses up its frame number, so the VCU sees the gap.

use crate::config::FakeVpuConfig;
use crate::delay::DelayLine;
use crate::noise::Noise;
use crate::plant::CarState;
use racecars_protocol::{ObstacleList, Pose, StateEstimate, Timestamp, TrackingStatus};

/// Estimates that can wait for their send time at once (1 s of latency at 1 kHz).
const QUEUE_CAPACITY: usize = 1024;

/// Produces [`StateEstimate`]s from the true state.
#[derive(Debug, Clone)]
pub struct FakeVpu {
    cfg: FakeVpuConfig,
    noise: Noise,
    period: f64,
    next_frame: u64,
    /// Estimates built but not yet sent, due at their send time.
    queue: DelayLine<StateEstimate>,
    dropped: u64,
}

impl FakeVpu {
    /// A fake VPU whose first frame is captured at time 0.
    pub fn new(cfg: &FakeVpuConfig) -> Self {
        FakeVpu {
            cfg: cfg.clone(),
            noise: Noise::new(cfg.seed),
            period: 1.0 / cfg.rate_hz,
            next_frame: 0,
            queue: DelayLine::with_capacity(QUEUE_CAPACITY, empty_estimate()),
            dropped: 0,
        }
    }

    /// Capture time of the next frame, s.
    pub fn next_capture_time(&self) -> f64 {
        self.next_frame as f64 * self.period
    }

    /// The earliest time at which something happens: a capture or a send.
    pub fn next_event_time(&self) -> f64 {
        let capture = self.next_capture_time();
        self.queue.next_due().map_or(capture, |d| d.min(capture))
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Capture a frame of car `car_id` now if one is due at `t` (call at every plant step).
    pub fn capture_if_due(
        &mut self,
        t: f64,
        car_id: u32,
        car: &CarState,
        obstacles: &ObstacleList,
    ) {
        // Half a plant step of slack so rounding never skips a frame.
        while self.next_capture_time() <= t + 1e-9 {
            let frame = self.next_frame;
            self.next_frame += 1;
            if self.noise.chance(self.cfg.dropout) {
                self.dropped += 1;
                continue;
            }
            let c = &self.cfg;
            let (pv, yv, vv, rv) = (
                c.position_std_m.powi(2),
                c.yaw_std_rad.powi(2),
                c.velocity_std_mps.powi(2),
                c.yaw_rate_std_radps.powi(2),
            );
            let est = StateEstimate {
                frame_seq: frame + 1,
                capture_time: Timestamp::from_secs_f64(t),
                send_time: Timestamp::from_secs_f64(t + c.latency_s),
                pose: Pose {
                    x: car.x + self.noise.normal(c.position_std_m),
                    y: car.y + self.noise.normal(c.position_std_m),
                    yaw: wrap_angle(car.yaw + self.noise.normal(c.yaw_std_rad)),
                },
                vx: car.vx + self.noise.normal(c.velocity_std_mps),
                vy: car.vy + self.noise.normal(c.velocity_std_mps),
                yaw_rate: car.yaw_rate + self.noise.normal(c.yaw_rate_std_radps),
                variances: [pv, pv, yv, vv, vv, rv],
                status: TrackingStatus::Tracking,
                obstacles: *obstacles,
                confidence: 1.0,
                car_id,
            };
            if self.queue.push(t + c.latency_s, est).is_some() {
                // More than QUEUE_CAPACITY estimates in flight: the oldest is lost.
                self.dropped += 1;
            }
        }
    }

    /// The next estimate whose send time has come by `t`.
    pub fn pop_ready(&mut self, t: f64) -> Option<StateEstimate> {
        self.queue.pop_due(t + 1e-9).map(|(_, est)| est)
    }
}

/// The filler of the queue's unused slots.
fn empty_estimate() -> StateEstimate {
    StateEstimate {
        frame_seq: 0,
        capture_time: Timestamp(0),
        send_time: Timestamp(0),
        pose: Pose::default(),
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        variances: [0.0; 6],
        status: TrackingStatus::Lost,
        obstacles: ObstacleList::new(),
        confidence: 0.0,
        car_id: 0,
    }
}

/// An angle in (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car() -> CarState {
        CarState {
            x: 1.0,
            y: 2.0,
            yaw: 7.0,
            vx: 0.5,
            ..Default::default()
        }
    }

    #[test]
    fn frames_at_the_rate_sent_after_the_latency() {
        let cfg = FakeVpuConfig {
            rate_hz: 40.0,
            latency_s: 0.01,
            ..Default::default()
        };
        let mut v = FakeVpu::new(&cfg);
        let obstacles = ObstacleList::new();
        let mut sent = Vec::new();
        for k in 0..=1000 {
            let t = k as f64 * 0.001;
            v.capture_if_due(t, 0, &car(), &obstacles);
            while let Some(e) = v.pop_ready(t) {
                sent.push((t, e));
            }
        }
        // Captures at 0, 25, ..., 1000 ms: 41 frames; the one at 1000 ms is not sent yet.
        assert_eq!(sent.len(), 40);
        for (i, (t, e)) in sent.iter().enumerate() {
            assert_eq!(e.frame_seq, i as u64 + 1);
            let capture = i as f64 * 0.025;
            assert!((e.capture_time.as_secs_f64() - capture).abs() < 1e-9);
            assert!(
                (t - capture - 0.01).abs() < 1e-9,
                "sent {t} for capture {capture}"
            );
            // No noise configured: the estimate is the truth, yaw wrapped.
            assert_eq!(e.pose.x, 1.0);
            assert!((e.pose.yaw - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
        }
    }

    #[test]
    fn dropouts_leave_gaps_in_the_frame_numbers() {
        let cfg = FakeVpuConfig {
            rate_hz: 100.0,
            dropout: 0.3,
            seed: 5,
            ..Default::default()
        };
        let mut v = FakeVpu::new(&cfg);
        let obstacles = ObstacleList::new();
        let mut seqs = Vec::new();
        for k in 0..10_000 {
            let t = k as f64 * 0.001;
            v.capture_if_due(t, 0, &car(), &obstacles);
            while let Some(e) = v.pop_ready(t) {
                seqs.push(e.frame_seq);
            }
        }
        let frames = 1000.0;
        let lost = frames - seqs.len() as f64;
        // Binomial(1000, 0.3): mean 300, standard deviation 14.5; allow four.
        assert!((lost - 300.0).abs() < 58.0, "lost {lost}");
        assert_eq!(v.dropped() as f64, lost);
        assert!(seqs.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let cfg = FakeVpuConfig {
            rate_hz: 1000.0,
            position_std_m: 0.002,
            ..Default::default()
        };
        let mut v = FakeVpu::new(&cfg);
        let obstacles = ObstacleList::new();
        let mut errs = Vec::new();
        for k in 0..20_000 {
            let t = k as f64 * 0.001;
            v.capture_if_due(t, 0, &car(), &obstacles);
            while let Some(e) = v.pop_ready(t) {
                errs.push(e.pose.x - 1.0);
                assert_eq!(e.variances[0], 0.002f64.powi(2));
            }
        }
        let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
        // 20 000 samples: the RMS is within 2 % of sigma with overwhelming probability.
        assert!((rms - 0.002).abs() < 0.00004, "rms {rms}");
    }
}
