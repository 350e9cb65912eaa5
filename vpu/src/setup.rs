//! What `run` and `eval` both build from a config: the track, the calibration, the tracker.

use anyhow::{Context, Result};
use racecars_track::Track;
use racecars_vision::calibration::Calibration;
use racecars_vision::markers::calibrate_synthetic;
use racecars_vision::synthetic::SyntheticCamera;
use racecars_vision::tracker::Tracker;
use std::path::Path;

use crate::config::VpuConfig;

/// Loads a track file, logging its warnings.
pub fn load_track(path: &Path) -> Result<Track> {
    let racecars_track::LoadedTrack { track, warnings } =
        racecars_track::from_file(path).with_context(|| format!("track {}", path.display()))?;
    for w in &warnings {
        tracing::warn!("{}: {w}", path.display());
    }
    Ok(track)
}

/// The calibration: the configured file, or for the synthetic camera without one, its own
/// calibration from a rendered marker image (3 px hint errors, as a hand would click).
pub fn calibration(
    cfg: &VpuConfig,
    synthetic: Option<&SyntheticCamera>,
    track: &Track,
) -> Result<Calibration> {
    match (&cfg.calibration, synthetic) {
        (Some(p), _) => Ok(Calibration::from_file(p)?),
        (None, Some(cam)) => {
            let c =
                calibrate_synthetic(cam, track, 3.0).context("calibrating the synthetic camera")?;
            let r = c.calibration.report();
            tracing::info!(
                "synthetic calibration: {} of {} markers found, rms {:.2} mm, max {:.2} mm, k1 {:.4}",
                c.found,
                c.markers,
                r.rms * 1e3,
                r.max * 1e3,
                c.calibration.distortion.map_or(0.0, |d| d.k1)
            );
            Ok(c.calibration)
        }
        (None, None) => anyhow::bail!("key `calibration` is required for this source"),
    }
}

/// The tracker for `width` x `height` frames.
pub fn tracker(
    cfg: &VpuConfig,
    calibration: Calibration,
    track: Track,
    width: u32,
    height: u32,
) -> Result<Tracker> {
    Tracker::new(
        cfg.pipeline,
        cfg.kalman,
        cfg.targets.clone(),
        calibration,
        track,
        width,
        height,
    )
    .context("building the pipeline")
}
