mod common;
use common::{ego, obstacle, plan, track};
use racecars_avoid::{AvoidConfig, Avoider, HorizonSpec};
#[test]
fn debug_chicane() {
    let t = track("default.csv");
    let g = plan(&t, |_| 0.5, 0.5);
    let mut a = Avoider::new(&AvoidConfig::default(), 0.06, 0.03, 0.025, 100);
    for k in 0..6 {
        let cs = 4.40 + 0.03 * k as f64;
        let car = ego(&t, cs, 0.02, 0.5);
        let obs = [obstacle(&t, 1, 4.65 - 0.015 * k as f64, -0.06, -0.25)];
        let out = a
            .step(
                &t,
                &car,
                &g,
                &obs,
                &HorizonSpec {
                    samples: 100,
                    spacing_m: 0.02,
                },
            )
            .clone();
        eprintln!(
            "car s {cs:.3}: active {} threats {} lines {} blocked {:?}",
            out.active, out.threats, out.path_lines, out.blocked
        );
        for (i, l) in a.lines().iter().enumerate().take(12) {
            eprintln!(
                "  line {i} s {:.3} t {:.3} free {:014b} path {}",
                l.s, l.t, l.free, l.path_node
            );
        }
        for nw in out.narrowings.iter().take(12) {
            eprintln!("  nw {:?}", nw);
        }
    }
}
