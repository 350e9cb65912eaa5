//! The targets' health as the service reports it: a warning in the log when a target is not
//! found (with the reason), turns Suspect, or is switched to a rival (the tracker's rules:
//! `racecars_vision::tracker`), and a per-target line in the summary that names them.
//!
//! The warnings' texts are made when a target's health changes (a rare event), the only
//! allocation this adds to the frame loop.

use racecars_vision::detect::{Role, TargetConfig};
use racecars_vision::tracker::{NOT_FOUND_AFTER_S, Tracker};
use serde::Serialize;

/// Distinct warnings kept per target for the summary.
const MAX_WARNINGS: usize = 16;

/// One target's lines of the summary.
#[derive(Debug, Clone, Serialize)]
pub struct TargetSummary {
    /// The target's name.
    pub name: String,
    /// `car` or `obstacle`.
    pub role: &'static str,
    /// Frames it was measured in.
    pub found_frames: u64,
    /// Frames it was tracked as Suspect.
    pub suspect_frames: u64,
    /// Switches to a rival candidate.
    pub switches: u64,
    /// Median confidence over the frames it was tracked (`None`: never tracked).
    pub confidence_median: Option<f64>,
    /// Why it is not found at the end of the run (`None`: it is, or was seen within
    /// the last second).
    pub not_found: Option<String>,
    /// The reason's code (`no_colour`, `none_of_size`, `only_cut_by_mask`, `only_excluded`,
    /// `only_beyond_border`).
    pub not_found_code: Option<&'static str>,
    /// The warnings logged for it, first of each kind.
    pub warnings: Vec<String>,
    #[serde(skip)]
    kinds: Vec<&'static str>,
}

struct Watch {
    summary: TargetSummary,
    /// Confidence histogram, 0.01 wide bins, for the median without storing frames.
    histogram: [u64; 101],
    last_code: Option<&'static str>,
    was_suspect: bool,
    switches: u64,
}

/// Watches every target's health frame by frame.
pub struct HealthWatch {
    targets: Vec<Watch>,
}

impl HealthWatch {
    /// A watch over `targets` (in the tracker's order).
    pub fn new(targets: &[TargetConfig]) -> Self {
        Self {
            targets: targets
                .iter()
                .map(|t| Watch {
                    summary: TargetSummary {
                        name: t.name.clone(),
                        role: match t.role {
                            Role::Car => "car",
                            Role::Obstacle => "obstacle",
                        },
                        found_frames: 0,
                        suspect_frames: 0,
                        switches: 0,
                        confidence_median: None,
                        not_found: None,
                        not_found_code: None,
                        warnings: Vec::new(),
                        kinds: Vec::new(),
                    },
                    histogram: [0; 101],
                    last_code: None,
                    was_suspect: false,
                    switches: 0,
                })
                .collect(),
        }
    }

    /// After a frame: counts, and a warning for each change of health (frame `frame`).
    pub fn on_frame(&mut self, tr: &Tracker, frame: u64) {
        for (i, w) in self.targets.iter_mut().enumerate() {
            let h = tr.health(i);
            let found = tr.results().get(i).is_some_and(|r| r.detection.is_some());
            if found {
                w.summary.found_frames += 1;
            }
            if h.confidence > 0.0 {
                w.histogram[(h.confidence * 100.0).round().clamp(0.0, 100.0) as usize] += 1;
            }
            if h.suspect {
                w.summary.suspect_frames += 1;
            }
            let code = h.not_found.map(|n| n.code());
            if code != w.last_code {
                if let Some(n) = h.not_found {
                    let name = &w.summary.name;
                    let text = format!(
                        "target `{name}` not found for {:.1} s (>= {NOT_FOUND_AFTER_S} s): {n}",
                        h.unseen_for_s
                    );
                    warn(&mut w.summary, n.code(), frame, text);
                }
                w.last_code = code;
            }
            w.summary.not_found = h.not_found.map(|n| n.to_string());
            w.summary.not_found_code = code;
            if h.suspect && !w.was_suspect {
                let name = &w.summary.name;
                let text = format!(
                    "target `{name}` is suspect: confidence {:.2}, still for {:.1} s (a still \
                     object of its colour and size, not the car?); sent as Suspect, the VCU \
                     does not drive on it",
                    h.confidence, h.still_for_s
                );
                warn(&mut w.summary, "suspect", frame, text);
            }
            w.was_suspect = h.suspect;
            if h.switches > w.switches {
                if let Some((from, to, _)) = h.last_switch {
                    let name = &w.summary.name;
                    let text = format!(
                        "target `{name}`: switched from ({:.3}, {:.3}) to ({:.3}, {:.3}) m: the \
                         locked target stood still while this candidate moved",
                        from[0], from[1], to[0], to[1]
                    );
                    warn(&mut w.summary, "switch", frame, text);
                }
                w.switches = h.switches;
            }
            w.summary.switches = h.switches;
        }
    }

    /// The summary's lines, one per target.
    pub fn summary(&self) -> Vec<TargetSummary> {
        self.targets
            .iter()
            .map(|w| {
                let mut s = w.summary.clone();
                let n: u64 = w.histogram.iter().sum();
                if n > 0 {
                    let mut acc = 0;
                    for (k, c) in w.histogram.iter().enumerate() {
                        acc += c;
                        if 2 * acc >= n {
                            s.confidence_median = Some(k as f64 / 100.0);
                            break;
                        }
                    }
                }
                s
            })
            .collect()
    }
}

/// Logs a warning and keeps the first of its kind for the summary.
fn warn(s: &mut TargetSummary, kind: &'static str, frame: u64, text: String) {
    tracing::warn!("frame {frame}: {text}");
    if s.kinds.len() < MAX_WARNINGS && !s.kinds.contains(&kind) {
        s.kinds.push(kind);
        s.warnings.push(text);
    }
}
