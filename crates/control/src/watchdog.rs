//! The watchdog: the car is stopped when its state is stale or lost.
//!
//! An estimate is fresh for `stale_after` seconds after it was *received* (on the VCU's own
//! clock: the VPU's clock may be another machine's). A `Lost` or `Suspect` status from the VPU
//! stops the car at once, whatever its age (`Suspect`: the VPU doubts that what it sees is the
//! car, so driving on it could drive the real car blind). While stopped, the command is D = 0
//! with the steering held; control resumes with the next fresh estimate that is neither.

use racecars_protocol::TrackingStatus;

/// Why the car may or may not be driven now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// A fresh estimate is at hand.
    Ok,
    /// No estimate has arrived yet.
    NoEstimate,
    /// The newest estimate is older than `stale_after`; its age, s.
    Stale(f64),
    /// The VPU says the car is lost.
    Lost,
    /// The VPU doubts that what it reports is the car (a still target of low confidence).
    Suspect,
}

impl Health {
    /// Whether the controller may drive.
    pub fn may_drive(self) -> bool {
        matches!(self, Health::Ok)
    }

    /// A short name for logs and reports.
    pub fn name(self) -> &'static str {
        match self {
            Health::Ok => "ok",
            Health::NoEstimate => "no-estimate",
            Health::Stale(_) => "stale",
            Health::Lost => "lost",
            Health::Suspect => "suspect",
        }
    }
}

/// Tracks the freshness of the estimates.
#[derive(Debug, Clone)]
pub struct Watchdog {
    stale_after: f64,
    last_rx: Option<f64>,
    lost: bool,
    suspect: bool,
    stops: u64,
    stopped: bool,
}

impl Watchdog {
    /// A watchdog that calls an estimate stale `stale_after` seconds after its arrival.
    pub fn new(stale_after: f64) -> Self {
        Watchdog {
            stale_after,
            last_rx: None,
            lost: false,
            suspect: false,
            stops: 0,
            stopped: true,
        }
    }

    /// An estimate with `status` arrived at `rx_time` (VCU clock, s).
    pub fn on_estimate(&mut self, rx_time: f64, status: TrackingStatus) {
        self.last_rx = Some(rx_time);
        self.lost = matches!(status, TrackingStatus::Lost);
        self.suspect = matches!(status, TrackingStatus::Suspect);
    }

    /// The health at `now`; counts the transitions from driving to stopped.
    pub fn check(&mut self, now: f64) -> Health {
        let h = match self.last_rx {
            None => Health::NoEstimate,
            Some(_) if self.lost => Health::Lost,
            Some(_) if self.suspect => Health::Suspect,
            Some(t) if now - t > self.stale_after => Health::Stale(now - t),
            Some(_) => Health::Ok,
        };
        let stopped = !h.may_drive();
        if stopped && !self.stopped {
            self.stops += 1;
        }
        self.stopped = stopped;
        h
    }

    /// How often the watchdog has stopped a driving car.
    pub fn stops(&self) -> u64 {
        self.stops
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_lost_and_resume() {
        let mut w = Watchdog::new(0.1);
        assert_eq!(w.check(0.0), Health::NoEstimate);
        w.on_estimate(0.0, TrackingStatus::Tracking);
        assert_eq!(w.check(0.05), Health::Ok);
        assert_eq!(
            w.check(0.1),
            Health::Ok,
            "exactly stale_after is still fresh"
        );
        assert!(matches!(w.check(0.11), Health::Stale(a) if (a - 0.11).abs() < 1e-12));
        assert_eq!(w.stops(), 1);
        w.on_estimate(0.2, TrackingStatus::Coasting(2));
        assert_eq!(w.check(0.2), Health::Ok, "coasting estimates still drive");
        w.on_estimate(0.21, TrackingStatus::Lost);
        assert_eq!(w.check(0.21), Health::Lost, "lost stops at once");
        assert_eq!(w.stops(), 2);
        w.on_estimate(0.3, TrackingStatus::Tracking);
        assert!(w.check(0.3).may_drive());
        w.on_estimate(0.31, TrackingStatus::Suspect);
        assert_eq!(w.check(0.31), Health::Suspect, "suspect stops at once");
        assert_eq!(w.stops(), 3);
        w.on_estimate(0.32, TrackingStatus::Tracking);
        assert!(w.check(0.32).may_drive(), "and drives again when trusted");
    }
}
