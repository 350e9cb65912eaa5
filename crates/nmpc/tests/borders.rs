//! The track's borders in the NMPC: the plan keeps the body inside a border that its
//! reference crosses, the room the body needs grows with its heading across the border, the
//! outer border of a bend takes the sag, and a state already outside still gets a plan.

use racecars_closed_loop::{car, preset};
use racecars_nmpc::{Measurement, Reference, SlipNmpc, StageBorder, StageReference};

/// A straight reference along +x at `y_ref`, 0.5 m/s, from x = 0.
fn straight(n: usize, ts: f64, y_ref: f64) -> Reference {
    let mut r = Reference::new(n);
    for (k, st) in r.stages_mut().iter_mut().enumerate() {
        *st = StageReference {
            x: 0.5 * ts * k as f64,
            y: y_ref,
            phi: 0.0,
            v: 0.5,
            kappa: 0.0,
            full: None,
        };
    }
    r
}

/// The straight track y = 0 seen from stage `k` of `r`: the normal +y, `left` and `right`.
fn border_at(x: f64, left: f64, right: f64, normal_angle: f64, kappa: f64) -> StageBorder {
    StageBorder {
        x,
        y: 0.0,
        nx: -normal_angle.sin(),
        ny: normal_angle.cos(),
        left,
        right,
        kappa,
        margin: 0.0,
    }
}

/// Drives the NMPC's own prediction (a perfect model) for `steps` samples from the straight
/// at y = 0 with `border` at every stage; returns the largest y over the plans and the
/// applied states.
fn drive(border: Option<(f64, f64)>, y_ref: f64, steps: usize) -> (f64, f64) {
    let car = car("orca.toml");
    let mut nmpc = SlipNmpc::new(&car, &preset("race")).expect("nmpc");
    let (n, ts) = (nmpc.horizon(), nmpc.sample_time());
    let mut m = Measurement {
        vx: 0.5,
        ..Default::default()
    };
    let (mut plan_max, mut state_max) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for step in 0..steps {
        let mut r = straight(n, ts, y_ref);
        for k in 0..=n {
            r.stages_mut()[k].x += m.x;
            let x = r.stages()[k].x;
            if let Some((left, right)) = border {
                r.borders_mut()[k] = border_at(x, left, right, 0.0, 0.0);
            }
        }
        nmpc.prepare(&r).expect("reference");
        let rep = nmpc.feedback(&m);
        assert_eq!(rep.status, racecars_nmpc::StepStatus::Solved, "step {step}");
        for k in 1..=n {
            plan_max = plan_max.max(nmpc.predicted_state(k)[1]);
        }
        let x1 = nmpc.predicted_state(1);
        m = Measurement {
            x: x1[0],
            y: x1[1],
            yaw: x1[2],
            vx: x1[3],
            vy: x1[4],
            yaw_rate: x1[5],
        };
        state_max = state_max.max(m.y);
    }
    (plan_max, state_max)
}

#[test]
fn the_plan_stays_inside_a_border_its_reference_crosses() {
    // The reference 8 cm left of the centre line, the left border at 6 cm: the ORCA body
    // (3 cm wide) may reach y = 4.5 cm.
    let (free_plan, free_state) = drive(None, 0.08, 150);
    assert!(
        free_state > 0.075,
        "without the border the car reaches its reference: {free_state}"
    );
    let (plan, state) = drive(Some((0.06, 0.2)), 0.08, 150);
    // 0.2 mm: the border rows are linear in the position, so a plan meets them to the QP's
    // tolerance; the heading's share of the room is taken at the linearisation point, and the
    // heading is about 0 once the car runs along the border.
    assert!(
        plan <= 0.045 + 2e-4,
        "plans reach {plan} m (free: {free_plan} m)"
    );
    assert!(state <= 0.045 + 2e-4, "the car reaches {state} m");
    // It does use the room it has.
    assert!(state > 0.040, "the car stays at {state} m");
}

#[test]
fn the_room_grows_with_the_heading_across_the_border_and_the_outer_sag() {
    let car = car("thesis.toml");
    let (hl, hw) = (0.5 * car.body.length_m, 0.5 * car.body.width_m);
    let mut nmpc = SlipNmpc::new(&car, &preset("race")).expect("nmpc");
    let (n, ts) = (nmpc.horizon(), nmpc.sample_time());
    let m = Measurement {
        vx: 0.5,
        ..Default::default()
    };
    for (angle, kappa) in [(0.0, 0.0), (0.5, 0.0), (1.2, 0.0), (0.0, 2.0), (0.0, -2.0)] {
        let mut r = straight(n, ts, 0.0);
        for k in 0..=n {
            let x = r.stages()[k].x;
            r.borders_mut()[k] = border_at(x, 0.1, 0.12, angle, kappa);
        }
        nmpc.reset();
        nmpc.prepare(&r).expect("reference");
        // The first plan is the reference itself: heading 0, so theta = -angle.
        let k = 5;
        let x = *nmpc.predicted_state(k);
        let b = r.borders()[k];
        let v = b.nx * (x[0] - b.x) + b.ny * (x[1] - b.y);
        let st = &nmpc.qp().stages[k];
        let (lo, hi) = (st.g_lo[0] + v, st.g_hi[0] + v);
        let e_n = hl * angle.sin().abs() + hw * angle.cos().abs();
        let e_t = hl * angle.cos().abs() + hw * angle.sin().abs();
        let sag = |w: f64| 0.5 * e_t * e_t * kappa.abs() / (1.0 + kappa.abs() * w);
        let (want_lo, want_hi) = match kappa {
            k if k > 0.0 => (-(0.12 - e_n - sag(0.12)), 0.1 - e_n),
            k if k < 0.0 => (-(0.12 - e_n), 0.1 - e_n - sag(0.1)),
            _ => (-(0.12 - e_n), 0.1 - e_n),
        };
        assert!(
            (lo - want_lo).abs() < 1e-12 && (hi - want_hi).abs() < 1e-12,
            "angle {angle}, kappa {kappa}: [{lo}, {hi}], want [{want_lo}, {want_hi}]"
        );
        assert!(st.soft_l1[0] > 0.0, "the border row is soft");
        let _ = nmpc.feedback(&m);
    }
}

#[test]
fn a_car_outside_the_border_gets_a_plan_back_inside() {
    let car = car("orca.toml");
    let mut nmpc = SlipNmpc::new(&car, &preset("race")).expect("nmpc");
    let (n, ts) = (nmpc.horizon(), nmpc.sample_time());
    let mut r = straight(n, ts, 0.0);
    for k in 0..=n {
        let x = r.stages()[k].x;
        r.borders_mut()[k] = border_at(x, 0.06, 0.06, 0.0, 0.0);
    }
    // 2 cm beyond the left border (the body's centre at 8 cm).
    let m = Measurement {
        y: 0.08,
        vx: 0.5,
        ..Default::default()
    };
    nmpc.prepare(&r).expect("reference");
    let rep = nmpc.feedback(&m);
    assert_eq!(rep.status, racecars_nmpc::StepStatus::Solved);
    assert!(
        rep.border_slack_m > 0.01,
        "the plan admits it starts outside"
    );
    let y_end = nmpc.predicted_state(n)[1];
    assert!(y_end <= 0.045 + 1e-3, "the plan ends at {y_end} m");
}

#[test]
fn borders_off_in_the_preset_leave_the_rows_out() {
    let car = car("orca.toml");
    let mut p = preset("race");
    p.track.enabled = false;
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    let (n, ts) = (nmpc.horizon(), nmpc.sample_time());
    let mut r = straight(n, ts, 0.0);
    for k in 0..=n {
        let x = r.stages()[k].x;
        r.borders_mut()[k] = border_at(x, 0.06, 0.06, 0.0, 0.0);
    }
    nmpc.prepare(&r).expect("reference");
    assert!(
        nmpc.qp()
            .stages
            .iter()
            .all(|s| s.g_lo[0] == f64::NEG_INFINITY)
    );
    // A bad border is a refused reference, as a NaN in the stages is.
    let mut bad = r.clone();
    bad.borders_mut()[3].nx = f64::NAN;
    assert!(nmpc.prepare(&bad).is_err());
}

#[test]
fn the_uncertainty_margin_backs_the_rows_off_by_z_sigma() {
    let car = car("orca.toml");
    let mut p = preset("race");
    p.track.violation_probability = Some(0.05);
    let z = racecars_nmpc::config::normal_upper_quantile(0.05);
    let mut plain = SlipNmpc::new(&car, &preset("race")).expect("nmpc");
    let mut nmpc = SlipNmpc::new(&car, &p).expect("nmpc");
    let (n, ts) = (nmpc.horizon(), nmpc.sample_time());
    let mut r = straight(n, ts, 0.0);
    for k in 0..=n {
        let x = r.stages()[k].x;
        r.borders_mut()[k] = border_at(x, 0.1, 0.1, 0.0, 0.0);
    }
    let std = [0.004, 0.003, 0.01, 0.02, 0.02, 0.3];
    nmpc.set_state_std(Some(std));
    plain.set_state_std(Some(std));
    nmpc.prepare(&r).expect("reference");
    plain.prepare(&r).expect("reference");
    // Stage 1: the covariance is the state's, moved one sample on (the first plan has no
    // gains yet: open loop) plus a sample of process noise; the normal is +y.
    let cov = nmpc.position_covariance(1);
    let sigma_y = cov[2].sqrt();
    assert!(sigma_y > std[1], "the y variance grows: {cov:?}");
    assert!((nmpc.uncertainty_margin(1) - z * sigma_y).abs() < 1e-12);
    let mut last = 0.0;
    for k in 1..=n {
        let m = nmpc.uncertainty_margin(k);
        assert!(m >= last - 1e-12, "the margin grows along the horizon: {k}");
        last = m;
        if k < n {
            let (a, b) = (&nmpc.qp().stages[k], &plain.qp().stages[k]);
            assert!(
                (b.g_hi[0] - a.g_hi[0] - m).abs() < 1e-12,
                "stage {k}: upper side"
            );
            assert!(
                (a.g_lo[0] - b.g_lo[0] - m).abs() < 1e-12,
                "stage {k}: lower side"
            );
        }
    }
    // Without a probability there is no margin, whatever the state's uncertainty.
    assert!((0..=n).all(|k| plain.uncertainty_margin(k) == 0.0));
    // Without a standard deviation (and none in the preset) neither.
    nmpc.set_state_std(None);
    nmpc.prepare(&r).expect("reference");
    assert!((0..=n).all(|k| nmpc.uncertainty_margin(k) == 0.0));
}
