//! Three laps at the thesis's "constant, low" case (section 4.4.1: 0.5 m/s, N = 40) on the
//! default track with the thesis car, and on the ORCA track with the ORCA car.

use racecars_closed_loop::{RunStats, car, preset, run, track, world_at};
use racecars_nmpc::SlipNmpc;

fn three_laps(car_file: &str, track_file: &str) {
    let trk = track(track_file);
    let car = car(car_file);
    let p = preset("constant_low");
    assert_eq!(p.horizon, 40);
    // Start at rest on the start line, as Table 4.13.
    let mut world = world_at(&car, trk.clone(), 0.0, 0.0, 0.0, 0.0);
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    // Three laps at 0.5 m/s plus the start from rest.
    let steps = ((3.0 * trk.length() / 0.5 + 1.0) / p.sample_time_s) as usize;
    let st = run(&mut nmpc, &mut world, &trk, 0.5, steps, |_, _, _| {});
    let mean = st.mean_err();
    eprintln!(
        "{car_file} on {track_file}: {} laps {:?}, E_rr mean {:.2} mm max {:.2} mm, max lateral {:.2} mm, off-track steps {}, QP not solved {}",
        st.lap_times.len(),
        st.lap_times,
        1e3 * mean,
        1e3 * RunStats::max_abs(&st.err),
        1e3 * st.max_lateral_offset,
        st.off_track_steps,
        st.not_solved
    );
    assert!(
        st.lap_times.len() >= 3,
        "completed laps: {:?}",
        st.lap_times
    );
    // 2 cm: the brief's bound (the thesis's simulation: 1.27 cm, Table 4.15).
    assert!(mean <= 0.02, "mean E_rr {mean} m");
    assert_eq!(st.off_track_steps, 0, "steps with a corner off the track");
    assert_eq!(st.stopped, 0);
}

#[test]
fn three_laps_default_track_thesis_car() {
    three_laps("thesis.toml", "default.csv");
}

#[test]
fn three_laps_orca_track_orca_car() {
    three_laps("orca.toml", "orca.csv");
}
