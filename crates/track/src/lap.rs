//! Lap progress and lap counting across the start line (s = 0).

/// Counts laps from a stream of arc lengths s in [0, L).
///
/// A step whose s falls by more than L/2 (from near L to near 0) crosses the
/// start line forwards: `laps` goes up by one. A step whose s rises by more
/// than L/2 crosses it backwards: `laps` goes down by one. So a car that
/// jitters back and forth across the line leaves `laps` (and the progress)
/// where they were, and [`LapCounter::update`] reports a completed lap only
/// the first time each lap count is reached. The stream must be dense
/// enough that the car moves less than L/2 between two updates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LapCounter {
    length: f64,
    laps: i64,
    best: i64,
    last_s: Option<f64>,
    start_progress: f64,
    lap_start_progress: f64,
}

impl LapCounter {
    /// A counter for a track of length L (metres, > 0).
    pub fn new(length: f64) -> Self {
        Self {
            length,
            laps: 0,
            best: 0,
            last_s: None,
            start_progress: 0.0,
            lap_start_progress: 0.0,
        }
    }

    /// Feeds the next s. Returns `Some(k)` when lap k has just been
    /// completed for the first time.
    pub fn update(&mut self, s: f64) -> Option<u32> {
        let s = s.rem_euclid(self.length);
        let Some(last) = self.last_s.replace(s) else {
            self.start_progress = s / self.length;
            return None;
        };
        let ds = s - last;
        if ds < -0.5 * self.length {
            self.laps += 1;
        } else if ds > 0.5 * self.length {
            self.laps -= 1;
        }
        if self.laps > self.best {
            self.best = self.laps;
            u32::try_from(self.laps).ok()
        } else {
            None
        }
    }

    /// Feeds the next s like [`LapCounter::update`], for timing laps: returns true when a
    /// lap has just been completed that covered at least half a lap since the previous one
    /// (or since the first update). A crossing sooner than that is a start a hair behind the
    /// line (a car placed at s = L - e, or a projection that rounds there): the lap begins
    /// there instead.
    pub fn update_timed(&mut self, s: f64) -> bool {
        let first = self.last_s.is_none();
        let crossed = self.update(s).is_some();
        let progress = self.progress();
        if first {
            self.lap_start_progress = progress;
            return false;
        }
        if !crossed {
            return false;
        }
        let full = progress - self.lap_start_progress >= 0.5;
        self.lap_start_progress = progress;
        full
    }

    /// Net forward crossings of the start line (can fall when the car backs
    /// across it).
    pub fn laps(&self) -> i64 {
        self.laps
    }

    /// The highest lap count reached so far.
    pub fn completed_laps(&self) -> u32 {
        u32::try_from(self.best).unwrap_or(0)
    }

    /// Progress in laps: laps + s/L (0 before the first update).
    pub fn progress(&self) -> f64 {
        match self.last_s {
            Some(s) => self.laps as f64 + s / self.length,
            None => 0.0,
        }
    }

    /// Distance driven since the first update, metres (negative if the car
    /// went backwards).
    pub fn distance(&self) -> f64 {
        match self.last_s {
            Some(_) => (self.progress() - self.start_progress) * self.length,
            None => 0.0,
        }
    }

    /// The last s fed in.
    pub fn s(&self) -> Option<f64> {
        self.last_s
    }

    /// Track length the counter was made for.
    pub fn length(&self) -> f64 {
        self.length
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timed_laps_ignore_a_start_just_behind_the_line() {
        let mut c = LapCounter::new(10.0);
        let mut laps = 0;
        // From s = 10 - 1e-9, 0.5 m steps for 25 m: the first crossing is no lap.
        assert!(!c.update_timed(10.0 - 1e-9));
        for k in 1..=50 {
            laps += usize::from(c.update_timed((0.5 * k as f64) % 10.0));
        }
        assert_eq!(laps, 2);
    }

    #[test]
    fn counts_forward_crossings_once() {
        let mut c = LapCounter::new(10.0);
        assert_eq!(c.progress(), 0.0);
        let mut events = Vec::new();
        // Three laps in 0.5 m steps starting at s = 9.
        for k in 0..60 {
            let s = (9.0 + 0.5 * k as f64) % 10.0;
            if let Some(lap) = c.update(s) {
                events.push((lap, k));
            }
        }
        // Crossings at k = 2 (s 9.0 -> 9.5 -> 0.0), 22 and 42.
        assert_eq!(events, vec![(1, 2), (2, 22), (3, 42)]);
        assert_eq!(c.laps(), 3);
        assert_eq!(c.completed_laps(), 3);
        // Last s = (9 + 29.5) % 10 = 8.5: progress 3.85, 29.5 m driven.
        assert!((c.progress() - 3.85).abs() < 1e-12);
        assert!((c.distance() - 29.5).abs() < 1e-9);
    }

    #[test]
    fn jitter_across_the_line_counts_one_lap() {
        let mut c = LapCounter::new(10.0);
        let mut events = 0;
        for s in [9.8, 9.9, 9.99, 0.01, 9.995, 0.02, 9.999, 0.005, 0.1, 0.2] {
            if c.update(s).is_some() {
                events += 1;
            }
        }
        assert_eq!(events, 1);
        assert_eq!(c.laps(), 1);
        assert!((c.progress() - 1.02).abs() < 1e-12);
    }

    #[test]
    fn backing_across_the_line_takes_the_lap_back() {
        let mut c = LapCounter::new(10.0);
        c.update(9.9);
        assert_eq!(c.update(0.1), Some(1));
        // Back over the line: laps falls, progress stays continuous.
        assert_eq!(c.update(9.8), None);
        assert_eq!(c.laps(), 0);
        assert_eq!(c.completed_laps(), 1);
        assert!((c.progress() - 0.98).abs() < 1e-12);
        // Forward again: lap 1 was already reported.
        assert_eq!(c.update(0.3), None);
        assert_eq!(c.laps(), 1);
        // Starting backwards from s = 0.1 makes progress negative.
        let mut b = LapCounter::new(10.0);
        b.update(0.1);
        b.update(9.9);
        assert_eq!(b.laps(), -1);
        assert!((b.distance() + 0.2).abs() < 1e-9);
        // s outside [0, L) is wrapped.
        let mut w = LapCounter::new(10.0);
        w.update(-0.5);
        assert_eq!(w.s(), Some(9.5));
    }
}
