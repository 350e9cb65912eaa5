//! `cargo run --release -p racecars-mintime --example solve -- TRACK CAR [spacing]`
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let track = racecars_track::from_file(&a[1]).unwrap().track;
    let car = racecars_model::CarParams::from_file(&a[2]).unwrap();
    let mut cfg = racecars_mintime::MinTimeConfig::default();
    if let Some(s) = a.get(3) {
        cfg.spacing_m = s.parse().unwrap();
    }
    if let Some(s) = a.get(4) {
        cfg.margin_m = s.parse().unwrap();
    }
    if let Some(s) = a.get(5) {
        cfg.hessian_floor = s.parse().unwrap();
    }
    if let Some(s) = a.get(6) {
        cfg.rate_weight = s.parse().unwrap();
    }
    let p = racecars_mintime::MinTimeProblem::new(&track, &car, &cfg).unwrap();
    let init = p.initial_guess().unwrap();
    println!(
        "N {} h {:.4} slip bounds {:?}",
        p.intervals(),
        p.spacing(),
        p.slip_bounds()
    );
    match p.solve(init) {
        Ok(s) => {
            println!(
                "stop {:?} lap {:.4} it {} conv {} solve {:.2}s viol {:.2e} step {:.2e} sideslip {:.3}",
                s.stop,
                s.lap_time,
                s.iterations,
                s.converged,
                s.solve_s,
                s.max_violation,
                s.last_step,
                s.max_sideslip
            );
            if std::env::var_os("LOG").is_some() {
                for (i, l) in s.log.iter().enumerate() {
                    println!("{i} {:?}", l);
                }
            }
            println!("{:?}", racecars_mintime::resimulate(&track, &car, &s));
        }
        Err(e) => println!("error {e}"),
    }
}
