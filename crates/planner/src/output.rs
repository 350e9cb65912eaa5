//! The raceline as text in TUM's output columns (the binary writes it to a file).

use std::fmt::Write as _;

use crate::plan::{Plan, wrap_pi};

/// The column header, TUM's `traj_race_cl.csv` columns (comma-separated here).
pub const RACELINE_HEADER: &str = "# s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2";

/// The plan as CSV: two comment lines (what the file is; psi measured from the x axis,
/// counter-clockwise, unlike TUM's psi = 0 north), the header, one row per vertex. `s_m` is
/// the arc length along the raceline from its first vertex; psi is wrapped into (-pi, pi].
pub fn raceline_csv(plan: &Plan, source: &str) -> String {
    let mut out = String::with_capacity(80 * (plan.points.len() + 4));
    let _ = writeln!(
        out,
        "# racecars planner raceline: {source}; lambda {:.4}; {} points; length {:.6} m; \
         minimum-time lap {:.4} s",
        plan.lambda,
        plan.points.len(),
        plan.length,
        plan.limit_time
    );
    out.push_str(
        "# psi_rad is the heading measured from the x axis (counter-clockwise; TUM's psi is \
         from north, psi_TUM = psi - pi/2); s_m is the arc length along the raceline\n",
    );
    out.push_str(RACELINE_HEADER);
    out.push('\n');
    for p in &plan.points {
        let _ = writeln!(
            out,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            p.l,
            p.x,
            p.y,
            wrap_pi(p.psi),
            p.kappa,
            p.vx,
            p.ax
        );
    }
    out
}
