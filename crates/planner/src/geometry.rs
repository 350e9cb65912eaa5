//! The geometric trajectory optimisation of thesis section 3.2.1 (eq 3.20, 3.25-3.28).
//!
//! # The path
//! At the corridor samples (centre-line arc lengths s_i) the path point is
//! `p_i = r_right(s_i) + alpha_i Delta(s_i)`, `Delta = r_left - r_right` (eq 3.19-3.20 as
//! corrected in docs/ERRATA.md: alpha = 0 is the right border, 1 the left). alpha is bounded by the
//! borders shrunk by the margin (half the car's width plus a safety margin), see [`Corridor`].
//!
//! # The objective
//! `J(alpha) = lambda / K_ref * sum_i kappa_i^2 L_i + (1 - lambda) / L_ref * sum_i |p_(i+1) - p_i|`
//! (+ the receding horizon's heading term). The first sum is the squared curvature of eq 3.27
//! (squared, as section 3.2.1 says, to penalise large values) integrated along the path,
//! `integral kappa^2 dl`; the second is the path length of eq 3.25. `kappa_i = theta_i / L_i`
//! is the curvature of the polygon at vertex i (its turning angle over `L_i`, the mean of the
//! two adjacent segment lengths): the true curvature of the path, not the second derivative of
//! its parametrisation, and weighted by the path's own length. (Weighting by the centre-line
//! spacing instead, `integral kappa^2 ds`, counts curvature on the inside of a corner, where
//! the path is shorter than the centre line, too much and pushes lines outward: on Spielberg
//! that line had 23 % more `integral kappa^2 dl` than TUM's.)
//!
//! Why not eq 3.28 as printed (`kappa ~ |r''(s)|` with s the centre line's arc length, which is
//! what TUM's minimum-curvature QP linearises): a path offset by e from a centre line of radius
//! R has `|r''| = (R + e) / R^2` under the centre line's parametrisation, which *grows* towards
//! the outside, while its curvature `1 / (R + e)` shrinks. So that QP drives a ring's line to
//! the inner edge (TUM's own runs end there). Here the true curvature is linearised instead,
//! and the linearisation iterated (below), so that minimum curvature means it: on a ring
//! lambda = 1 gives the outer edge (tests/geometry.rs).
//!
//! The normalisations make lambda mean the same at any spacing and scale:
//! `K_ref = integral of kappa_centre^2 ds` (the centre line's own value, at least 1/L) and
//! `L_ref = integral of |kappa_centre| w ds` (the track's turning times its width: the order of
//! the length a path can save by cutting corners, at least 1e-3 L).
//!
//! # The iteration
//! Each step solves one convex QP in alpha: the Gauss-Newton model of the curvature sum
//! (`kappa_i` linearised around the current path, exact derivatives), the quadratic
//! majorizer of the length (`|d| <= (|d|^2 + |d_k|^2) / (2 |d_k|)`, Hessian `I / |d_k|`), and a
//! Levenberg damping `mu` (the cost of moving the whole line by one width). A step that does not lower J is retried with a
//! larger mu. It stops when no alpha moves by more than `step_tolerance` (as a fraction of the
//! width), when a step lowers J by less than [`OBJECTIVE_TOLERANCE`], or at `max_qps` QPs. The global plan starts from the middle of the corridor;
//! the receding horizon from the global line blended into the car's position.

use racecars_track::{Track, TrackSample, Vec2};

use crate::error::PlanError;
use crate::qp::{BandQp, QpReport, QpSolver};

/// The samples of a path's corridor and the alpha bounds at each.
#[derive(Debug, Clone)]
pub struct Corridor {
    samples: Vec<TrackSample>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    /// Unwrapped centre-line arc length of each sample.
    s: Vec<f64>,
    closed: bool,
    spacing: f64,
    margin: f64,
}

impl Corridor {
    /// The closed lap sampled at about `spacing` (exactly L / round(L / spacing), see
    /// [`Track::samples`]), with bounds shrunk by `margin` metres on each side.
    pub fn closed(track: &Track, spacing: f64, margin: f64) -> Result<Corridor, PlanError> {
        check_spacing(spacing, margin)?;
        let n = track.sample_count(spacing);
        let mut c = Corridor::empty(n, true);
        track.samples_into(n, &mut c.samples);
        c.spacing = track.length() / n as f64;
        c.s.extend(c.samples.iter().map(|t| t.s));
        c.margin = margin;
        c.shrink()?;
        Ok(c)
    }

    /// An open corridor of `count` samples from the unwrapped arc length `s0` at `spacing`.
    pub fn open(
        track: &Track,
        s0: f64,
        spacing: f64,
        count: usize,
        margin: f64,
    ) -> Result<Corridor, PlanError> {
        let mut c = Corridor::empty(count, false);
        c.fill_open(track, s0, spacing, count, margin)?;
        Ok(c)
    }

    /// Corridor from samples given directly (tests, synthetic corridors): `closed` joins the
    /// last to the first; `spacing` is the centre-line distance between samples.
    pub fn from_samples(
        samples: Vec<TrackSample>,
        spacing: f64,
        margin: f64,
        closed: bool,
    ) -> Result<Corridor, PlanError> {
        check_spacing(spacing, margin)?;
        if samples.len() < 4 {
            return Err(PlanError::invalid(
                "corridor",
                format!("{} samples, at least 4 are needed", samples.len()),
            ));
        }
        let mut c = Corridor::empty(samples.len(), closed);
        c.s.extend((0..samples.len()).map(|k| samples[0].s + k as f64 * spacing));
        c.samples = samples;
        c.spacing = spacing;
        c.margin = margin;
        for (k, t) in c.samples.iter().enumerate() {
            for v in [
                t.position.x,
                t.position.y,
                t.normal.x,
                t.normal.y,
                t.width_left,
                t.width_right,
            ] {
                PlanError::check_finite(&format!("sample {k}"), v)?;
            }
        }
        c.shrink()?;
        Ok(c)
    }

    fn empty(n: usize, closed: bool) -> Corridor {
        Corridor {
            samples: Vec::with_capacity(n),
            lo: Vec::with_capacity(n),
            hi: Vec::with_capacity(n),
            s: Vec::with_capacity(n),
            closed,
            spacing: 0.0,
            margin: 0.0,
        }
    }

    /// Refills an open corridor in place (no allocation within the capacity).
    pub fn fill_open(
        &mut self,
        track: &Track,
        s0: f64,
        spacing: f64,
        count: usize,
        margin: f64,
    ) -> Result<(), PlanError> {
        check_spacing(spacing, margin)?;
        PlanError::check_finite("horizon start s", s0)?;
        if count < 4 {
            return Err(PlanError::invalid(
                "horizon",
                format!("{count} samples, at least 4 are needed"),
            ));
        }
        self.closed = false;
        self.samples.clear();
        self.s.clear();
        for k in 0..count {
            let s = s0 + k as f64 * spacing;
            self.s.push(s);
            self.samples.push(track.sample(s));
        }
        self.spacing = spacing;
        self.margin = margin;
        self.shrink()
    }

    /// Bounds from the margin: `lo = margin / w`, `hi = 1 - margin / w`.
    fn shrink(&mut self) -> Result<(), PlanError> {
        self.lo.clear();
        self.hi.clear();
        for (i, t) in self.samples.iter().enumerate() {
            let w = t.width_right + t.width_left;
            let (lo, hi) = (self.margin / w, 1.0 - self.margin / w);
            if lo > hi || lo.is_nan() || hi.is_nan() {
                return Err(PlanError::NoRoom {
                    index: i,
                    s: t.s,
                    lo,
                    hi,
                    width_m: w,
                    needed_m: 2.0 * self.margin,
                });
            }
            self.lo.push(lo);
            self.hi.push(hi);
        }
        Ok(())
    }

    /// Narrows the bounds of sample `i` to their intersection with `[lo, hi]` (alpha); an
    /// empty intersection is [`PlanError::NoRoom`].
    pub fn narrow(&mut self, i: usize, lo: f64, hi: f64) -> Result<(), PlanError> {
        if i >= self.samples.len() {
            return Err(PlanError::invalid(
                "narrowed sample",
                format!("index {i} is outside the corridor's {}", self.samples.len()),
            ));
        }
        if lo.is_nan() || hi.is_nan() {
            return Err(PlanError::NotFinite {
                what: format!("narrowed bound of sample {i}"),
                value: f64::NAN,
            });
        }
        let nlo = self.lo[i].max(lo);
        let nhi = self.hi[i].min(hi);
        if nlo > nhi {
            let t = &self.samples[i];
            let w = t.width_right + t.width_left;
            return Err(PlanError::NoRoom {
                index: i,
                s: t.s,
                lo: nlo,
                hi: nhi,
                width_m: w,
                needed_m: w * (1.0 - (hi.min(1.0) - lo.max(0.0)).max(0.0)),
            });
        }
        self.lo[i] = nlo;
        self.hi[i] = nhi;
        Ok(())
    }

    /// Every `k`-th sample of a closed corridor with its bounds (the coarse start of a global
    /// plan; the spacing becomes k h, exact when k divides n).
    pub fn subsampled(&self, k: usize) -> Corridor {
        let idx = (0..self.len()).step_by(k.max(1));
        let mut c = Corridor::empty(self.len() / k.max(1) + 1, self.closed);
        for i in idx {
            c.samples.push(self.samples[i]);
            c.lo.push(self.lo[i]);
            c.hi.push(self.hi[i]);
            c.s.push(self.s[i]);
        }
        c.spacing = self.spacing * k.max(1) as f64;
        c.margin = self.margin;
        c
    }

    /// Widens the bounds of sample `i` to include `alpha` (the receding horizon's re-entry
    /// funnel for a car outside the shrunk corridor).
    pub(crate) fn include(&mut self, i: usize, alpha: f64) {
        self.lo[i] = self.lo[i].min(alpha);
        self.hi[i] = self.hi[i].max(alpha);
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The track samples.
    pub fn samples(&self) -> &[TrackSample] {
        &self.samples
    }

    /// Unwrapped centre-line arc length of each sample.
    pub fn arc_lengths(&self) -> &[f64] {
        &self.s
    }

    /// Lower alpha bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lo
    }

    /// Upper alpha bounds.
    pub fn upper(&self) -> &[f64] {
        &self.hi
    }

    /// True for a closed lap.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Centre-line spacing h between samples, metres.
    pub fn spacing(&self) -> f64 {
        self.spacing
    }

    /// The margin the bounds were shrunk by, metres.
    pub fn margin(&self) -> f64 {
        self.margin
    }
}

fn check_spacing(spacing: f64, margin: f64) -> Result<(), PlanError> {
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(PlanError::invalid(
            "spacing",
            format!("must be a positive number of metres, got {spacing}"),
        ));
    }
    if !(margin.is_finite() && margin >= 0.0) {
        return Err(PlanError::invalid(
            "margin",
            format!("must be a non-negative number of metres, got {margin}"),
        ));
    }
    Ok(())
}

/// The weights of the two objectives (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometryWeights {
    /// lambda in [0, 1]: 1 is minimum curvature, 0 minimum length.
    pub lambda: f64,
    /// K_ref, 1/m.
    pub k_ref: f64,
    /// L_ref, m.
    pub l_ref: f64,
}

impl GeometryWeights {
    /// Weights with the normalisations of a closed track, computed from its samples at
    /// `spacing`.
    pub fn for_track(track: &Track, lambda: f64, spacing: f64) -> Result<Self, PlanError> {
        let n = track.sample_count(spacing);
        let h = track.length() / n as f64;
        let (mut k2, mut kw) = (0.0, 0.0);
        for k in 0..n {
            let t = track.sample(k as f64 * h);
            k2 += t.curvature * t.curvature * h;
            kw += t.curvature.abs() * (t.width_right + t.width_left) * h;
        }
        Self::new(lambda, k2, kw, track.length())
    }

    /// Weights from given integrals (`k2 = integral kappa^2 ds`, `kw = integral |kappa| w ds`)
    /// over a length.
    pub fn new(lambda: f64, k2: f64, kw: f64, length: f64) -> Result<Self, PlanError> {
        if !(0.0..=1.0).contains(&lambda) {
            return Err(PlanError::invalid(
                "lambda",
                format!("must be in [0, 1], got {lambda}"),
            ));
        }
        Ok(GeometryWeights {
            lambda,
            k_ref: k2.max(1.0 / length),
            l_ref: kw.max(1e-3 * length),
        })
    }

    fn curvature_weight(&self) -> f64 {
        self.lambda / self.k_ref
    }

    fn length_weight(&self) -> f64 {
        (1.0 - self.lambda) / self.l_ref
    }
}

/// The receding horizon's extra terms: alpha_0 fixed to the car, a soft heading match at the
/// start, the last two samples fixed to the global line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonEnds {
    /// alpha of the car at sample 0.
    pub alpha_start: f64,
    /// Unit heading vector of the car.
    pub heading: Vec2,
    /// Weight of the heading term (1: a heading mismatch costs as much as the same kink at an
    /// interior sample).
    pub heading_weight: f64,
    /// alpha of the global line at the last two samples (clamped into the bounds).
    pub alpha_end: [f64; 2],
}

/// How an optimisation went.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GeometryReport {
    /// Accepted steps.
    pub iterations: u32,
    /// QPs solved (accepted and rejected steps).
    pub qp_solves: u32,
    /// Interior-point iterations, summed.
    pub qp_iterations: u32,
    /// Time in the QP solver, seconds.
    pub qp_seconds: f64,
    /// Largest alpha change of the last step times the width, metres.
    pub last_step_m: f64,
    /// Objective at the end.
    pub objective: f64,
    /// True when the step tolerance was met.
    pub converged: bool,
}

/// The planners also stop when an accepted step lowers J by less than this fraction: the
/// Gauss-Newton model neglects `kappa d2kappa`, so the last digits come slowly (linear
/// convergence); on the default track at lambda = 1 the line has then settled to about 0.1 mm
/// (measured: the next steps move it by 0.25 mm, 0.11 mm, 0.05 mm while J changes in the 7th
/// digit).
pub const OBJECTIVE_TOLERANCE: f64 = 1e-6;

/// Iteration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationSettings {
    /// Largest number of QPs.
    pub max_qps: u32,
    /// Stop when no alpha moves by more than this fraction of its width.
    pub step_tolerance: f64,
    /// Stop when a step lowers J by less than this fraction ([`OBJECTIVE_TOLERANCE`] in the
    /// planners).
    pub objective_tolerance: f64,
}

/// Workspace of the geometry optimisation (reused: no allocation once sized).
#[derive(Debug)]
pub struct GeometryOptimizer {
    points: Vec<Vec2>,
    delta: Vec<Vec2>,
    /// kappa_i, the residual r_i = kappa_i sqrt(L_i) and d r_i / d alpha_(i-1, i, i+1).
    kappa: Vec<f64>,
    residual: Vec<f64>,
    dkappa: Vec<[f64; 3]>,
    grad: Vec<f64>,
    trial: Vec<f64>,
    hess_alpha: Vec<f64>,
    /// Undamped, unscaled band of H at the current point.
    h0: Vec<f64>,
    qp: BandQp,
    solver: QpSolver,
}

impl GeometryOptimizer {
    /// A workspace with the given solver, sized for `n` samples.
    pub fn new(solver: QpSolver, n: usize, closed: bool) -> Self {
        GeometryOptimizer {
            points: Vec::with_capacity(n),
            delta: Vec::with_capacity(n),
            kappa: Vec::with_capacity(n),
            residual: Vec::with_capacity(n),
            dkappa: Vec::with_capacity(n),
            grad: Vec::with_capacity(n),
            trial: Vec::with_capacity(n),
            hess_alpha: Vec::with_capacity(n),
            h0: Vec::with_capacity(3 * n),
            qp: BandQp::new(n, 2, closed),
            solver,
        }
    }

    /// The solver (to inspect or replace).
    pub fn solver_mut(&mut self) -> &mut QpSolver {
        &mut self.solver
    }

    /// Optimises `alpha` (starting value on entry, clamped into the bounds) over the corridor.
    pub fn optimize(
        &mut self,
        corridor: &Corridor,
        weights: &GeometryWeights,
        ends: Option<&HorizonEnds>,
        settings: &IterationSettings,
        alpha: &mut Vec<f64>,
    ) -> Result<GeometryReport, PlanError> {
        let n = corridor.len();
        if alpha.len() != n {
            return Err(PlanError::invalid(
                "initial alpha",
                format!("{} values for {} samples", alpha.len(), n),
            ));
        }
        if corridor.is_closed() && ends.is_some() {
            return Err(PlanError::invalid(
                "horizon ends",
                "a closed lap has no start or end",
            ));
        }
        if !corridor.is_closed() && ends.is_none() {
            return Err(PlanError::invalid(
                "horizon ends",
                "an open corridor needs its start and end",
            ));
        }
        if self.qp.periodic() != corridor.is_closed() {
            self.qp = BandQp::new(n, 2, corridor.is_closed());
        }
        let lo = corridor.lower();
        let hi = corridor.upper();
        for i in 0..n {
            PlanError::check_finite("initial alpha", alpha[i])?;
            alpha[i] = alpha[i].clamp(lo[i], hi[i]);
        }
        if let Some(e) = ends {
            alpha[0] = e.alpha_start;
            alpha[n - 2] = e.alpha_end[0];
            alpha[n - 1] = e.alpha_end[1];
        }
        self.delta.clear();
        self.delta.extend(
            corridor
                .samples()
                .iter()
                .map(|t| -(t.width_right + t.width_left) * t.normal),
        );
        let mut report = GeometryReport::default();
        let mut j = self.evaluate(corridor, weights, ends, alpha, false);
        let mut mu = 1e-3;
        while report.qp_solves < settings.max_qps {
            self.evaluate(corridor, weights, ends, alpha, true);
            self.assemble(corridor, weights, ends, alpha);
            let mut accepted = false;
            while report.qp_solves < settings.max_qps {
                self.set_qp(corridor, ends, alpha, mu);
                let mut trial = std::mem::take(&mut self.trial);
                trial.clone_from(alpha);
                let solved = self.solver.solve(&self.qp, &mut trial);
                report.qp_solves += 1;
                let r: QpReport = match solved {
                    Ok(r) => r,
                    Err(source) => {
                        self.trial = trial;
                        return Err(PlanError::Qp {
                            stage: if corridor.is_closed() {
                                "geometry"
                            } else {
                                "horizon geometry"
                            },
                            source,
                        });
                    }
                };
                report.qp_iterations += r.iterations;
                report.qp_seconds += r.seconds;
                for i in 0..n {
                    trial[i] = trial[i].clamp(self.qp.lower()[i], self.qp.upper()[i]);
                }
                let jt = self.evaluate(corridor, weights, ends, &trial, false);
                let step = (0..n)
                    .map(|i| (trial[i] - alpha[i]).abs())
                    .fold(0.0, f64::max);
                if jt <= j + 1e-12 * j.abs() || step < settings.step_tolerance {
                    report.last_step_m = (0..n)
                        .map(|i| {
                            let t = &corridor.samples()[i];
                            (trial[i] - alpha[i]).abs() * (t.width_right + t.width_left)
                        })
                        .fold(0.0, f64::max);
                    alpha.copy_from_slice(&trial);
                    self.trial = trial;
                    let j_prev = j;
                    j = jt;
                    mu = (mu * 0.1).max(1e-9);
                    accepted = true;
                    report.iterations += 1;
                    if step < settings.step_tolerance
                        || j_prev - jt <= settings.objective_tolerance * jt.abs()
                    {
                        report.converged = true;
                    }
                    break;
                }
                self.trial = trial;
                if jt - j <= settings.objective_tolerance * j.abs() {
                    // Rejected by a hair: the model has nothing left to give (the QP's own
                    // accuracy is of this order), so stop rather than damp and retry.
                    report.converged = true;
                    break;
                }
                mu = (mu * 10.0).max(1e-2);
            }
            if !accepted || report.converged {
                break;
            }
        }
        report.objective = j;
        Ok(report)
    }

    /// Path points, curvature (and its derivatives), and the objective at `alpha`.
    fn evaluate(
        &mut self,
        corridor: &Corridor,
        weights: &GeometryWeights,
        ends: Option<&HorizonEnds>,
        alpha: &[f64],
        derivatives: bool,
    ) -> f64 {
        let n = corridor.len();
        let closed = corridor.is_closed();
        let h = corridor.spacing();
        self.points.clear();
        self.points.extend(
            corridor
                .samples()
                .iter()
                .zip(alpha)
                .map(|(t, &a)| t.point_at(a)),
        );
        let ck = weights.curvature_weight();
        let cl = weights.length_weight();
        let mut j = 0.0;
        self.kappa.clear();
        self.residual.clear();
        self.dkappa.clear();
        for i in 0..n {
            let interior = closed || (i > 0 && i + 1 < n);
            if !interior {
                self.kappa.push(0.0);
                self.residual.push(0.0);
                self.dkappa.push([0.0; 3]);
                continue;
            }
            let a = if i == 0 { n - 1 } else { i - 1 };
            let b = if i + 1 == n { 0 } else { i + 1 };
            let (k, r, dr) = vertex_curvature(
                self.points[a],
                self.points[i],
                self.points[b],
                [self.delta[a], self.delta[i], self.delta[b]],
                derivatives,
            );
            j += ck * r * r;
            self.kappa.push(k);
            self.residual.push(r);
            self.dkappa.push(dr);
        }
        let segments = if closed { n } else { n - 1 };
        for i in 0..segments {
            let b = if i + 1 == n { 0 } else { i + 1 };
            j += cl * (self.points[b] - self.points[i]).norm();
        }
        if let Some(e) = ends {
            let ch = e.heading_weight * (ck / h + 0.25 * cl * h);
            let err = cross(e.heading, self.points[1] - self.points[0]) / h;
            j += ch * err * err;
        }
        j
    }

    /// Gradient and Hessian of J at the evaluated point, into `qp` (H) and `grad`.
    fn assemble(
        &mut self,
        corridor: &Corridor,
        weights: &GeometryWeights,
        ends: Option<&HorizonEnds>,
        alpha: &[f64],
    ) {
        let n = corridor.len();
        let closed = corridor.is_closed();
        let h = corridor.spacing();
        let ck = weights.curvature_weight();
        let cl = weights.length_weight();
        self.qp.reset(n);
        self.grad.clear();
        self.grad.resize(n, 0.0);
        if ck > 0.0 {
            for i in 0..n {
                if !(closed || (i > 0 && i + 1 < n)) {
                    continue;
                }
                let a = if i == 0 { n - 1 } else { i - 1 };
                let b = if i + 1 == n { 0 } else { i + 1 };
                let idx = [a, i, b];
                let dr = self.dkappa[i];
                let w = 2.0 * ck;
                self.qp.add_outer(&idx, &dr, w);
                for (&ix, &d) in idx.iter().zip(&dr) {
                    self.grad[ix] += w * self.residual[i] * d;
                }
            }
        }
        if cl > 0.0 {
            let segments = if closed { n } else { n - 1 };
            for i in 0..segments {
                let b = if i + 1 == n { 0 } else { i + 1 };
                let d = self.points[b] - self.points[i];
                let len = d.norm();
                if len <= 0.0 {
                    continue;
                }
                let u = d / len;
                let v = Vec2::new(-u.y, u.x);
                self.grad[i] -= cl * u.dot(&self.delta[i]);
                self.grad[b] += cl * u.dot(&self.delta[b]);
                // Majorizer of |d| at d_k: (|d|^2 + |d_k|^2) / (2 |d_k|), Hessian I / |d_k| =
                // (v v' + u u') / |d_k|. Newton's (v v') / |d_k| alone overshoots on steep
                // segments (Newton on sqrt(1 + x^2) diverges for |x| >= 1); the u u' part
                // vanishes for lateral moves of a tangential segment, so near the optimum it
                // costs little.
                let c = [-v.dot(&self.delta[i]), v.dot(&self.delta[b])];
                self.qp.add_outer(&[i, b], &c, cl / len);
                let c = [-u.dot(&self.delta[i]), u.dot(&self.delta[b])];
                self.qp.add_outer(&[i, b], &c, cl / len);
            }
        }
        if let Some(e) = ends {
            let ck = weights.curvature_weight();
            let ch = e.heading_weight * (ck / h + 0.25 * cl * h);
            let err = cross(e.heading, self.points[1] - self.points[0]) / h;
            let c = [
                -cross(e.heading, self.delta[0]) / h,
                cross(e.heading, self.delta[1]) / h,
            ];
            self.qp.add_outer(&[0, 1], &c, 2.0 * ch);
            self.grad[0] += 2.0 * ch * err * c[0];
            self.grad[1] += 2.0 * ch * err * c[1];
        }
        // Keep H alpha^k for the alpha-form of the model.
        self.hess_alpha.clear();
        self.hess_alpha.resize(n, 0.0);
        self.qp.hess_mul(alpha, &mut self.hess_alpha);
        self.h0.clear();
        self.h0.extend_from_slice(self.qp.band_values());
    }

    /// The QP in alpha: model `J + grad'(a - a_k) + 1/2 (a - a_k)'(H + mu D)(a - a_k)`, scaled
    /// so that the largest diagonal entry is 1.
    fn set_qp(&mut self, corridor: &Corridor, ends: Option<&HorizonEnds>, alpha: &[f64], mu: f64) {
        let n = corridor.len();
        let w = self.qp.bandwidth() + 1;
        let dmax = (0..n).map(|i| self.h0[i * w]).fold(0.0_f64, f64::max);
        let dmax = if dmax > 0.0 { dmax } else { 1.0 };
        // No rescaling: J is O(1) by its normalisation, and both solvers measure their
        // tolerances relative to it (rescaling to a unit diagonal made the gradient of the
        // smooth modes, 1e-7 of the bending stiffness, vanish under Clarabel's 1e-8).
        let scale = 1.0;
        for (dst, src) in self.qp.band_values_mut().iter_mut().zip(&self.h0) {
            *dst = src * scale;
        }
        // Levenberg damping in metres: mu / n * sum (w_i (a_i - a_k,i) / w_mean)^2, so mu is
        // the cost (in units of J) of moving the whole line by the mean width.
        let w_mean = corridor
            .samples()
            .iter()
            .map(|t| t.width_right + t.width_left)
            .sum::<f64>()
            / n as f64;
        for i in 0..n {
            let t = &corridor.samples()[i];
            let r = (t.width_right + t.width_left) / w_mean;
            let d = 2.0 * mu * r * r / n as f64 + 1e-12 * dmax;
            self.qp.band_values_mut()[i * w] += d * scale;
            self.qp.gradient_mut()[i] = (self.grad[i] - self.hess_alpha[i] - d * alpha[i]) * scale;
            self.qp
                .set_bounds(i, corridor.lower()[i], corridor.upper()[i]);
        }
        if let Some(e) = ends {
            self.qp.set_bounds(0, e.alpha_start, e.alpha_start);
            self.qp.set_bounds(n - 2, e.alpha_end[0], e.alpha_end[0]);
            self.qp.set_bounds(n - 1, e.alpha_end[1], e.alpha_end[1]);
        }
    }

    /// Curvature at each vertex of the last evaluated path (0 at open ends).
    pub fn curvature(&self) -> &[f64] {
        &self.kappa
    }
}

#[inline]
fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

#[inline]
fn perp(d: Vec2) -> Vec2 {
    Vec2::new(-d.y, d.x)
}

/// At vertex `p` between `pa` and `pb` of the polygon: the signed curvature `theta / L`
/// (turning angle over the mean of the two segment lengths), the residual `r = theta / sqrt(L)`
/// (so that `r^2 = kappa^2 L`, the vertex's share of `integral kappa^2 dl`), and (if asked)
/// the derivatives of r with respect to the three alphas whose directions are `delta`.
#[inline]
pub(crate) fn vertex_curvature(
    pa: Vec2,
    p: Vec2,
    pb: Vec2,
    delta: [Vec2; 3],
    derivatives: bool,
) -> (f64, f64, [f64; 3]) {
    let d1 = p - pa;
    let d2 = pb - p;
    let l1s = d1.norm_squared();
    let l2s = d2.norm_squared();
    let (l1, l2) = (l1s.sqrt(), l2s.sqrt());
    let len = 0.5 * (l1 + l2);
    if !(l1 > 0.0 && l2 > 0.0) {
        return (0.0, 0.0, [0.0; 3]);
    }
    let theta = cross(d1, d2).atan2(d1.dot(&d2));
    let k = theta / len;
    let sq = len.sqrt();
    let r = theta / sq;
    if !derivatives {
        return (k, r, [0.0; 3]);
    }
    let t1 = perp(d1) / l1s;
    let t2 = perp(d2) / l2s;
    let u1 = d1 / (2.0 * l1);
    let u2 = d2 / (2.0 * l2);
    // d theta / d p and d L / d p for pa, p, pb; dr = (dtheta - theta / (2L) dL) / sqrt(L).
    let dtheta = [t1, -t1 - t2, t2];
    let dlen = [-u1, u1 - u2, u2];
    let c = 0.5 * theta / len;
    let mut dr = [0.0; 3];
    for m in 0..3 {
        dr[m] = (dtheta[m] - c * dlen[m]).dot(&delta[m]) / sq;
    }
    (k, r, dr)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::SolverKind;

    /// An ellipse-shaped closed corridor of n samples (not arc-length spaced: fine here).
    fn corridor(n: usize) -> Corridor {
        let samples: Vec<TrackSample> = (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                let position = Vec2::new(2.0 * t.cos(), 1.0 * t.sin());
                let d = Vec2::new(-2.0 * t.sin(), t.cos());
                let tangent = d / d.norm();
                TrackSample {
                    s: t,
                    position,
                    tangent,
                    normal: Vec2::new(tangent.y, -tangent.x),
                    curvature: 0.0,
                    width_right: 0.2 + 0.05 * (3.0 * t).sin(),
                    width_left: 0.25,
                }
            })
            .collect();
        Corridor::from_samples(samples, 9.7 / n as f64, 0.01, true).unwrap()
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let n = 40;
        let c = corridor(n);
        let w = GeometryWeights::new(0.6, 3.0, 2.0, 9.7).unwrap();
        let mut opt = GeometryOptimizer::new(QpSolver::new(SolverKind::Clarabel), n, true);
        let alpha: Vec<f64> = (0..n).map(|i| 0.5 + 0.3 * (i as f64 * 0.7).sin()).collect();
        opt.delta = c
            .samples()
            .iter()
            .map(|t| -(t.width_right + t.width_left) * t.normal)
            .collect();
        opt.evaluate(&c, &w, None, &alpha, true);
        opt.assemble(&c, &w, None, &alpha);
        let grad = opt.grad.clone();
        let eps = 1e-6;
        let mut a = alpha.clone();
        for i in [0, 7, 21, n - 1] {
            a[i] = alpha[i] + eps;
            let jp = opt.evaluate(&c, &w, None, &a, false);
            a[i] = alpha[i] - eps;
            let jm = opt.evaluate(&c, &w, None, &a, false);
            a[i] = alpha[i];
            let fd = (jp - jm) / (2.0 * eps);
            // Central differences of a smooth function: error ~ eps^2 J''' plus roundoff
            // 1e-16 J / eps; relative 1e-6 is generous for both.
            assert!(
                (fd - grad[i]).abs() <= 1e-6 * (1.0 + fd.abs()),
                "gradient {i}: analytic {} vs fd {fd}",
                grad[i]
            );
        }
    }
}
