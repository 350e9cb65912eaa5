//! How a track is built from its data: the smoothing policy and the tolerances of the checks
//! (apart from `track.rs` so that the smoothing, which the build calls, can read them).

/// How the centre line may be smoothed (see [`crate::smoothing`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SmoothingMode {
    /// Interpolate the data; smooth only as much as needed to keep the
    /// borders from folding.
    Auto,
    /// Always interpolate the data.
    Off,
    /// Always smooth with this smoothing length, metres.
    Fixed(f64),
}

/// Tolerances for building a track.
///
/// The fold measure is |kappa| w on the inside of a turn: the inner border
/// r0 -/+ w n0 moves at the speed 1 - |kappa| w along s, so it shrinks to a
/// point at 1 and runs backwards (folds) above 1. The defaults:
/// - `touch_ratio` 0.95: within 5 % of touching is worth a warning (the
///   Norisring hairpin of the TUM database, 1.0006, and the ORCA corners).
/// - `fold_ratio` 1.15: a spline cannot follow a border that is a sharp
///   point exactly; on the ORCA S-bend (two arcs of radius = half-width
///   back to back) any smooth centre line that keeps the borders reaches
///   1.07-1.13 unless it moves by a centimetre. Up to 1.15 the border's
///   backward loop is a few millimetres (3.1 mm on ORCA at 1.094), less
///   than half a 1:43 car's width, so a planner that keeps the car inside
///   the corridor never uses it.
///   Above it the corridor is undrivable (the ORCA interpolating spline:
///   1.50, radius 0.124 m for a 0.185 m width).
/// - `smoothing_target` 1.10: smooth until every turn is below this (a
///   margin under `fold_ratio`); do not chase 1.0, which would move the
///   centre line by ~1 cm at the ORCA S-bend for no gain in the corridor.
/// - `max_shift_fraction` 0.05: no data point moves by more than 5 % of the
///   narrowest track width (18.5 mm on ORCA; it moves 0.49 mm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOptions {
    /// Smoothing policy.
    pub smoothing: SmoothingMode,
    /// [`SmoothingMode::Auto`] smooths until the worst |kappa| w on the
    /// inside of a turn is at most this.
    pub smoothing_target: f64,
    /// Largest centre-line displacement the smoothing may cause, as a
    /// fraction of the narrowest total width of the data.
    pub max_shift_fraction: f64,
    /// |kappa| w at or above this: the border touches itself (a warning).
    pub touch_ratio: f64,
    /// |kappa| w above this: the border folds (an error).
    pub fold_ratio: f64,
    /// Look for parts of the corridor that overlap (an error).
    pub check_overlap: bool,
}

impl Default for TrackOptions {
    fn default() -> Self {
        Self {
            smoothing: SmoothingMode::Auto,
            smoothing_target: 1.10,
            max_shift_fraction: 0.05,
            touch_ratio: 0.95,
            fold_ratio: 1.15,
            check_overlap: true,
        }
    }
}
