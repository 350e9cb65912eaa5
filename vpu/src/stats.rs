//! Per-frame phase times (Figure 1.8's split) as histograms, and their report.

use racecars_control::{Histogram, Percentiles};
use racecars_vision::tracker::TrackerPhases;
use serde::Serialize;

/// The phases of one frame, s.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct FramePhases {
    /// Waiting for and reading the frame (synthetic: receiving Truth and rendering).
    pub acquire_s: f64,
    /// Resize and colour conversion.
    pub convert_s: f64,
    /// inRange, track mask, morphology.
    pub threshold_s: f64,
    /// Contours, rectangles, moments, mapping.
    pub contours_s: f64,
    /// Heading disambiguation and Kalman filters.
    pub filter_s: f64,
    /// Encoding and sending the StateEstimate.
    pub send_s: f64,
}

impl FramePhases {
    /// From the tracker's phases plus the service's own.
    pub fn new(acquire_s: f64, t: &TrackerPhases, send_s: f64) -> Self {
        Self {
            acquire_s,
            convert_s: t.detect.convert_s,
            threshold_s: t.detect.threshold_s,
            contours_s: t.detect.contours_s,
            filter_s: t.filter_s,
            send_s,
        }
    }

    /// Processing time: everything but acquisition.
    pub fn processing_s(&self) -> f64 {
        self.convert_s + self.threshold_s + self.contours_s + self.filter_s + self.send_s
    }
}

/// Histograms per phase.
#[derive(Debug, Clone, Default)]
pub struct PhaseStats {
    acquire: Histogram,
    convert: Histogram,
    threshold: Histogram,
    contours: Histogram,
    filter: Histogram,
    send: Histogram,
    processing: Histogram,
}

/// Median, p99 and max per phase, ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PhaseReport {
    /// Waiting for and reading the frame.
    pub acquire: Percentiles,
    /// Colour conversion.
    pub convert: Percentiles,
    /// Threshold and morphology.
    pub threshold: Percentiles,
    /// Contours.
    pub contours: Percentiles,
    /// Filters.
    pub filter: Percentiles,
    /// Sending.
    pub send: Percentiles,
    /// All but acquisition.
    pub processing: Percentiles,
}

impl PhaseStats {
    /// Records one frame.
    pub fn record(&mut self, p: &FramePhases) {
        self.acquire.record(p.acquire_s);
        self.convert.record(p.convert_s);
        self.threshold.record(p.threshold_s);
        self.contours.record(p.contours_s);
        self.filter.record(p.filter_s);
        self.send.record(p.send_s);
        self.processing.record(p.processing_s());
    }

    /// The report.
    pub fn report(&self) -> PhaseReport {
        PhaseReport {
            acquire: (&self.acquire).into(),
            convert: (&self.convert).into(),
            threshold: (&self.threshold).into(),
            contours: (&self.contours).into(),
            filter: (&self.filter).into(),
            send: (&self.send).into(),
            processing: (&self.processing).into(),
        }
    }
}

impl PhaseReport {
    /// The readable table.
    pub fn table(&self) -> String {
        let mut s = String::from("  phase        median ms    p99 ms    max ms\n");
        for (name, p) in [
            ("acquire", self.acquire),
            ("convert", self.convert),
            ("threshold", self.threshold),
            ("contours", self.contours),
            ("filter", self.filter),
            ("send", self.send),
            ("processing", self.processing),
        ] {
            s.push_str(&format!(
                "  {name:<11} {:>10.3} {:>9.3} {:>9.3}\n",
                p.median, p.p99, p.max
            ));
        }
        s
    }
}
