//! The filter against `racecars-sim`'s plant (its own integrator at 1 kHz, its own servo):
//! the truth here is not the filter's model code path.

use super::*;
use racecars_simulator::{CarState, Plant, config::PlantConfig};

/// Deterministic standard normals (xorshift64* + Box-Muller): no dependency, same on every
/// machine.
struct Gauss(u64);
impl Gauss {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    }
}

/// The VPU's measured pose noise (README, Vision): 0.19 mm, 0.0037 rad.
const POS_STD: f64 = 0.00019;
const YAW_STD: f64 = 0.0037;

/// A drive of `seconds` at 100 frames/s: (capture time, true state, noisy pose) per frame and
/// the command of each 10 ms step (sent at the frame's time). The steering weaves (a slalom
/// of 0.8 s period, +-0.25 rad) at D = 0.35 from 1 m/s: yaw rates up to about 5 rad/s and
/// slip, the regime where the pass-through filter is weakest.
fn drive(car: &CarParams, seconds: f64, seed: u64) -> Vec<(f64, CarState, Pose, (f64, f64))> {
    let mut plant = Plant::new(
        car,
        &PlantConfig::default(),
        CarState {
            vx: 1.0,
            ..Default::default()
        },
    );
    let mut g = Gauss(seed);
    let mut out = Vec::new();
    let steps = (seconds * 100.0).round() as usize;
    for k in 0..steps {
        let t = k as f64 * 0.01;
        let s = plant.state();
        let pose = Pose {
            x: s.x + POS_STD * g.normal(),
            y: s.y + POS_STD * g.normal(),
            yaw: wrap_pi(s.yaw + YAW_STD * g.normal()),
        };
        let cmd = (0.25 * (std::f64::consts::TAU * t / 0.8).sin(), 0.35);
        out.push((t, s, pose, cmd));
        plant.command(cmd.0, cmd.1);
        for _ in 0..10 {
            plant.step();
        }
    }
    out
}

fn cfg() -> EkfConfig {
    EkfConfig {
        position_std_m: POS_STD,
        yaw_std_rad: YAW_STD,
        ..EkfConfig::default()
    }
}

fn assert_spd(ekf: &Ekf) {
    let p = ekf.covariance().expect("started");
    let m = Mat6::from_fn(|r, c| p[r][c]);
    for r in 0..6 {
        for c in 0..6 {
            assert_eq!(
                m[(r, c)].to_bits(),
                m[(c, r)].to_bits(),
                "P not symmetric at {r},{c}"
            );
        }
    }
    assert!(m.cholesky().is_some(), "P not positive definite: {m}");
}

/// Feed a drive in order; the errors (posterior - truth) of every frame after `settle_s`.
fn run(ekf: &mut Ekf, frames: &[(f64, CarState, Pose, (f64, f64))], settle_s: f64) -> [f64; 6] {
    let mut sq = [0.0; 6];
    let mut n = 0.0;
    for &(t, s, z, (steer, duty)) in frames {
        ekf.on_pose(t, z, None);
        ekf.on_command(t, steer, duty);
        if t >= settle_s {
            let e = ekf.posterior().unwrap().state;
            let truth = [s.x, s.y, s.yaw, s.vx, s.vy, s.yaw_rate];
            for i in 0..6 {
                let d = if i == 2 {
                    wrap_pi(e[i] - truth[i])
                } else {
                    e[i] - truth[i]
                };
                sq[i] += d * d;
            }
            n += 1.0;
        }
    }
    sq.map(|s| (s / n).sqrt())
}

#[test]
fn converges_from_5_cm_and_0_3_rad_and_tracks_the_yaw_rate() {
    for car in [CarParams::orca(), CarParams::thesis()] {
        let frames = drive(&car, 4.0, 11);
        let mut ekf = Ekf::new(&car, cfg());
        let s0 = frames[0].1;
        // 5 cm and 0.3 rad off, at rest although the car drives at 1 m/s; the prior says so.
        assert!(ekf.start(
            -0.01,
            [s0.x + 0.035, s0.y - 0.035, s0.yaw + 0.3, 0.0, 0.0, 0.0],
            [0.05, 0.05, 0.3, 1.0, 0.5, 3.0],
        ));
        let rms = run(&mut ekf, &frames, 0.5);
        // Goals of the filter: yaw rate <= 0.1 rad/s and v_y <= 0.01 m/s RMS. Here
        // the model is the plant's, so the default settings must meet them with a margin:
        // 0.08 and 0.008 (they give 0.054-0.071 rad/s and 0.005 m/s).
        assert!(rms[5] < 0.08, "{}: yaw rate RMS {} rad/s", car.name, rms[5]);
        assert!(rms[4] < 0.008, "{}: v_y RMS {} m/s", car.name, rms[4]);
        assert!(
            rms[0] < POS_STD && rms[1] < POS_STD,
            "{}: position RMS {rms:?}",
            car.name
        );
        assert!(rms[2] < YAW_STD, "{}: heading RMS {}", car.name, rms[2]);
        assert_spd(&ekf);
        assert_eq!(ekf.counters().outliers, 0, "{:?}", ekf.counters());
    }
}

#[test]
fn a_dropped_frame_is_bridged_by_the_model() {
    let car = CarParams::orca();
    let frames = drive(&car, 3.0, 5);
    let mut ekf = Ekf::new(&car, cfg());
    for (k, &(t, s, z, (steer, duty))) in frames.iter().enumerate() {
        // Frames 150..=152 (30 ms) never arrive; the commands still do.
        if !(150..=152).contains(&k) {
            ekf.on_pose(t, z, None);
        } else {
            // Where the filter puts the car now, from the model alone.
            let e = ekf.state_at(t).unwrap().state;
            let d = ((e[0] - s.x).powi(2) + (e[1] - s.y).powi(2)).sqrt();
            assert!(d < 1e-3, "frame {k}: predicted {d} m from the truth");
            assert!(
                (e[5] - s.yaw_rate).abs() < 0.1,
                "frame {k}: yaw rate {}",
                e[5]
            );
        }
        ekf.on_command(t, steer, duty);
    }
    assert_eq!(ekf.counters().fused, frames.len() as u64 - 3);
    assert_spd(&ekf);
}

#[test]
fn an_out_of_order_frame_gives_what_in_order_gives() {
    let car = CarParams::orca();
    let frames = drive(&car, 1.5, 9);
    let mut in_order = Ekf::new(&car, cfg());
    let mut swapped = Ekf::new(&car, cfg());
    // All commands first (the car's inputs are known up front here), then the poses.
    for e in [&mut in_order, &mut swapped] {
        for &(t, _, _, (s, d)) in &frames {
            e.on_command(t, s, d);
        }
    }
    for &(t, _, z, _) in &frames {
        in_order.on_pose(t, z, None);
    }
    // Frame 100 arrives after frames 101 and 102.
    for (k, &(t, _, z, _)) in frames.iter().enumerate() {
        match k {
            100 => continue,
            102 => {
                swapped.on_pose(t, z, None);
                let (t100, _, z100, _) = frames[100];
                assert!(swapped.on_pose(t100, z100, None));
            }
            _ => {
                swapped.on_pose(t, z, None);
            }
        }
    }
    let (a, b) = (in_order.posterior().unwrap(), swapped.posterior().unwrap());
    assert_eq!(a.t, b.t);
    for i in 0..6 {
        assert!(
            (a.state[i] - b.state[i]).abs() < 1e-12,
            "component {i}: {} against {}",
            a.state[i],
            b.state[i]
        );
    }
    let c = swapped.counters();
    assert_eq!((c.fused, c.reordered), (frames.len() as u64, 1), "{c:?}");
    // A repeat and a frame older than the history are refused, and change nothing.
    let (t5, _, z5, _) = frames[5];
    assert!(!swapped.on_pose(t5, z5, None));
    let (t_last, _, z_last, _) = frames[frames.len() - 1];
    assert!(!swapped.on_pose(t_last, z_last, None));
    let c = swapped.counters();
    assert_eq!((c.too_old, c.duplicates), (1, 1), "{c:?}");
    assert_eq!(swapped.posterior().unwrap(), b);
}

#[test]
fn never_nan_and_p_stays_symmetric_positive_definite() {
    let car = CarParams::thesis();
    let frames = drive(&car, 2.0, 3);
    let mut ekf = Ekf::new(&car, cfg());
    let mut g = Gauss(77);
    for (k, &(t, _, z, (s, d))) in frames.iter().enumerate() {
        // Faults mixed in: non-finite poses and commands, a pose 3 m away (an outlier), a
        // pose at the same time twice, a huge command (clamped).
        match k % 17 {
            3 => {
                assert!(!ekf.on_pose(t, Pose { x: f64::NAN, ..z }, None));
            }
            5 => {
                ekf.on_pose(t, Pose { x: z.x + 3.0, ..z }, None);
            }
            7 => {
                ekf.on_pose(t, z, None);
                ekf.on_pose(t, z, None);
            }
            _ => {
                ekf.on_pose(t, z, Some([f64::INFINITY, 0.0, 0.0]));
            }
        }
        match k % 13 {
            4 => ekf.on_command(t, f64::NAN, d),
            6 => ekf.on_command(t, 1e9 * g.normal(), -1e9),
            _ => ekf.on_command(t, s, d),
        }
        if ekf.started() {
            let e = ekf.state_at(t + 0.02).unwrap();
            assert!(e.state.iter().chain(&e.std).all(|v| v.is_finite()), "{e:?}");
            assert_spd(&ekf);
        }
        assert!(
            ekf.state_at(f64::NAN)
                .is_none_or(|e| e.state.iter().all(|v| v.is_finite()))
        );
    }
    let c = ekf.counters();
    assert!(
        c.outliers > 0 && c.non_finite > 0 && c.duplicates > 0,
        "{c:?}"
    );
    // The outliers are single: never 5 in a row, so no restart after the first start.
    assert_eq!(c.restarts, 1, "{c:?}");
}

#[test]
fn a_car_moved_by_hand_restarts_the_filter() {
    let car = CarParams::orca();
    let frames = drive(&car, 1.0, 4);
    let mut ekf = Ekf::new(&car, cfg());
    run(&mut ekf, &frames[..50], 10.0);
    // From frame 50 on the car is 0.5 m away: refused 4 times, then taken.
    let moved = |z: Pose| Pose { x: z.x + 0.5, ..z };
    for (k, &(t, _, z, _)) in frames[50..56].iter().enumerate() {
        let fused = ekf.on_pose(t, moved(z), None);
        assert_eq!(fused, k >= 4, "pose {k} after the move");
    }
    let e = ekf.posterior().unwrap();
    assert!((e.state[0] - moved(frames[55].2).x).abs() < 1e-3, "{e:?}");
    assert_eq!(ekf.counters().restarts, 2);
    // A start refuses what it cannot use.
    assert!(!ekf.start(0.0, [0.0; 6], [0.0; 6]));
    assert!(!ekf.start(f64::NAN, [0.0; 6], [1.0; 6]));
}

#[test]
fn settings_are_checked_by_key() {
    assert!(EkfConfig::default().validate().is_ok());
    let bad = EkfConfig {
        yaw_std_rad: -1.0,
        ..EkfConfig::default()
    };
    assert_eq!(bad.validate().unwrap_err().key, "yaw_std_rad");
    let bad = EkfConfig {
        input_delay_s: 1.0,
        ..EkfConfig::default()
    };
    assert_eq!(bad.validate().unwrap_err().key, "input_delay_s");
}

#[test]
#[ignore]
fn tune() {
    for car in [CarParams::orca(), CarParams::thesis()] {
        let frames = drive(&car, 4.0, 11);
        for qa in [0.05, 0.2, 0.5, 2.0] {
            for qw in [0.3, 1.0, 3.0, 10.0] {
                let mut ekf = Ekf::new(
                    &car,
                    EkfConfig {
                        process_accel_std_mps2: qa,
                        process_yaw_accel_std_radps2: qw,
                        ..cfg()
                    },
                );
                let rms = run(&mut ekf, &frames, 0.5);
                println!(
                    "{} qa {qa} qw {qw}: vx {:.4} vy {:.4} w {:.4} pos {:.5}",
                    car.name, rms[3], rms[4], rms[5], rms[0]
                );
            }
        }
    }
}
