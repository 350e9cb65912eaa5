//! Times the Riccati interior-point solver on random NMPC-shaped QPs:
//! `cargo run --release -p racecars-nmpc --example qp_timing`.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{SMatrix, SVector};
use racecars_nmpc::qp::{LqProblem, QpSettings, RiccatiIpm};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn problem(rng: &mut StdRng, n: usize) -> LqProblem<8, 2> {
    let mut qp = LqProblem::<8, 2>::new(n);
    for st in &mut qp.stages {
        st.a = SMatrix::identity() + SMatrix::from_fn(|_, _| rng.random_range(-0.05..0.05));
        st.b = SMatrix::from_fn(|_, _| rng.random_range(-0.01..0.01));
        for j in 0..2 {
            for c in 0..8 {
                st.a[(6 + j, c)] = if c == 6 + j { 1.0 } else { 0.0 };
            }
            st.b[(6 + j, 0)] = if j == 0 { 0.01 } else { 0.0 };
            st.b[(6 + j, 1)] = if j == 1 { 0.01 } else { 0.0 };
        }
        st.q = SVector::from([9.0, 9.0, 1e-5, 4.0, 1e-6, 1e-5, 0.15, 1e-3]);
        st.r = SVector::from([1e-5, 1e-4]);
        st.q_lin = SVector::from_fn(|_, _| rng.random_range(-0.5..0.5));
        st.u_lo = SVector::repeat(-15.0);
        st.u_hi = SVector::repeat(15.0);
        st.x_lo[6] = -0.4 - rng.random_range(0.0..0.1);
        st.x_hi[6] = 0.4 - rng.random_range(0.0..0.1);
        st.x_lo[7] = -rng.random_range(0.0..0.2);
        st.x_hi[7] = 1.0 - rng.random_range(0.0..0.5);
    }
    qp.terminal.q = SVector::from([9.0, 9.0, 1e-5, 4.0, 1e-6, 1e-5, 0.15, 1e-3]);
    qp.terminal.x_lo[6] = -0.4;
    qp.terminal.x_hi[6] = 0.4;
    qp.terminal.x_lo[7] = 0.0;
    qp.terminal.x_hi[7] = 1.0;
    qp.x0 = SVector::from_fn(|_, _| rng.random_range(-0.01..0.01));
    qp
}

fn main() {
    let mut rng = StdRng::seed_from_u64(1);
    for &n in &[20usize, 40, 50] {
        let problems: Vec<_> = (0..50).map(|_| problem(&mut rng, n)).collect();
        for (name, settings) in [
            ("default", QpSettings::default()),
            (
                "loose",
                QpSettings {
                    tol_stationarity: 1e-6,
                    tol_equality: 1e-6,
                    tol_complementarity: 1e-6,
                    ..QpSettings::default()
                },
            ),
        ] {
            let mut ipm = RiccatiIpm::<8, 2>::new(n, settings);
            let reps = 20;
            let mut iters = 0u64;
            let t0 = Instant::now();
            for _ in 0..reps {
                for qp in &problems {
                    let out = ipm.solve(black_box(qp));
                    iters += out.iterations as u64;
                }
            }
            let solves = (reps * problems.len()) as f64;
            let us = t0.elapsed().as_secs_f64() * 1e6 / solves;
            let it = iters as f64 / solves;
            println!(
                "N {n:2} {name:8}: {us:7.1} us per solve, {it:4.1} iterations, {:5.2} us per iteration",
                us / it
            );
        }
    }
}
