//! `vpu run --record-video FILE.avi`: the annotated frames as an MJPEG AVI at the source's
//! frame rate: the rate the source states (a camera's or a file's `CAP_PROP_FPS`, a
//! configured frame interval), or where it states none (the synthetic source) the median
//! interval of the first frames' times, measured before the file is opened (those frames
//! are held until then).

use anyhow::{Result, bail};
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::videoio;
use std::path::PathBuf;

/// Frames whose intervals measure the rate of a source that states none.
const MEASURE_FRAMES: usize = 5;

/// The rate of a file whose rate could not be measured (a single frame).
const FALLBACK_FPS: f64 = 100.0;

/// The annotated video being written.
pub struct AnnotatedVideo {
    path: PathBuf,
    fps: Option<f64>,
    writer: Option<videoio::VideoWriter>,
    /// Frames held, with their times (s), while the rate is measured.
    held: Vec<(Mat, f64)>,
}

impl AnnotatedVideo {
    /// A video to `path` at `source_fps` (measured from the frames' times when `None`).
    pub fn new(path: PathBuf, source_fps: Option<f64>) -> Self {
        Self {
            path,
            fps: source_fps.filter(|f| f.is_finite() && *f > 0.0),
            writer: None,
            held: Vec::new(),
        }
    }

    /// Adds a frame taken at `t` s (on any clock that does not step back).
    pub fn write(&mut self, frame: &Mat, t: f64) -> Result<()> {
        if self.writer.is_none() && self.fps.is_none() {
            self.held.push((frame.try_clone()?, t));
            if self.held.len() < MEASURE_FRAMES {
                return Ok(());
            }
            self.fps = Some(self.measured_fps());
            return self.flush_held();
        }
        if self.writer.is_none() {
            self.open(frame)?;
        }
        if let Some(w) = self.writer.as_mut() {
            w.write(frame)?;
        }
        Ok(())
    }

    /// Writes what is held and closes the file; the rate it was written at (none: no
    /// frame came).
    pub fn finish(mut self) -> Result<Option<f64>> {
        if self.writer.is_none() && !self.held.is_empty() {
            self.fps = Some(self.measured_fps());
            self.flush_held()?;
        }
        if let Some(mut w) = self.writer.take() {
            w.release()?;
            return Ok(self.fps);
        }
        Ok(None)
    }

    /// The median interval of the held frames as a rate (ms resolution of the rate).
    fn measured_fps(&self) -> f64 {
        let mut dts: Vec<f64> = self
            .held
            .windows(2)
            .map(|w| w[1].1 - w[0].1)
            .filter(|dt| dt.is_finite() && *dt > 0.0)
            .collect();
        if dts.is_empty() {
            return FALLBACK_FPS;
        }
        dts.sort_by(f64::total_cmp);
        let dt = dts[dts.len() / 2];
        ((1.0 / dt) * 1e3).round() / 1e3
    }

    fn flush_held(&mut self) -> Result<()> {
        let held = std::mem::take(&mut self.held);
        for (f, _) in &held {
            if self.writer.is_none() {
                self.open(f)?;
            }
            if let Some(w) = self.writer.as_mut() {
                w.write(f)?;
            }
        }
        Ok(())
    }

    fn open(&mut self, frame: &Mat) -> Result<()> {
        let fps = self.fps.unwrap_or(FALLBACK_FPS);
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?;
        let w = videoio::VideoWriter::new(
            self.path.as_os_str(),
            fourcc,
            fps,
            Size::new(frame.cols(), frame.rows()),
            true,
        )?;
        if !w.is_opened()? {
            bail!(
                "--record-video {}: cannot write this video file",
                self.path.display()
            );
        }
        tracing::info!("--record-video {}: {fps} frames/s", self.path.display());
        self.writer = Some(w);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Scalar;

    fn frame(k: usize) -> Mat {
        Mat::new_rows_cols_with_default(48, 64, opencv::core::CV_8UC3, Scalar::all(k as f64))
            .expect("mat")
    }

    /// (fps, frame count) of a written file, as OpenCV reads it back.
    fn read_back(path: &std::path::Path) -> (f64, f64) {
        let cap =
            videoio::VideoCapture::from_file(path.as_os_str(), videoio::CAP_ANY).expect("open");
        (
            cap.get(videoio::CAP_PROP_FPS).expect("fps"),
            cap.get(videoio::CAP_PROP_FRAME_COUNT).expect("count"),
        )
    }

    #[test]
    fn written_at_the_stated_or_the_measured_rate() {
        let dir = std::env::temp_dir().join(format!("racecars-vpu-video-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        // A source that states 25 frames/s.
        let p = dir.join("stated.avi");
        let mut v = AnnotatedVideo::new(p.clone(), Some(25.0));
        for k in 0..3 {
            v.write(&frame(k), k as f64 * 0.1).expect("write");
        }
        assert_eq!(v.finish().expect("finish"), Some(25.0));
        let (fps, n) = read_back(&p);
        assert!((fps - 25.0).abs() < 1e-6 && n == 3.0, "{fps} {n}");
        // A source that states none, 50 frames/s with one frame missing (a skipped Truth):
        // the median interval.
        let p = dir.join("measured.avi");
        let mut v = AnnotatedVideo::new(p.clone(), None);
        for (k, t) in [0.0, 0.02, 0.04, 0.08, 0.10, 0.12, 0.14].iter().enumerate() {
            v.write(&frame(k), *t).expect("write");
        }
        assert_eq!(v.finish().expect("finish"), Some(50.0));
        let (fps, n) = read_back(&p);
        assert!((fps - 50.0).abs() < 1e-6 && n == 7.0, "{fps} {n}");
        // Fewer frames than the measurement takes: measured from those, all written.
        let p = dir.join("short.avi");
        let mut v = AnnotatedVideo::new(p.clone(), None);
        for k in 0..3 {
            v.write(&frame(k), k as f64 * 0.04).expect("write");
        }
        assert_eq!(v.finish().expect("finish"), Some(25.0));
        assert_eq!(read_back(&p).1, 3.0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
