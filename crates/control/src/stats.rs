//! What a run is judged by: laps, the tracking error E_rr, off-track steps, step times.
//!
//! E_rr is the thesis's: at each control step, the distance between the position the plan
//! had for that step and the position the car actually has (Chapter 4; averaged per lap).
//!
//! A lap is only a lap if the car drove it: where two recorded steps are more than
//! [`JUMP_GAP_S`] apart (the estimates stopped: a restarted simulator or VPU, a watchdog stop)
//! or the car moved further along the track between them than [`JUMP_SPEED_MPS`] allows (a
//! teleport, a restart at the start line), the lap in progress is void: the next crossing of
//! the line starts a new lap and is not recorded as one. `voided_laps` and `jumps` say so.
//!
//! The braking at the end of a run ([`crate::finish`]; from [`RunStats::begin_braking`] on) is
//! not racing: its steps count no lap and no lap time, and add nothing to the E_rr figures,
//! but their off-track steps, contacts, offsets and step times count with the run's (the point
//! of braking on the line is that the car stays on the track), and [`BrakingReport`] has them
//! apart too.

use crate::histogram::{Histogram, Percentiles};
use racecars_track::LapCounter;

/// One completed lap.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LapRecord {
    /// Lap time, s (the first lap counts from the start of the run).
    pub time_s: f64,
    /// Mean E_rr over the lap's steps, m.
    pub err_mean_m: f64,
    /// Largest E_rr in the lap, m.
    pub err_max_m: f64,
}

/// The report of a run (the JSON of `vcu simulate`, and the core of `vcu run`'s).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunReport {
    /// Laps completed (all of them, also beyond the ones `laps` keeps).
    pub completed_laps: usize,
    /// Each completed lap, the first `max_laps` of [`RunStats::new`] (the list is allocated
    /// at start, so a long run keeps the first ones and counts the rest).
    pub laps: Vec<LapRecord>,
    /// Control steps with the car's body over a border.
    pub off_track_steps: u64,
    /// Contacts with obstacle cars that began.
    pub collisions: u64,
    /// Largest distance of the car's centre from the centre line, m.
    pub max_lateral_offset_m: f64,
    /// Mean E_rr over all steps but the braking's at the end, m.
    pub err_mean_m: f64,
    /// Control step time (preparation + feedback), ms.
    pub step_ms: Percentiles,
    /// Control steps taken (the braking's at the end too).
    pub steps: u64,
    /// Laps not recorded because the car jumped or the estimates stopped during them.
    pub voided_laps: u64,
    /// Jumps of the car (or gaps of the estimates) seen.
    pub jumps: u64,
    /// The braking to a standstill after the run's end (none: the run did not brake, e.g.
    /// the watchdog had stopped the car, or the caller cut the motor).
    pub braking: Option<BrakingReport>,
}

/// How the braking at the end of a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BrakingEnd {
    /// The car came to a standstill (below [`crate::finish::STOP_SPEED_MPS`]).
    Stopped,
    /// Not stopped by the time bound: the motor was cut anyway.
    Overdue,
    /// Cut before a standstill: the watchdog (stale estimates), an e-stop or a second stop
    /// request.
    Cut,
}

/// The braking to a standstill at the end of a run ([`crate::finish`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BrakingReport {
    /// When the braking began (the run's clock), s.
    pub start_s: f64,
    /// The car's speed then, m/s.
    pub start_speed_mps: f64,
    /// Control steps while braking.
    pub steps: u64,
    /// From the start of the braking to its last step, s.
    pub time_s: f64,
    /// Distance driven along the centre line while braking, m.
    pub distance_m: f64,
    /// Steps with the car's body over a border while braking (also in the run's
    /// `off_track_steps`).
    pub off_track_steps: u64,
    /// Largest distance of the car's centre from the centre line while braking, m.
    pub max_lateral_offset_m: f64,
    /// How it ended (none: still braking when the report was made).
    pub end: Option<BrakingEnd>,
}

/// Steps further apart than this void the lap in progress, s.
pub const JUMP_GAP_S: f64 = 0.5;

/// Progress along the track faster than this between two steps is a jump, m/s (a 1:43 car
/// does not reach a third of it), plus 5 cm for the estimate's noise.
pub const JUMP_SPEED_MPS: f64 = 10.0;

/// Accumulates a run, allocation-free per step (the lap list has room for `max_laps`).
#[derive(Debug, Clone)]
pub struct RunStats {
    laps: LapCounter,
    length: f64,
    last: Option<(f64, f64)>,
    lap_void: bool,
    voided: u64,
    jumps: u64,
    lap_start: f64,
    lap_err_sum: f64,
    lap_err_max: f64,
    lap_steps: u64,
    records: Vec<LapRecord>,
    max_laps: usize,
    completed: usize,
    off_track_steps: u64,
    collisions: u64,
    max_lateral: f64,
    err_sum: f64,
    steps: u64,
    /// Steps whose E_rr counts (not the braking's).
    err_steps: u64,
    step_times: Histogram,
    braking: Option<BrakingReport>,
}

impl RunStats {
    /// The completed laps kept so far (the first `max_laps`).
    pub fn laps(&self) -> &[LapRecord] {
        &self.records
    }

    /// Statistics for a track of `length` m, the run starting at time `t0` with the car at `s0`.
    pub fn new(length: f64, t0: f64, s0: f64, max_laps: usize) -> Self {
        let mut laps = LapCounter::new(length);
        laps.update_timed(s0);
        RunStats {
            laps,
            length,
            last: Some((t0, s0)),
            lap_void: false,
            voided: 0,
            jumps: 0,
            lap_start: t0,
            lap_err_sum: 0.0,
            lap_err_max: 0.0,
            lap_steps: 0,
            records: Vec::with_capacity(max_laps),
            max_laps,
            completed: 0,
            off_track_steps: 0,
            collisions: 0,
            max_lateral: 0.0,
            err_sum: 0.0,
            steps: 0,
            err_steps: 0,
            step_times: Histogram::new(),
            braking: None,
        }
    }

    /// One control step at time `t`: the car at arc length `s` and `offset` from the centre
    /// line, `e_rr` from its planned position, `off_track` if its body is over a border,
    /// `new_collisions` contacts begun since the last step, the step took `step_s` seconds.
    /// Returns the lap just completed, if one was.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        t: f64,
        s: f64,
        offset: f64,
        e_rr: f64,
        off_track: bool,
        new_collisions: u64,
        step_s: f64,
    ) -> Option<LapRecord> {
        let e = if e_rr.is_finite() { e_rr } else { 0.0 };
        self.steps += 1;
        self.off_track_steps += u64::from(off_track);
        self.collisions += new_collisions;
        self.max_lateral = self.max_lateral.max(offset.abs());
        self.step_times.record(step_s);
        if let Some(b) = &mut self.braking {
            // Braking after the end: no lap, no lap time, no E_rr; the rest counts.
            b.steps += 1;
            b.time_s = t - b.start_s;
            b.off_track_steps += u64::from(off_track);
            b.max_lateral_offset_m = b.max_lateral_offset_m.max(offset.abs());
            if let Some((_, s_prev)) = self.last {
                let half = 0.5 * self.length;
                b.distance_m += (s - s_prev + half).rem_euclid(self.length) - half;
            }
            self.last = Some((t, s));
            return None;
        }
        self.err_steps += 1;
        self.err_sum += e;
        self.lap_err_sum += e;
        self.lap_err_max = self.lap_err_max.max(e);
        self.lap_steps += 1;
        if let Some((t_prev, s_prev)) = self.last {
            let half = 0.5 * self.length;
            let ds = (s - s_prev + half).rem_euclid(self.length) - half;
            let dt = t - t_prev;
            if dt > JUMP_GAP_S || ds.abs() > JUMP_SPEED_MPS * dt.max(0.0) + 0.05 {
                // Start counting afresh from here: a crossing the jump made is no crossing.
                self.jumps += 1;
                self.lap_void = true;
                self.laps = LapCounter::new(self.length);
                self.laps.update_timed(s);
                self.last = Some((t, s));
                return None;
            }
        }
        self.last = Some((t, s));
        if !self.laps.update_timed(s) {
            return None;
        }
        if self.lap_void {
            self.voided += 1;
            self.lap_void = false;
            self.lap_start = t;
            self.lap_err_sum = 0.0;
            self.lap_err_max = 0.0;
            self.lap_steps = 0;
            return None;
        }
        let rec = LapRecord {
            time_s: t - self.lap_start,
            err_mean_m: self.lap_err_sum / self.lap_steps.max(1) as f64,
            err_max_m: self.lap_err_max,
        };
        self.completed += 1;
        if self.records.len() < self.max_laps {
            self.records.push(rec);
        }
        self.lap_start = t;
        self.lap_err_sum = 0.0;
        self.lap_err_max = 0.0;
        self.lap_steps = 0;
        Some(rec)
    }

    /// The run is over and the car brakes, from time `t` at `speed`: the steps recorded from
    /// now on are the braking's (see the module docs). A second call changes nothing.
    pub fn begin_braking(&mut self, t: f64, speed: f64) {
        if self.braking.is_none() {
            self.braking = Some(BrakingReport {
                start_s: t,
                start_speed_mps: speed,
                steps: 0,
                time_s: 0.0,
                distance_m: 0.0,
                off_track_steps: 0,
                max_lateral_offset_m: 0.0,
                end: None,
            });
        }
    }

    /// How the braking ended (nothing without [`RunStats::begin_braking`]).
    pub fn end_braking(&mut self, end: BrakingEnd) {
        if let Some(b) = &mut self.braking {
            b.end.get_or_insert(end);
        }
    }

    /// The braking so far, once begun.
    pub fn braking(&self) -> Option<&BrakingReport> {
        self.braking.as_ref()
    }

    /// Laps voided so far (see the module docs).
    pub fn voided_laps(&self) -> u64 {
        self.voided
    }

    /// Jumps (or gaps of the estimates) seen so far.
    pub fn jumps(&self) -> u64 {
        self.jumps
    }

    /// Laps completed so far.
    pub fn completed_laps(&self) -> usize {
        self.completed
    }

    /// Laps plus the fraction of the current one.
    pub fn progress(&self) -> f64 {
        self.laps.progress()
    }

    /// The step-time histogram.
    pub fn step_times(&self) -> &Histogram {
        &self.step_times
    }

    /// The report so far.
    pub fn report(&self) -> RunReport {
        RunReport {
            completed_laps: self.completed,
            laps: self.records.clone(),
            off_track_steps: self.off_track_steps,
            collisions: self.collisions,
            max_lateral_offset_m: self.max_lateral,
            err_mean_m: if self.err_steps == 0 {
                0.0
            } else {
                self.err_sum / self.err_steps as f64
            },
            step_ms: Percentiles::from(&self.step_times),
            steps: self.steps,
            voided_laps: self.voided,
            jumps: self.jumps,
            braking: self.braking,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_just_behind_the_line_is_not_a_lap() {
        let mut st = RunStats::new(10.0, 0.0, 10.0 - 1e-9, 4);
        let mut laps = Vec::new();
        for k in 1..=1500 {
            let t = k as f64 * 0.01;
            if let Some(r) = st.record(t, t % 10.0, 0.0, 0.0, false, 0, 1e-4) {
                laps.push(r);
            }
        }
        assert_eq!(laps.len(), 1, "{laps:?}");
        assert!((laps[0].time_s - 10.0).abs() < 0.011);
    }

    /// Found by the 30-minute soak: a run without a lap limit keeps 64 lap records,
    /// and `completed_laps` stopped at 64 although the car drove about 210.
    #[test]
    fn laps_beyond_the_kept_records_are_still_counted() {
        let mut st = RunStats::new(10.0, 0.0, 0.0, 2);
        // 1 m/s on a 10 m track for 49.5 s: 4 laps.
        for k in 1..=4950 {
            let t = k as f64 * 0.01;
            st.record(t, t % 10.0, 0.0, 0.0, false, 0, 1e-4);
        }
        assert_eq!(st.completed_laps(), 4);
        let rep = st.report();
        assert_eq!((rep.completed_laps, rep.laps.len()), (4, 2));
    }

    #[test]
    fn laps_errors_and_counts() {
        let mut st = RunStats::new(10.0, 0.0, 0.0, 8);
        let mut laps = Vec::new();
        // 1 m/s around a 10 m track for 25 s at 100 Hz, E_rr growing with the lap number.
        for k in 1..=2500 {
            let t = k as f64 * 0.01;
            let lap = (t / 10.0).floor();
            if let Some(r) = st.record(t, t % 10.0, 0.01, 0.01 * (lap + 1.0), k == 5, 0, 1e-4) {
                laps.push(r);
            }
        }
        assert_eq!(laps.len(), 2);
        assert!((laps[0].time_s - 10.0).abs() < 0.011);
        assert!((laps[1].time_s - 10.0).abs() < 0.011);
        // The step that completes a lap belongs to the lap it completes, and it is the first
        // step of the next E_rr level: lap 1 averages 0.01 over ~1000 steps plus one 0.02.
        assert!((laps[0].err_mean_m - 0.01).abs() < 2e-5);
        assert!((laps[1].err_max_m - 0.03).abs() < 1e-12);
        let rep = st.report();
        assert_eq!(rep.completed_laps, 2);
        assert_eq!(rep.off_track_steps, 1);
        assert_eq!(rep.steps, 2500);
        assert!((rep.step_ms.median - 0.1).abs() < 0.001);
    }

    #[test]
    fn a_restart_or_a_gap_voids_the_lap_it_falls_in() {
        // 1 m/s on a 10 m track; at 14.99 s the car is at s = 1 m (a restarted simulator,
        // after 2 s without estimates): lap 1 (10 s) counts; the lap in progress at the jump
        // and the part from the jump to the next crossing (23.99 s) are one void lap, not a
        // 14 s one; the lap after it (23.99 to 33.99 s) counts.
        let mut st = RunStats::new(10.0, 0.0, 0.0, 8);
        let mut laps = Vec::new();
        for k in 1..=1299 {
            let t = k as f64 * 0.01;
            if let Some(r) = st.record(t, t % 10.0, 0.0, 0.0, false, 0, 1e-4) {
                laps.push(r);
            }
        }
        for k in 0..=2100 {
            let t = 14.99 + k as f64 * 0.01;
            let s = (1.0 + k as f64 * 0.01) % 10.0;
            if let Some(r) = st.record(t, s, 0.0, 0.0, false, 0, 1e-4) {
                laps.push(r);
            }
        }
        assert_eq!(laps.len(), 2, "{laps:?}");
        assert!((laps[0].time_s - 10.0).abs() < 0.011);
        assert!((laps[1].time_s - 10.0).abs() < 0.011, "{laps:?}");
        let rep = st.report();
        assert_eq!((rep.jumps, rep.voided_laps), (1, 1));
        // A teleport without a gap: 3 m in one 10 ms step.
        let mut st = RunStats::new(10.0, 0.0, 0.0, 8);
        for k in 1..=500 {
            let t = k as f64 * 0.01;
            let s = if k < 300 { t } else { t + 3.0 };
            assert!(st.record(t, s % 10.0, 0.0, 0.0, false, 0, 1e-4).is_none());
        }
        assert_eq!(st.report().jumps, 1);
    }

    /// After the laps the braking's steps cross the line without a lap, add no E_rr, but
    /// their off-track steps count, in the run's total and in the braking's own.
    #[test]
    fn the_braking_counts_no_lap_but_its_off_track_steps() {
        let mut st = RunStats::new(10.0, 0.0, 0.0, 4);
        for k in 1..=950 {
            let t = k as f64 * 0.01;
            st.record(t, t % 10.0, 0.0, 0.01, false, 0, 1e-4);
        }
        st.begin_braking(9.5, 1.0);
        // 1 m/s falling to 0 over 1 s: across the line at s = 10 m, two steps off the track.
        for k in 1..=100 {
            let t = 9.5 + k as f64 * 0.01;
            let tau = k as f64 * 0.01;
            let s = (9.5 + tau - 0.5 * tau * tau) % 10.0;
            let rec = st.record(t, s, 0.1, 0.5, k == 40 || k == 41, 0, 1e-4);
            assert!(rec.is_none(), "a braking step made a lap");
        }
        st.end_braking(BrakingEnd::Stopped);
        st.end_braking(BrakingEnd::Cut);
        let rep = st.report();
        assert_eq!(rep.completed_laps, 0);
        assert_eq!(rep.off_track_steps, 2);
        assert_eq!(rep.steps, 1050);
        assert!((rep.err_mean_m - 0.01).abs() < 1e-12, "{}", rep.err_mean_m);
        let b = rep.braking.expect("braking");
        assert_eq!((b.steps, b.off_track_steps), (100, 2));
        assert!((b.distance_m - 0.5).abs() < 1e-9, "{}", b.distance_m);
        assert!((b.time_s - 1.0).abs() < 1e-9);
        assert!((b.max_lateral_offset_m - 0.1).abs() < 1e-12);
        assert_eq!(b.end, Some(BrakingEnd::Stopped));
    }
}
