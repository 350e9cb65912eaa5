//! Preparation and feedback do not allocate after construction, for both models and a
//! failing step too: a counting allocator shows it. This file holds one test so that no other
//! test thread allocates while it counts.

use racecars_closed_loop::{car, centre, preset, track};
use racecars_nmpc::reference::fill_along_path;
use racecars_nmpc::{KinematicNmpc, Measurement, Nmpc, Reference, SlipNmpc, TrackingModel};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

/// Drives a controller open loop along the straight (the measurement moves along the
/// reference), with a failing QP and a NaN state in between; returns the allocations made
/// on the control path.
fn count<M: TrackingModel<NX>, const NX: usize>(nmpc: &mut Nmpc<M, NX>) -> usize {
    let trk = track("default.csv");
    let mut reference = Reference::new(nmpc.horizon());
    let ts = nmpc.sample_time();
    let good = *nmpc.solver_mut().settings();
    let mut bad = good;
    bad.max_iterations = 0;
    let mut s = 0.1;
    let mut m = Measurement {
        x: 0.1,
        vx: 0.5,
        ..Default::default()
    };
    let mut solved = 0;
    for i in 0..200 {
        if i == 20 {
            racecars_testkit::start();
        }
        nmpc.solver_mut()
            .set_settings(if (100..104).contains(&i) { bad } else { good });
        fill_along_path(&mut reference, s, ts, |s| centre(&trk, s), |_| 0.5);
        nmpc.prepare(&reference).expect("reference");
        let mut meas = m;
        if i == 150 {
            meas.y = f64::NAN;
        }
        let r = nmpc.feedback(&meas);
        solved += (r.status == racecars_nmpc::StepStatus::Solved) as usize;
        s += 0.5 * ts;
        m.x = s;
    }
    let allocations = racecars_testkit::stop();
    assert_eq!(solved, 195, "the injected failures, and only they, fail");
    allocations
}

#[test]
fn control_steps_do_not_allocate() {
    let p = preset("constant_low");
    let thesis = car("thesis.toml");
    let mut slip = SlipNmpc::new(&thesis, &p).expect("slip");
    let n_slip = count(&mut slip);
    let mut kin = KinematicNmpc::new(&thesis, &p).expect("kinematic");
    let n_kin = count(&mut kin);
    assert_eq!(
        n_slip, 0,
        "{n_slip} allocations on the slip controller's path"
    );
    assert_eq!(n_kin, 0, "{n_kin} allocations on the baseline's path");
}
