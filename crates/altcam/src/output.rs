//! Writing a rendered run to a directory.

use opencv::core::{Size, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use opencv::videoio;
use racecars_track::Track;
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::render::{AltCam, ColourStats, Distractor, bgr_to_hsv, colour_stats, hsv_under_mask};
use crate::scene::SceneConfig;
use crate::{AltCamError, PerspectiveCamera};

/// The car's true appearance (`car.toml`).
#[derive(Debug, Clone, Serialize)]
pub struct CarTruth {
    /// Paint, BGR.
    pub colour_bgr: [u8; 3],
    /// Paint in OpenCV HSV (H 0-180).
    pub colour_hsv: [u8; 3],
    /// Body length, metres.
    pub length_m: f64,
    /// Body width, metres (without the wheels).
    pub width_m: f64,
    /// Height of the top face, metres.
    pub roof_height_m: f64,
    /// Top face's length and width in the first frame, pixels.
    pub apparent_size_px: [f64; 2],
    /// The paint on the top face as seen in the frames (sampled frames).
    pub seen: ColourStats,
}

/// What [`render_to_dir`] wrote.
#[derive(Debug, Clone, Serialize)]
pub struct RenderSummary {
    /// The output directory.
    pub out: PathBuf,
    /// Frames rendered.
    pub frames: usize,
    /// Frame rate, frames per second.
    pub fps: f64,
    /// Lap time of the scripted drive, seconds.
    pub lap_time_s: f64,
    /// Length of the driven line, metres.
    pub lap_length_m: f64,
    /// Image size, pixels.
    pub image_size: [u32; 2],
    /// Markers in `markers.toml`.
    pub markers: usize,
    /// Objects of the car's colour.
    pub distractors: usize,
    /// Total size of the JPEG frames, bytes.
    pub jpeg_bytes: u64,
    /// The car.
    pub car: CarTruth,
    /// The camera.
    pub camera: PerspectiveCamera,
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> AltCamError {
    AltCamError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn write_text(path: &Path, text: &str) -> Result<(), AltCamError> {
    std::fs::write(path, text).map_err(|e| io_err(path, e))
}

#[derive(Serialize)]
struct Objects<'a> {
    distractors: &'a [Distractor],
}

/// Renders `frames` frames (default: the scene's laps) into `out`:
/// `frames/frame_NNNNN.jpg` and/or `video.avi`, `truth.csv`, `markers.png`, `markers.toml`,
/// `car.toml`, `camera.toml`, `objects.toml` and `scene.toml` (the scene as used).
pub fn render_to_dir(
    scene: &SceneConfig,
    track: &Track,
    out: &Path,
    frames: Option<usize>,
) -> Result<RenderSummary, AltCamError> {
    let cam = AltCam::new(scene, track)?;
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let frames_dir = out.join("frames");
    if scene.write_frames {
        std::fs::create_dir_all(&frames_dir).map_err(|e| io_err(&frames_dir, e))?;
    }
    let n = frames.unwrap_or_else(|| cam.default_frame_count());

    let markers_png = out.join("markers.png");
    let img = cam.render_markers()?;
    if !imgcodecs::imwrite(markers_png.as_os_str(), &img, &Vector::<i32>::new())? {
        return Err(io_err(&markers_png, "imwrite failed"));
    }
    write_text(&out.join("markers.toml"), &cam.markers_toml())?;

    let (w, h) = (cam.camera().width(), cam.camera().height());
    let mut avi = if scene.write_avi {
        let path = out.join("video.avi");
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?;
        let writer = videoio::VideoWriter::new_with_backend(
            path.as_os_str(),
            videoio::CAP_OPENCV_MJPEG,
            fourcc,
            scene.fps,
            Size::new(w as i32, h as i32),
            true,
        )?;
        if !writer.is_opened()? {
            return Err(io_err(&path, "VideoWriter did not open (MJPEG)"));
        }
        Some(writer)
    } else {
        None
    };

    let truth_path = out.join("truth.csv");
    let file = std::fs::File::create(&truth_path).map_err(|e| io_err(&truth_path, e))?;
    let mut truth = std::io::BufWriter::new(file);
    writeln!(truth, "frame,t_s,x,y,yaw").map_err(|e| io_err(&truth_path, e))?;
    let sample_every = (n / 20).max(1);
    let mut hsv = Vec::new();
    let mut jpeg_bytes = 0u64;
    for k in 0..n {
        let f = cam.render_frame(k)?;
        if scene.write_frames {
            let p = frames_dir.join(format!("frame_{k:05}.jpg"));
            std::fs::write(&p, &f.jpeg).map_err(|e| io_err(&p, e))?;
        }
        jpeg_bytes += f.jpeg.len() as u64;
        if let Some(wr) = avi.as_mut() {
            wr.write(&f.image)?;
        }
        writeln!(
            truth,
            "{},{:.6},{:.6},{:.6},{:.6}",
            k, f.t_s, f.pose.x, f.pose.y, f.pose.yaw
        )
        .map_err(|e| io_err(&truth_path, e))?;
        if k % sample_every == 0 {
            let mask = cam.paint_mask(k)?;
            hsv.extend(hsv_under_mask(&f.image, &mask)?);
        }
    }
    truth.flush().map_err(|e| io_err(&truth_path, e))?;
    if let Some(mut wr) = avi {
        wr.release()?;
    }

    let c = &scene.car;
    let car = CarTruth {
        colour_bgr: c.colour_bgr,
        colour_hsv: bgr_to_hsv(c.colour_bgr)?,
        length_m: c.length_m,
        width_m: c.width_m,
        roof_height_m: c.roof_height_m,
        apparent_size_px: cam.apparent_size_px(0).unwrap_or([f64::NAN; 2]),
        seen: colour_stats(&hsv),
    };
    let car_text = format!(
        "# The car's truth: paint (BGR and OpenCV HSV), size, and the paint as seen on the top face\n\
         # in {} sampled frames (after lighting, noise and JPEG).\n{}",
        n.div_ceil(sample_every),
        toml::to_string(&car).map_err(|e| io_err(&out.join("car.toml"), e))?
    );
    write_text(&out.join("car.toml"), &car_text)?;
    write_text(
        &out.join("camera.toml"),
        &toml::to_string(cam.camera()).map_err(|e| io_err(&out.join("camera.toml"), e))?,
    )?;
    write_text(
        &out.join("objects.toml"),
        &toml::to_string(&Objects {
            distractors: cam.distractors(),
        })
        .map_err(|e| io_err(&out.join("objects.toml"), e))?,
    )?;
    write_text(
        &out.join("scene.toml"),
        &toml::to_string(scene).map_err(|e| io_err(&out.join("scene.toml"), e))?,
    )?;
    Ok(RenderSummary {
        out: out.to_owned(),
        frames: n,
        fps: scene.fps,
        lap_time_s: cam.trajectory().lap_time(),
        lap_length_m: cam.trajectory().lap_length(),
        image_size: [w, h],
        markers: cam.markers().len(),
        distractors: cam.distractors().len(),
        jpeg_bytes,
        car,
        camera: cam.camera().clone(),
    })
}
