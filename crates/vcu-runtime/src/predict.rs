//! Latency compensation: the estimate is of the moment the camera exposed its frame; the
//! command acts now. The state is predicted forward over the latency with the slip model
//! (thesis eq 2.35-2.45, [`DynamicModel`]) under the commands that were applied meanwhile
//! (the last command sent, held: the VCU sends one per step).
//!
//! **Latency.** When the VPU's clock and the VCU's are comparable (both CLOCK_REALTIME, kept
//! in step by NTP or PTP), the latency is `now - capture_time`. They are taken as *not*
//! comparable when that is negative (capture in the future) or over 0.5 s; then the latency
//! is the VPU's own part, `send_time - capture_time`, plus the time the estimate has waited
//! at the VCU since it arrived (on the VCU's clock). `racecars-sim` stamps simulation time,
//! which starts at 0, so with it the second rule applies.

use racecars_control::CarMeasurement;
use racecars_model::{DynamicInput, DynamicModel, DynamicState, rk4_step};
use racecars_protocol::Timestamp;

/// Clocks further apart than this are not comparable, s.
pub const COMPARABLE_WITHIN_S: f64 = 0.5;
/// The longest prediction, s (a longer one is an estimate the watchdog has called stale).
pub const MAX_PREDICTION_S: f64 = 0.25;
/// RK4 substep, s.
const SUBSTEP_S: f64 = 0.002;

/// The latency to compensate, s, and whether the clocks were comparable (see the module docs).
pub fn latency(
    capture: Timestamp,
    send: Timestamp,
    now_realtime: Timestamp,
    waited_s: f64,
) -> (f64, bool) {
    let age = now_realtime.seconds_since(capture);
    if (0.0..=COMPARABLE_WITHIN_S).contains(&age) {
        return (age, true);
    }
    let vpu = send.seconds_since(capture).clamp(0.0, COMPARABLE_WITHIN_S);
    (vpu + waited_s.max(0.0), false)
}

/// `m` predicted `dt` seconds ahead under its own `steering` and `duty_cycle` (RK4, 2 ms
/// substeps; `dt` clamped to [0, MAX_PREDICTION_S]). A non-finite result returns `m`.
pub fn predict(model: &DynamicModel, m: &CarMeasurement, dt: f64) -> CarMeasurement {
    let dt = if dt.is_finite() {
        dt.clamp(0.0, MAX_PREDICTION_S)
    } else {
        0.0
    };
    if dt == 0.0 {
        return *m;
    }
    let n = (dt / SUBSTEP_S).ceil().max(1.0) as usize;
    let h = dt / n as f64;
    let u = DynamicInput::new(m.steering, m.duty_cycle);
    let mut x = DynamicState::from([m.x, m.y, m.yaw, m.vx, m.vy, m.yaw_rate]);
    for _ in 0..n {
        x = rk4_step(model, &x, &u, h);
    }
    if !x.iter().all(|v| v.is_finite()) {
        return *m;
    }
    CarMeasurement {
        x: x[0],
        y: x[1],
        yaw: x[2],
        vx: x[3],
        vy: x[4],
        yaw_rate: x[5],
        ..*m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_rules() {
        let s = |x: f64| Timestamp::from_secs_f64(x);
        // Comparable clocks: now - capture.
        let (l, ok) = latency(s(100.0), s(100.004), s(100.03), 0.001);
        assert!(ok && (l - 0.03).abs() < 1e-9);
        // Capture in the future, or far in the past: the VPU's part plus the wait here.
        let (l, ok) = latency(s(100.0), s(100.004), s(99.0), 0.002);
        assert!(!ok && (l - 0.006).abs() < 1e-9);
        let (l, ok) = latency(s(3.0), s(3.0), s(1.7e9), 0.005);
        assert!(!ok && (l - 0.005).abs() < 1e-9);
    }

    #[test]
    fn prediction_moves_the_car_along_its_heading() {
        let car = racecars_model::CarParams::orca();
        let model = DynamicModel::new(&car);
        let m = CarMeasurement {
            x: 1.0,
            y: 2.0,
            yaw: std::f64::consts::FRAC_PI_2,
            vx: 1.0,
            duty_cycle: 0.2,
            ..Default::default()
        };
        let p = predict(&model, &m, 0.02);
        // Straight at about 1 m/s for 20 ms: 2 cm along +y; speed changes by at most a few
        // cm/s in 20 ms (the ORCA car's acceleration is below 5 m/s^2): 2 mm on the distance.
        assert!((p.y - 2.02).abs() < 2e-3, "{p:?}");
        assert!((p.x - 1.0).abs() < 1e-6);
        assert_eq!(predict(&model, &m, 0.0), m);
        assert_eq!(predict(&model, &m, f64::NAN), m);
    }
}
