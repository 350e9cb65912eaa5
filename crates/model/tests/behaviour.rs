//! What the models must do when driven: circles at constant inputs, top speed, start and stop.
//!
//! Simulations use RK4 at 1 ms (the simulator's plant step; its integration error is far below
//! every tolerance here) and run until the state no longer changes (checked, not assumed).

use racecars_model::{
    AugmentedModel, CarParams, DynamicInput, DynamicModel, DynamicState, KinematicInput,
    KinematicModel, KinematicState, OdeModel, rk4_step,
};

const DT: f64 = 1e-3;

fn both() -> [CarParams; 2] {
    [CarParams::thesis(), CarParams::orca()]
}

/// Drives the dynamic model at constant (delta, D) from a state near the circle until steady.
/// Returns (speed of the centre of gravity, signed radius of its path).
fn dynamic_circle(p: &CarParams, delta: f64, duty: f64, v0: f64) -> (f64, f64) {
    let m = DynamicModel::new(p);
    let k = delta.tan() / p.chassis.wheelbase_m();
    let mut x = DynamicState::from([0.0, 0.0, 0.0, v0, v0 * k * p.chassis.lr_m, v0 * k]);
    let u = DynamicInput::from([delta, duty]);
    // 60 s: more than 15 of the slowest (longitudinal, about 4 s at 0.3 m/s) time constants.
    let steps = 60_000;
    let mut omega_before = 0.0;
    for i in 0..steps {
        x = rk4_step(&m, &x, &u, DT);
        if i == steps - 1000 {
            omega_before = x[DynamicModel::OMEGA];
        }
    }
    let omega = x[DynamicModel::OMEGA];
    assert!(
        (omega - omega_before).abs() <= 1e-6 * omega.abs(),
        "{}: not steady after 60 s: omega {omega_before} -> {omega}",
        p.name
    );
    let speed = x[DynamicModel::VX].hypot(x[DynamicModel::VY]);
    (speed, speed / omega)
}

/// Radius of the no-slip model's circle at steering `delta`: speed over yaw rate from its f.
fn kinematic_radius(km: &KinematicModel, delta: f64) -> f64 {
    let v = 0.3;
    let x = KinematicState::from([0.0, 0.0, 0.0, v]);
    v / km.f(&x, &KinematicInput::from([delta, 0.0]))[KinematicModel::PHI]
}

/// At 0.3 m/s the dynamic model drives the no-slip model's circle to within 2 %, both with the
/// default low-speed blend and with the pure slip model (blend moved below 0.3 m/s): the slip
/// correction there is K v^2 / l, 1-1.6 % for these cars, plus 0.2 % of small-angle geometry.
/// The reference is the no-slip model with the chassis geometry (C2 = 1 / l); the thesis's
/// printed C2 = 17.06 1/m belongs to a 58.6 mm wheelbase, not Table 2.2's 61.3 mm.
#[test]
fn low_speed_circle_matches_the_kinematic_one() {
    for p in both() {
        let mut pure = p.clone();
        pure.low_speed.blend_lo_mps = 0.1;
        pure.low_speed.blend_hi_mps = 0.2;
        for delta in [0.1, -0.1, 0.2] {
            let r_kin = kinematic_radius(&KinematicModel::geometric(&p), delta);
            for q in [&p, &pure] {
                let duty = q.duty_for_speed(0.3).expect("0.3 m/s is reachable");
                let (speed, r) = dynamic_circle(q, delta, duty, 0.3);
                // Cornering drag / the blend move the speed a little off the straight-line 0.3.
                assert!((speed - 0.3).abs() < 0.03, "{}: speed {speed}", q.name);
                let rel = r / r_kin - 1.0;
                eprintln!(
                    "{} blend [{}, {}] delta {delta}: v {speed:.4} m/s, R {r:.4} m, kinematic {r_kin:.4} m ({:+.2} %)",
                    q.name,
                    q.low_speed.blend_lo_mps,
                    q.low_speed.blend_hi_mps,
                    100.0 * rel
                );
                assert!(
                    rel.abs() < 0.02,
                    "{} (blend {:?}) delta {delta}: R {r:.4} vs kinematic {r_kin:.4} ({:+.2} %)",
                    q.name,
                    q.low_speed,
                    100.0 * rel
                );
            }
        }
    }
}

/// At speed the circle departs from the kinematic one in the direction of the parameter set's
/// balance: understeer (l_f C_f,alpha < l_r C_r,alpha, K > 0) widens it, oversteer shrinks it.
/// ORCA is understeering, the thesis's Table 2.3 oversteering (K = +0.011 and -0.0071 rad per
/// m/s^2, computed from the parameters, not assumed). The size must also match the linear
/// prediction R = (l + K v^2) / delta within 3 %: at these lateral accelerations (1.8 and
/// 4 m/s^2, about a fifth of each car's limit) the tyres are nearly linear.
#[test]
fn circle_at_speed_departs_as_the_steer_balance_says() {
    for p in both() {
        let cf = p.tyres.front.cornering_stiffness();
        let cr = p.tyres.rear.cornering_stiffness();
        let understeer = p.chassis.lf_m * cf < p.chassis.lr_m * cr;
        assert_eq!(understeer, p.understeer_gradient() > 0.0);

        let delta = 0.1;
        let r_kin = kinematic_radius(&KinematicModel::geometric(&p), delta);
        let duty = p.duty_for_speed(1.5).expect("reachable");
        let (speed, r) = dynamic_circle(&p, delta, duty, 1.5);
        assert!(speed > 1.1, "{}: speed {speed}", p.name);
        let ratio = r / r_kin;
        let l = p.chassis.wheelbase_m();
        let r_lin = (l + p.understeer_gradient() * speed * speed) / delta;
        eprintln!(
            "{} delta {delta}: v {speed:.4} m/s, R {r:.4} m, kinematic {r_kin:.4} m (x{ratio:.3}), linear theory {r_lin:.4} m",
            p.name
        );
        if understeer {
            assert!(
                ratio > 1.10,
                "{}: understeering car, R / R_kin = {ratio}",
                p.name
            );
        } else {
            assert!(
                ratio < 0.90,
                "{}: oversteering car, R / R_kin = {ratio}",
                p.name
            );
        }
        assert!(
            (r / r_lin - 1.0).abs() < 0.03,
            "{}: R {r:.4} vs linear prediction {r_lin:.4}",
            p.name
        );
    }
}

/// From rest at D = 1 the car reaches the root of the longitudinal force balance: about
/// 4.20 m/s for ORCA (ORCA's published model gives 4.20) and about 3.0 m/s for the thesis set (docs/ERRATA.md:
/// "near 3 m/s"). The simulated speed after 30 s (over 40 time constants) must equal
/// `max_speed(1)` to 1e-6 relative: the steady state is a fixed point of RK4.
#[test]
fn top_speed_is_the_root_of_the_force_balance() {
    for (p, published, tol) in [
        (CarParams::orca(), 4.20, 0.005),
        (CarParams::thesis(), 3.0, 0.05),
    ] {
        let v_max = p.max_speed(1.0);
        assert!(
            (v_max - published).abs() < tol,
            "{}: max_speed(1) = {v_max}",
            p.name
        );
        assert!(p.longitudinal_force(v_max, 1.0).abs() < 1e-12);

        let (dm, km, am) = (
            DynamicModel::new(&p),
            KinematicModel::new(&p),
            AugmentedModel::new(&p),
        );
        let mut xd = DynamicState::zeros();
        let mut xk = KinematicState::zeros();
        let mut xa = AugmentedModel::join(&DynamicState::zeros(), &DynamicInput::from([0.0, 1.0]));
        let (ud, uk) = (
            DynamicInput::from([0.0, 1.0]),
            KinematicInput::from([0.0, 1.0]),
        );
        let ua = nalgebra::SVector::<f64, 2>::zeros();
        for _ in 0..30_000 {
            xd = rk4_step(&dm, &xd, &ud, DT);
            xk = rk4_step(&km, &xk, &uk, DT);
            xa = rk4_step(&am, &xa, &ua, DT);
        }
        eprintln!(
            "{}: max_speed(1) = {v_max:.4} m/s, simulated {:.6} m/s",
            p.name,
            xd[DynamicModel::VX]
        );
        for (what, v) in [
            ("dynamic", xd[DynamicModel::VX]),
            ("kinematic", xk[KinematicModel::V]),
            ("augmented", xa[AugmentedModel::VX]),
        ] {
            assert!(
                (v / v_max - 1.0).abs() < 1e-6,
                "{} {what}: {v} vs {v_max}",
                p.name
            );
        }
        // Going straight: no lateral motion appears.
        assert_eq!(xd[DynamicModel::VY], 0.0);
        assert_eq!(xd[DynamicModel::Y], 0.0);
    }
}

/// `max_speed` and `duty_for_speed` are inverses (to 1e-9 relative, bisection converges to
/// machine precision) over the driving range.
#[test]
fn duty_for_speed_inverts_max_speed() {
    for p in both() {
        for duty in [0.05, 0.2, 0.5, 0.8, 1.0] {
            let v = p.max_speed(duty);
            let d = p.duty_for_speed(v).expect("reachable");
            assert!(
                (d / duty - 1.0).abs() < 1e-9,
                "{}: {duty} -> {v} -> {d}",
                p.name
            );
        }
        assert_eq!(p.max_speed(0.0), 0.0);
        assert_eq!(p.max_speed(-0.1), 0.0);
    }
}

/// With D > 0 at rest the car moves forward (and turns the way it steers); with D = 0 it stays
/// exactly at rest whatever the steering; coasting with D = 0 it stops without going backwards.
#[test]
fn starts_from_rest_and_stays_at_rest() {
    for p in both() {
        let m = DynamicModel::new(&p);
        let km = KinematicModel::new(&p);

        let mut x = DynamicState::zeros();
        let mut xk = KinematicState::zeros();
        let u = DynamicInput::from([0.2, 0.5]);
        // 0.2 s: long enough to be moving (ORCA accelerates at 2.2 m/s^2 here, the thesis car
        // at 6), short enough not to have turned a quarter circle yet.
        for _ in 0..200 {
            x = rk4_step(&m, &x, &u, DT);
            xk = rk4_step(&km, &xk, &u, DT);
        }
        assert!(
            x[DynamicModel::VX] > 0.2,
            "{}: v_x after 0.2 s = {}",
            p.name,
            x[DynamicModel::VX]
        );
        assert!(
            x[DynamicModel::X] > 0.02,
            "{}: X after 0.2 s = {}",
            p.name,
            x[DynamicModel::X]
        );
        assert!(
            x[DynamicModel::PHI] > 0.0,
            "{}: steering left turns left",
            p.name
        );
        assert!(
            xk[KinematicModel::V] > 0.2,
            "{}: kinematic v {}",
            p.name,
            xk[KinematicModel::V]
        );
        assert!(xk[KinematicModel::X] > 0.02 && xk[KinematicModel::PHI] > 0.0);

        for delta in [0.0, 0.3, -0.3] {
            let u0 = DynamicInput::from([delta, 0.0]);
            let rest = DynamicState::zeros();
            assert_eq!(m.f(&rest, &u0), DynamicState::zeros());
            let mut x = rest;
            for _ in 0..5000 {
                x = rk4_step(&m, &x, &u0, DT);
            }
            assert_eq!(x, rest, "{}: drifted from rest", p.name);
            let rest_k = KinematicState::zeros();
            assert_eq!(km.f(&rest_k, &u0), KinematicState::zeros());
        }

        // Coast from 1 m/s: v_x decreases monotonically to (nearly) zero and never reverses.
        let mut x = DynamicState::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let u0 = DynamicInput::from([0.0, 0.0]);
        let mut v_prev = 1.0;
        for _ in 0..30_000 {
            x = rk4_step(&m, &x, &u0, DT);
            let v = x[DynamicModel::VX];
            assert!(
                v >= 0.0 && v <= v_prev,
                "{}: coasting v {v_prev} -> {v}",
                p.name
            );
            v_prev = v;
        }
        assert!(
            v_prev < 1e-3,
            "{}: still rolling at {v_prev} m/s after 30 s",
            p.name
        );
    }
}

/// The peak forces and the lateral limit have the values docs/ERRATA.md and ORCA's model quote:
/// thesis 0.80 N front / 0.57 N rear (D sin(C pi/2)); ORCA D = 0.192 / 0.1737 N and
/// Df / Fz = 0.90, Dr / Fz = 0.92. a_y,max is then min over axles of peak / share of weight:
/// about 0.9 g for ORCA.
#[test]
fn tyre_limits_match_the_published_figures() {
    let t = CarParams::thesis();
    assert!((t.tyres.front.peak_force() - 0.80).abs() < 0.005);
    assert!((t.tyres.rear.peak_force() - 0.57).abs() < 0.005);
    let o = CarParams::orca();
    let (fzf, fzr) = o.static_axle_loads_n();
    assert!((fzf - 0.2141).abs() < 5e-4 && (fzr - 0.1881).abs() < 5e-4);
    assert!((o.tyres.front.peak_force() / fzf - 0.897).abs() < 0.002);
    assert!((o.tyres.rear.peak_force() / fzr - 0.923).abs() < 0.002);
    let ay = o.lateral_acceleration_limit();
    assert!(
        (ay / racecars_model::GRAVITY - 0.897).abs() < 0.002,
        "ORCA a_y,max {ay}"
    );
    // Below the limit a steady circle exists; the thesis set's limit is ~2.5 g (docs/ERRATA.md).
    assert!(t.lateral_acceleration_limit() / racecars_model::GRAVITY > 2.0);
}

/// RK4's amplification factor R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 for z = lambda dt.
fn rk4_amplification(z: nalgebra::Complex<f64>) -> f64 {
    let one = nalgebra::Complex::new(1.0, 0.0);
    (one + z * (one + z * (one / 2.0 + z * (one / 6.0 + z / 24.0)))).norm()
}

/// The low-speed blend exists so that one RK4 step of the NMPC's 10 ms is stable at every
/// speed: every decaying mode of the linearised dynamic model (on the no-slip circle at each
/// speed 0-3.5 m/s and steering 0, +-0.2, +-0.4 rad) has |R(lambda dt)| < 1. Growing modes
/// (the thesis set's oversteer instability above its critical speed, 2.9 m/s) and the neutral
/// ones (X, Y, phi) are physics and are skipped. Without the blend the same check fails for the
/// thesis set at 0.2 m/s, which is why the blend is there.
#[test]
fn one_rk4_step_of_10_ms_is_stable_at_every_speed() {
    let dt = 0.01;
    let worst_decaying = |p: &CarParams, vx: f64, delta: f64| -> f64 {
        let m = DynamicModel::new(p);
        let k = f64::tan(delta) / p.chassis.wheelbase_m();
        let x = DynamicState::from([0.0, 0.0, 0.0, vx, vx * k * p.chassis.lr_m, vx * k]);
        let duty = p.duty_for_speed(vx).expect("reachable");
        let (a, _) = m.jacobians(&x, &DynamicInput::from([delta, duty]));
        a.complex_eigenvalues()
            .iter()
            .filter(|l| l.re < -1e-6)
            .map(|l| rk4_amplification(l * dt))
            .fold(0.0, f64::max)
    };
    for p in both() {
        for i in 0..=350 {
            let vx = 0.01 * i as f64;
            for delta in [0.0, 0.2, -0.2, 0.4, -0.4] {
                let r = worst_decaying(&p, vx, delta);
                assert!(r < 1.0, "{}: |R| = {r} at v_x {vx}, delta {delta}", p.name);
            }
        }
    }
    let mut no_blend = CarParams::thesis();
    no_blend.low_speed.blend_lo_mps = 0.01;
    no_blend.low_speed.blend_hi_mps = 0.02;
    assert!(worst_decaying(&no_blend, 0.2, 0.0) > 1.0);
}
