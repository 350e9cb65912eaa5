//! Times the calls the NMPC makes: `cargo run --release -p racecars-model --example model_timing`.
//!
//! Prints the mean time per call of `f`, `f_and_jacobians` and one RK4 step with sensitivities
//! of the augmented (NMPC) model, over seeded states, and the cost of the 40 sensitivity steps
//! of one N = 40 NMPC preparation phase.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::SVector;
use racecars_model::{AugmentedModel, CarParams, OdeModel, rk4_step_with_sensitivities};

fn main() {
    let m = AugmentedModel::new(&CarParams::orca());
    // A spread of states: speeds 0.2-3 m/s, some slip, steering and duty over their ranges.
    let states: Vec<SVector<f64, 8>> = (0..64)
        .map(|i| {
            let s = i as f64 / 64.0;
            SVector::from([
                s,
                -s,
                3.0 * s,
                0.2 + 2.8 * s,
                0.1 * (s - 0.5),
                4.0 * (s - 0.5),
                0.7 * (s - 0.5),
                s,
            ])
        })
        .collect();
    let u = SVector::from([1.0, -2.0]);
    let reps = 20_000;

    let time = |name: &str, f: &dyn Fn(&SVector<f64, 8>)| {
        let t0 = Instant::now();
        for _ in 0..reps {
            for x in &states {
                f(black_box(x));
            }
        }
        let ns = t0.elapsed().as_secs_f64() * 1e9 / (reps * states.len()) as f64;
        println!("{name:<40} {ns:8.1} ns");
        ns
    };
    time("f (augmented)", &|x| {
        black_box(m.f(x, &u));
    });
    time("f_and_jacobians (augmented)", &|x| {
        black_box(m.f_and_jacobians(x, &u));
    });
    let step = time("rk4_step_with_sensitivities (dt 10 ms)", &|x| {
        black_box(rk4_step_with_sensitivities(&m, x, &u, 0.01));
    });
    println!("N = 40 sensitivity steps: {:.1} us", 40.0 * step / 1e3);
}
