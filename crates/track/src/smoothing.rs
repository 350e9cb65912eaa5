//! Smoothing the centre line where an interpolating spline would make a
//! border fold.
//!
//! An interpolating cubic spline rings where the data's curvature jumps (a
//! straight meeting an arc). Through the ORCA 1:43 track, whose hairpins have
//! a centre-line radius equal to their half-width (0.185 m), it overshoots to
//! a radius near 0.12 m and the inner border folds (|kappa| w up to 1.5),
//! although the data points themselves do not fold (|kappa| w of the
//! three-point circles: 1.002 at most). So, where the interpolating spline
//! folds, the centre line is smoothed *locally*, as much as the data needs:
//!
//! - The fit is a periodic cubic smoothing spline (Reinsch) with a smoothing
//!   length l_i per data point: it minimises
//!   sum_i |P_i - g_i|^2 h / l_i^4 + integral |g''(t)|^2 dt over the chord
//!   parameter t (h: mean point spacing); l_i = 0 pins the point (g_i = P_i),
//!   and a uniform l is the classic smoothing spline with lambda = l^4 / h.
//! - All l_i start at 0 (interpolation). Each round, every point next to
//!   which |kappa| w on the inside of a turn exceeds
//!   [`TrackOptions::smoothing_target`] raises the smoothing length of its
//!   neighbourhood (+-max(2, 2 l / h) points) one step of a factor sqrt(2),
//!   starting at h / 4, and the spline is refitted; the rounds stop when no
//!   point exceeds the target, or when the next round would move a point by
//!   more than [`TrackOptions::max_shift_fraction`] of the narrowest track
//!   width (then the least folding admissible fit is kept and the fold check
//!   decides).
//!   Points away from the trouble keep l_i = 0 and do not move; tracks that
//!   do not fold keep all their points exactly.
//! - The widths are adjusted so that the borders stay where the data has
//!   them: with the data border points P_i + w_r n_i and P_i - w_l n_i and the
//!   moved point g_i with normal n'_i, w_r' = w_r + (P_i - g_i) . n'_i and
//!   w_l' = w_l - (P_i - g_i) . n'_i (exact along the new normal to first order
//!   in the displacement, and identical to the data where nothing moves).
//!
//! How far the centre moved is in [`SmoothingReport`] and in a
//! [`crate::TrackWarning::CentreLineSmoothed`] warning.

use crate::Vec2;
use crate::checks::{FoldScan, scan_folds};
use crate::data::TrackData;
use crate::geometry::{Curve, Reparam, right_normal};
use crate::options::{SmoothingMode, TrackOptions};
use crate::spline::{self, NotPositiveDefinite};

/// What the smoothing did to the centre line.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SmoothingReport {
    /// Largest smoothing length l_i used, metres (0: the spline interpolates
    /// every data point).
    pub smoothing_length: f64,
    /// Number of data points with l_i > 0.
    pub smoothed_points: usize,
    /// Largest distance between a data point and its moved centre point,
    /// metres.
    pub max_displacement: f64,
    /// Mean of the same distances over all data points, metres.
    pub mean_displacement: f64,
    /// Worst |kappa| w on the inside of a turn of the interpolating spline.
    pub ratio_interpolating: f64,
    /// Worst |kappa| w of the centre line kept.
    pub ratio_final: f64,
    /// Smoothing rounds run.
    pub rounds: usize,
}

/// A fitted centre line for one set of smoothing lengths.
pub(crate) struct Candidate {
    pub curve: Curve,
    pub reparam: Reparam,
    pub scan: FoldScan,
    pub report: SmoothingReport,
}

/// Fits the centre line with smoothing lengths `ells` (all 0: interpolation).
fn candidate(
    data: &TrackData,
    ells: &[f64],
    options: &TrackOptions,
) -> Result<Candidate, NotPositiveDefinite> {
    let n = data.points.len();
    let moved = n >= 5 && ells.iter().any(|&l| l > 0.0);
    let points = if moved {
        let h: Vec<f64> = (0..n)
            .map(|i| (data.points[(i + 1) % n] - data.points[i]).norm())
            .collect();
        let mean_h = h.iter().sum::<f64>() / n as f64;
        let mu: Vec<f64> = ells.iter().map(|l| l.powi(4) / mean_h).collect();
        let xs: Vec<f64> = data.points.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = data.points.iter().map(|p| p.y).collect();
        let g = spline::smooth(&h, &[&xs, &ys], &mu)?;
        (0..n).map(|i| Vec2::new(g[0][i], g[1][i])).collect()
    } else {
        data.points.clone()
    };
    let (mut curve, reparam) = Curve::fit_arc_length(&points, &data.width_right, &data.width_left)?;
    let mut report = SmoothingReport::default();
    if moved {
        report.smoothing_length = ells.iter().copied().fold(0.0, f64::max);
        report.smoothed_points = ells.iter().filter(|&&l| l > 0.0).count();
        let mut wr = Vec::with_capacity(n);
        let mut wl = Vec::with_capacity(n);
        let mut sum = 0.0;
        for i in 0..n {
            let e = curve.eval_in(i, 0.0);
            let n0 = right_normal(e.tangent());
            let d = data.points[i] - points[i];
            let along = d.dot(&n0);
            // Keep a sliver of width if the centre moved past a border: the
            // fold check then reports the place.
            wr.push((data.width_right[i] + along).max(1e-3 * data.width_right[i]));
            wl.push((data.width_left[i] - along).max(1e-3 * data.width_left[i]));
            let dist = d.norm();
            sum += dist;
            report.max_displacement = report.max_displacement.max(dist);
        }
        report.mean_displacement = sum / n as f64;
        curve.set_widths(&wr, &wl)?;
    }
    let scan = scan_folds(&curve, options.touch_ratio);
    report.ratio_final = scan.worst.ratio;
    Ok(Candidate {
        curve,
        reparam,
        scan,
        report,
    })
}

/// Chooses the smoothing lengths (see the module documentation) and returns
/// the fitted centre line.
pub(crate) fn fit(
    data: &TrackData,
    options: &TrackOptions,
) -> Result<Candidate, NotPositiveDefinite> {
    let n = data.points.len();
    let interpolating = candidate(data, &vec![0.0; n], options)?;
    let ratio0 = interpolating.scan.worst.ratio;
    let finish = |mut c: Candidate, rounds: usize| {
        c.report.ratio_interpolating = ratio0;
        c.report.rounds = rounds;
        c
    };
    match options.smoothing {
        SmoothingMode::Off => return Ok(finish(interpolating, 0)),
        SmoothingMode::Fixed(ell) => {
            return Ok(finish(candidate(data, &vec![ell; n], options)?, 0));
        }
        SmoothingMode::Auto => {}
    }
    if ratio0 <= options.smoothing_target || n < 5 {
        return Ok(finish(interpolating, 0));
    }
    let mut spacing: Vec<f64> = (0..n)
        .map(|i| (data.points[(i + 1) % n] - data.points[i]).norm())
        .collect();
    let mean_h = spacing.iter().sum::<f64>() / n as f64;
    spacing.sort_by(f64::total_cmp);
    let base = 0.25 * spacing[n / 2];
    let narrowest = (0..n)
        .map(|i| data.width_right[i] + data.width_left[i])
        .fold(f64::INFINITY, f64::min);
    let cap = options.max_shift_fraction * narrowest;
    let ell_of = |level: i32| {
        if level < 0 {
            0.0
        } else {
            base * 2f64.powf(0.5 * level as f64)
        }
    };
    let mut levels = vec![-1_i32; n];
    let mut current = interpolating;
    let mut best: Option<Candidate> = None;
    let mut rounds = 0;
    // 40 rounds reach l = base * 2^20: far beyond any sensible smoothing.
    while rounds < 40 {
        let troubled: Vec<usize> = (0..n)
            .filter(|&i| current.scan.knot_ratio[i] > options.smoothing_target)
            .collect();
        if troubled.is_empty() {
            return Ok(finish(current, rounds));
        }
        let mut next = levels.clone();
        for &i in &troubled {
            let level = levels[i] + 1;
            let reach = ((2.0 * ell_of(level) / mean_h).ceil() as usize).max(2);
            for k in 0..=2 * reach {
                let j = (i + n + k - reach) % n;
                next[j] = next[j].max(level);
            }
        }
        let ells: Vec<f64> = next.iter().map(|&l| ell_of(l)).collect();
        let c = candidate(data, &ells, options)?;
        rounds += 1;
        if c.report.max_displacement > cap {
            break;
        }
        levels = next;
        // The worst ratio need not fall monotonically with the smoothing
        // length (an S-bend of two touching arcs does not): keep the best fit.
        let previous = std::mem::replace(&mut current, c);
        if best
            .as_ref()
            .is_none_or(|b| previous.scan.worst.ratio < b.scan.worst.ratio)
        {
            best = Some(previous);
        }
    }
    let best = match best {
        Some(b) if b.scan.worst.ratio <= current.scan.worst.ratio => b,
        _ => current,
    };
    Ok(finish(best, rounds))
}
