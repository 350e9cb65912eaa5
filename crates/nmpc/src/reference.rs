//! The reference the tracker follows: one [`StageReference`] per stage `k = 0..=N`, stage `k`
//! for the time `t_0 + k Ts` where `t_0` is the time of the state handed to the feedback
//! phase. The planner's samples `(t, s, x, y, phi, v_x, kappa)` at `Ts` map onto it field by
//! field; for tests and benchmarks, [`fill_along_path`] builds one from a path and a speed.

/// The reference for one stage: where the car should be, pointing along which tangent, how
/// fast, on a path of which curvature.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageReference {
    /// X \[m\].
    pub x: f64,
    /// Y \[m\].
    pub y: f64,
    /// Tangent angle of the path \[rad\] (any branch; unwrapped against the prediction).
    pub phi: f64,
    /// Speed along the path \[m/s\].
    pub v: f64,
    /// Curvature of the path \[1/m\], positive turning left.
    pub kappa: f64,
    /// A full reference state `[phi, v_x, v_y, omega, delta, D]` (the body's heading, any
    /// branch, and the rest of [`racecars_model::AugmentedModel`]'s state) from a dynamic
    /// optimum: the slip model tracks it instead of the steady-state values for `kappa` and
    /// `v` (the no-slip model takes its `delta` and `D`).
    pub full: Option<[f64; 6]>,
}

/// The track at one stage as the NMPC constrains it: the slab between the borders along the
/// track's normal at a point of its centre line,
///
/// ```text
/// -right + e_r <= n' (p - c) <= left - e_l
/// ```
///
/// for the car's position `p`, with `e_l`, `e_r` what the body needs at its predicted heading
/// plus [`StageBorder::margin`] (see [`crate::Nmpc`]). The caller takes `c` and `n` where the
/// stage's predicted position projects on the track (the border linearised at the previous
/// iterate, as MPCC does). [`StageBorder::NONE`]: no border at this stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageBorder {
    /// X of the centre-line point `c` \[m\].
    pub x: f64,
    /// Y of `c` \[m\].
    pub y: f64,
    /// The unit normal `n` there, pointing left of the driving direction: x component.
    pub nx: f64,
    /// `n`'s y component.
    pub ny: f64,
    /// Distance from `c` to the left border along `n` \[m\] (infinite: none).
    pub left: f64,
    /// Distance from `c` to the right border along `-n` \[m\] (infinite: none).
    pub right: f64,
    /// Curvature of the centre line at `c` \[1/m\], positive turning left: the outer border
    /// curves away from its tangent, and the body's corners need that much more room.
    pub kappa: f64,
    /// Room kept on each side beyond the body \[m\] (the estimate's uncertainty, a fixed
    /// margin), at least 0.
    pub margin: f64,
}

impl StageBorder {
    /// No border at this stage.
    pub const NONE: StageBorder = StageBorder {
        x: 0.0,
        y: 0.0,
        nx: 0.0,
        ny: 1.0,
        left: f64::INFINITY,
        right: f64::INFINITY,
        kappa: 0.0,
        margin: 0.0,
    };

    /// Whether a side is bounded.
    pub fn is_bounded(&self) -> bool {
        self.left.is_finite() || self.right.is_finite()
    }

    /// Whether its numbers may enter the QP: finite (the widths may be `+inf`), the normal a
    /// unit vector, the margin at least 0.
    pub fn is_valid(&self) -> bool {
        let finite = [self.x, self.y, self.nx, self.ny, self.kappa, self.margin]
            .iter()
            .all(|v| v.is_finite());
        let width_ok = |w: f64| !w.is_nan() && w > f64::NEG_INFINITY;
        finite
            && width_ok(self.left)
            && width_ok(self.right)
            && self.margin >= 0.0
            && ((self.nx * self.nx + self.ny * self.ny) - 1.0).abs() < 1e-6
    }
}

impl Default for StageBorder {
    fn default() -> Self {
        Self::NONE
    }
}

/// A fixed-capacity buffer of the `N + 1` stage references of one sample, and of the track's
/// borders at each stage, filled in place by the caller ([`Reference::stages_mut`],
/// [`Reference::borders_mut`]); built once for a horizon.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    stages: Vec<StageReference>,
    borders: Vec<StageBorder>,
}

impl Reference {
    /// A buffer for horizon `n` (`n + 1` stages), all zero, without borders.
    pub fn new(n: usize) -> Self {
        Self {
            stages: vec![StageReference::default(); n + 1],
            borders: vec![StageBorder::NONE; n + 1],
        }
    }

    /// The horizon N (the buffer holds N + 1 stages).
    pub fn horizon(&self) -> usize {
        self.stages.len() - 1
    }

    /// The stages `0..=N`.
    pub fn stages(&self) -> &[StageReference] {
        &self.stages
    }

    /// The stages `0..=N`, to fill.
    pub fn stages_mut(&mut self) -> &mut [StageReference] {
        &mut self.stages
    }

    /// The borders of stages `0..=N` ([`StageBorder::NONE`] where there is none).
    pub fn borders(&self) -> &[StageBorder] {
        &self.borders
    }

    /// The borders, to fill.
    pub fn borders_mut(&mut self) -> &mut [StageBorder] {
        &mut self.borders
    }

    /// Drops stage 0 and repeats the last: the reference one sample later when no new one
    /// arrived.
    pub fn shift(&mut self) {
        self.stages.rotate_left(1);
        self.borders.rotate_left(1);
        let n = self.stages.len();
        if n >= 2 {
            self.stages[n - 1] = self.stages[n - 2];
            self.borders[n - 1] = self.borders[n - 2];
        }
    }

    /// Whether every number is finite (the borders: [`StageBorder::is_valid`]).
    pub fn is_finite(&self) -> bool {
        self.borders.iter().all(StageBorder::is_valid)
            && self.stages.iter().all(|s| {
                s.x.is_finite()
                    && s.y.is_finite()
                    && s.phi.is_finite()
                    && s.v.is_finite()
                    && s.kappa.is_finite()
                    && s.full.is_none_or(|f| f.iter().all(|v| v.is_finite()))
            })
    }
}

/// A point of a path parametrised by arc length: position, tangent angle, curvature.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PathPoint {
    /// X \[m\].
    pub x: f64,
    /// Y \[m\].
    pub y: f64,
    /// Tangent angle \[rad\].
    pub phi: f64,
    /// Curvature \[1/m\].
    pub kappa: f64,
}

/// Fills `reference` along `path` from arc length `s0`, stage `k + 1` one sample of
/// `speed(s_k)` after stage `k`: `s_(k+1) = s_k + speed(s_k) Ts`. Returns the arc length of
/// stage 1 (where the reference starts one sample later at the same speed).
pub fn fill_along_path(
    reference: &mut Reference,
    s0: f64,
    ts: f64,
    path: impl Fn(f64) -> PathPoint,
    speed: impl Fn(f64) -> f64,
) -> f64 {
    let mut s = s0;
    let mut s1 = s0;
    for (k, st) in reference.stages_mut().iter_mut().enumerate() {
        let p = path(s);
        let v = speed(s);
        *st = StageReference {
            x: p.x,
            y: p.y,
            phi: p.phi,
            v,
            kappa: p.kappa,
            full: None,
        };
        s += v * ts;
        if k == 0 {
            s1 = s;
        }
    }
    s1
}
