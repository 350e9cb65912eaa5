//! The scene file: every key optional, unknown keys are errors. See the crate README for the
//! table of keys; the defaults are the `Default` impls below.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::AltCamError;

/// Everything `altcam` renders, read from a TOML scene file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Seed of every random choice (placements, textures, noise).
    pub seed: u64,
    /// Frame rate, frames per second.
    pub fps: f64,
    /// Laps to drive when the number of frames is not given.
    pub laps: f64,
    /// JPEG quality of every frame (OpenCV scale 0-100).
    pub jpeg_quality: i32,
    /// Write `frames/frame_NNNNN.jpg`.
    pub write_frames: bool,
    /// Write `video.avi` (MJPEG, OpenCV's own encoder).
    pub write_avi: bool,
    /// The camera.
    pub camera: CameraConfig,
    /// The table under the track.
    pub table: TableConfig,
    /// How the track is painted.
    pub track_style: TrackStyle,
    /// The car and its trajectory.
    pub car: CarConfig,
    /// Lighting and sensor artefacts.
    pub lighting: LightingConfig,
    /// Objects of the car's colour.
    pub distractors: DistractorConfig,
    /// Calibration markers.
    pub markers: MarkerConfig,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            seed: 43,
            fps: 100.0,
            laps: 1.0,
            jpeg_quality: 75,
            write_frames: true,
            write_avi: false,
            camera: CameraConfig::default(),
            table: TableConfig::default(),
            track_style: TrackStyle::default(),
            car: CarConfig::default(),
            lighting: LightingConfig::default(),
            distractors: DistractorConfig::default(),
            markers: MarkerConfig::default(),
        }
    }
}

/// The pinhole camera with a division-model lens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length, pixels; unset: the track and `margin_m` fill the view.
    pub focal_px: Option<f64>,
    /// Principal point, pixels; unset: the image centre moved by `principal_offset_px`.
    pub principal: Option<[f64; 2]>,
    /// Offset of the default principal point from the image centre (a real sensor's).
    pub principal_offset_px: [f64; 2],
    /// Camera centre in track metres (z up); unset: `height_m` above the track's middle,
    /// moved back so that the tilted optical axis meets the table at the track's middle.
    pub position_m: Option<[f64; 3]>,
    /// Camera height when `position_m` is unset, metres.
    pub height_m: f64,
    /// Free table around the track's borders when `focal_px` is unset, metres.
    pub margin_m: f64,
    /// Rotation of the image x axis from the track x axis, about the vertical, degrees.
    pub yaw_deg: f64,
    /// Optical axis from straight down, toward the image top, degrees.
    pub tilt_deg: f64,
    /// Rotation about the optical axis, degrees.
    pub roll_deg: f64,
    /// Division-model lens coefficient on normalised coordinates (negative: barrel):
    /// `x_ideal = x_seen / (1 + lambda |x_seen|^2)`.
    pub distortion_lambda: f64,
    /// Gaussian blur of the optics (point spread), sigma in pixels (0: none).
    pub optics_blur_px: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 1280,
            height: 1024,
            focal_px: None,
            principal: None,
            principal_offset_px: [6.0, -4.0],
            position_m: None,
            height_m: 2.2,
            margin_m: 0.15,
            yaw_deg: 1.5,
            tilt_deg: 4.0,
            roll_deg: 0.6,
            distortion_lambda: -0.06,
            optics_blur_px: 0.6,
        }
    }
}

/// The table: a coloured, textured surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableConfig {
    /// Mean colour, BGR.
    pub colour_bgr: [u8; 3],
    /// Amplitude of the blotchy low-frequency texture, grey levels.
    pub blotch_amplitude: f64,
    /// Amplitude of the grain (streaks along the table's x axis), grey levels.
    pub grain_amplitude: f64,
    /// Amplitude of the fine speckle, grey levels.
    pub speckle_amplitude: f64,
    /// Resolution of the texture map the camera looks at, millimetres per texel.
    pub mm_per_texel: f64,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            colour_bgr: [112, 132, 146],
            blotch_amplitude: 12.0,
            grain_amplitude: 7.0,
            speckle_amplitude: 10.0,
            mm_per_texel: 1.5,
        }
    }
}

/// The track's paint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackStyle {
    /// Asphalt colour, BGR.
    pub asphalt_bgr: [u8; 3],
    /// Asphalt speckle amplitude, grey levels.
    pub asphalt_speckle: f64,
    /// Border line colour, BGR.
    pub line_bgr: [u8; 3],
    /// Border line width (painted inside the border), metres.
    pub line_width_m: f64,
    /// A white start/finish line across the track at s = 0.
    pub start_line: bool,
}

impl Default for TrackStyle {
    fn default() -> Self {
        Self {
            asphalt_bgr: [54, 55, 58],
            asphalt_speckle: 9.0,
            line_bgr: [232, 236, 238],
            line_width_m: 0.012,
            start_line: true,
        }
    }
}

/// The car's body and its scripted drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CarConfig {
    /// Paint colour, BGR.
    pub colour_bgr: [u8; 3],
    /// Body length, metres.
    pub length_m: f64,
    /// Body width, metres (the wheels stick out a little further).
    pub width_m: f64,
    /// Height of the body's top face, metres.
    pub roof_height_m: f64,
    /// Radius of the rounded nose corners, metres.
    pub nose_radius_m: f64,
    /// A white stripe along the bonnet and the rear deck.
    pub stripe: bool,
    /// Lateral offset of the driven line from the centre line (positive right), metres.
    pub lateral_offset_m: f64,
    /// Arc length of the start, metres.
    pub start_s_m: f64,
    /// Top speed, m/s.
    pub max_speed_mps: f64,
    /// Lateral acceleration limit (sets the speed in the bends), m/s^2.
    pub lateral_accel_mps2: f64,
    /// Longitudinal acceleration and braking limit, m/s^2.
    pub longitudinal_accel_mps2: f64,
    /// Slip angle at the lateral limit, degrees (the nose points into the bend).
    pub max_slip_deg: f64,
}

impl Default for CarConfig {
    fn default() -> Self {
        Self {
            colour_bgr: [30, 90, 215],
            length_m: 0.10,
            width_m: 0.05,
            roof_height_m: 0.03,
            nose_radius_m: 0.017,
            stripe: true,
            lateral_offset_m: 0.03,
            start_s_m: 0.5,
            max_speed_mps: 1.6,
            lateral_accel_mps2: 2.5,
            longitudinal_accel_mps2: 2.5,
            max_slip_deg: 4.0,
        }
    }
}

/// Light and sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LightingConfig {
    /// Overall gain (exposure and analogue gain).
    pub exposure_gain: f64,
    /// Brightness falls to 1 - vignetting in the image corners (cos^4 of the ray angle).
    pub vignetting: f64,
    /// Brightness ramp across the table: 1 -+ gradient at its two ends.
    pub gradient: f64,
    /// Direction of the ramp's brightening on the table, degrees from the track x axis.
    pub gradient_direction_deg: f64,
    /// Colour temperature of the light, kelvin; the camera is white-balanced for 6500 K.
    pub colour_temperature_k: f64,
    /// A soft shadow band across the table and track.
    pub shadow: bool,
    /// Darkening inside the band (0: none, 1: black).
    pub shadow_strength: f64,
    /// Width of the band's core, metres.
    pub shadow_width_m: f64,
    /// Width of the band's soft edges, metres.
    pub shadow_softness_m: f64,
    /// A point on the band's middle line, track metres; unset: the track point at 30 %
    /// of the lap after the start.
    pub shadow_point_m: Option<[f64; 2]>,
    /// Direction of the band, degrees from the track x axis.
    pub shadow_angle_deg: f64,
    /// Read noise, grey levels (sigma).
    pub read_noise: f64,
    /// Shot noise: variance per grey level of signal.
    pub shot_noise: f64,
    /// Exposure time: the car moves during it (motion blur), seconds.
    pub exposure_s: f64,
    /// Sub-frame renders averaged over the exposure.
    pub subframes: u32,
    /// A soft contact shadow under the car and the still object.
    pub car_shadow: bool,
}

impl Default for LightingConfig {
    fn default() -> Self {
        Self {
            exposure_gain: 1.0,
            vignetting: 0.3,
            gradient: 0.15,
            gradient_direction_deg: 25.0,
            colour_temperature_k: 5200.0,
            shadow: true,
            shadow_strength: 0.45,
            shadow_width_m: 0.30,
            shadow_softness_m: 0.06,
            shadow_point_m: None,
            shadow_angle_deg: 75.0,
            read_noise: 2.0,
            shot_noise: 0.03,
            exposure_s: 0.006,
            subframes: 6,
            car_shadow: true,
        }
    }
}

/// Objects painted in the car's colour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistractorConfig {
    /// Discs on the table beside the track.
    pub table_discs: u32,
    /// Radius of the table discs, metres.
    pub disc_radius_m: f64,
    /// A strip along the outer border, from 3 to 5.5 cm outside it.
    pub margin_strip: bool,
    /// A disc straddling the 5 cm margin outside the outer border (2 to 7 cm out).
    pub margin_disc: bool,
    /// Arc length of the margin strip, metres; unset: 40 % of the lap after the start (the
    /// disc lies 0.6 m further on).
    pub margin_s_m: Option<f64>,
    /// A still object of the car's colour and size on the track near the start.
    pub still_object: bool,
    /// Its arc length from the car's start, metres.
    pub still_object_ds_m: f64,
    /// Its lateral offset from the centre line (positive right), metres.
    pub still_object_offset_m: f64,
}

impl Default for DistractorConfig {
    fn default() -> Self {
        Self {
            table_discs: 4,
            disc_radius_m: 0.025,
            margin_strip: true,
            margin_disc: true,
            margin_s_m: None,
            still_object: false,
            still_object_ds_m: 0.15,
            still_object_offset_m: -0.10,
        }
    }
}

/// Calibration markers (only in `markers.png`, not in the frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarkerConfig {
    /// Grid spacing of the candidate positions, metres.
    pub spacing_m: f64,
    /// Disc radius, metres.
    pub radius_m: f64,
    /// Disc colour, BGR (bright: `vpu calibrate` looks for bright discs).
    pub colour_bgr: [u8; 3],
    /// Free distance from the asphalt and the distractors, metres.
    pub clearance_m: f64,
    /// Largest distance of a hint (the "click") from the disc's true centre, pixels.
    pub hint_error_px: f64,
    /// Free image border, pixels.
    pub image_border_px: f64,
    /// Write the lens (focal length, principal point) and the camera position in
    /// `markers.toml`, as from a data sheet and a tape measure.
    pub lens_in_file: bool,
}

impl Default for MarkerConfig {
    fn default() -> Self {
        Self {
            spacing_m: 0.4,
            radius_m: 0.015,
            colour_bgr: [238, 240, 240],
            clearance_m: 0.08,
            hint_error_px: 3.0,
            image_border_px: 40.0,
            lens_in_file: true,
        }
    }
}

fn bad(key: &str, message: impl Into<String>) -> AltCamError {
    AltCamError::Scene {
        key: key.to_owned(),
        message: message.into(),
    }
}

impl SceneConfig {
    /// Parses a scene (missing keys take their defaults) and checks it.
    pub fn from_toml_str(text: &str) -> Result<Self, AltCamError> {
        let cfg: SceneConfig = toml::from_str(text).map_err(|e| AltCamError::Toml {
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads a scene file.
    pub fn from_file(path: &Path) -> Result<Self, AltCamError> {
        let text = std::fs::read_to_string(path).map_err(|e| AltCamError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            AltCamError::Toml { message } => AltCamError::Toml {
                message: format!("{}: {message}", path.display()),
            },
            other => other,
        })
    }

    /// Checks the ranges; the error names the key.
    pub fn validate(&self) -> Result<(), AltCamError> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let unit = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !pos(self.fps) {
            return Err(bad("fps", "must be > 0"));
        }
        if !pos(self.laps) {
            return Err(bad("laps", "must be > 0"));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(bad("jpeg_quality", "must be in 1..=100"));
        }
        let c = &self.camera;
        if !(16..=8192).contains(&c.width) || !(16..=8192).contains(&c.height) {
            return Err(bad("camera.width/height", "must be in 16..=8192"));
        }
        if c.focal_px.is_some_and(|f| !pos(f)) {
            return Err(bad("camera.focal_px", "must be > 0"));
        }
        if c.position_m
            .is_some_and(|p| !(p.iter().all(|v| v.is_finite()) && p[2] > 0.3))
        {
            return Err(bad("camera.position_m", "must be finite with z > 0.3 m"));
        }
        if !pos(c.height_m) || c.height_m < 0.3 {
            return Err(bad("camera.height_m", "must be >= 0.3"));
        }
        if !(c.tilt_deg.is_finite() && c.tilt_deg.abs() <= 30.0) {
            return Err(bad("camera.tilt_deg", "must be within +-30"));
        }
        if !(c.distortion_lambda.is_finite() && c.distortion_lambda.abs() <= 0.5) {
            return Err(bad("camera.distortion_lambda", "must be within +-0.5"));
        }
        if !(c.optics_blur_px.is_finite() && (0.0..=5.0).contains(&c.optics_blur_px)) {
            return Err(bad("camera.optics_blur_px", "must be in 0..=5"));
        }
        if !(self.table.mm_per_texel.is_finite() && (0.3..=10.0).contains(&self.table.mm_per_texel))
        {
            return Err(bad("table.mm_per_texel", "must be in 0.3..=10"));
        }
        let car = &self.car;
        if !pos(car.length_m) || !pos(car.width_m) || car.width_m > car.length_m {
            return Err(bad(
                "car.length_m/width_m",
                "must be > 0 with width <= length",
            ));
        }
        if !pos(car.roof_height_m) || car.roof_height_m > 0.3 {
            return Err(bad("car.roof_height_m", "must be in (0, 0.3]"));
        }
        if !(car.nose_radius_m.is_finite()
            && car.nose_radius_m >= 0.0
            && car.nose_radius_m <= 0.5 * car.width_m)
        {
            return Err(bad("car.nose_radius_m", "must be in [0, width / 2]"));
        }
        if !pos(car.max_speed_mps) || !pos(car.lateral_accel_mps2) {
            return Err(bad("car.max_speed_mps/lateral_accel_mps2", "must be > 0"));
        }
        if !pos(car.longitudinal_accel_mps2) {
            return Err(bad("car.longitudinal_accel_mps2", "must be > 0"));
        }
        if !(car.max_slip_deg.is_finite() && car.max_slip_deg.abs() <= 20.0) {
            return Err(bad("car.max_slip_deg", "must be within +-20"));
        }
        let l = &self.lighting;
        if !pos(l.exposure_gain) {
            return Err(bad("lighting.exposure_gain", "must be > 0"));
        }
        if !unit(l.vignetting) || !unit(l.gradient) || !unit(l.shadow_strength) {
            return Err(bad(
                "lighting.vignetting/gradient/shadow_strength",
                "must be in 0..=1",
            ));
        }
        if !(l.colour_temperature_k.is_finite()
            && (1500.0..=15000.0).contains(&l.colour_temperature_k))
        {
            return Err(bad(
                "lighting.colour_temperature_k",
                "must be in 1500..=15000",
            ));
        }
        if !(nonneg(l.read_noise) && nonneg(l.shot_noise)) {
            return Err(bad("lighting.read_noise/shot_noise", "must be >= 0"));
        }
        if !(l.exposure_s.is_finite() && l.exposure_s >= 0.0 && l.exposure_s * self.fps <= 1.0) {
            return Err(bad(
                "lighting.exposure_s",
                "must be >= 0 and at most one frame interval",
            ));
        }
        if !(1..=64).contains(&l.subframes) {
            return Err(bad("lighting.subframes", "must be in 1..=64"));
        }
        if !(nonneg(l.shadow_width_m) && nonneg(l.shadow_softness_m)) {
            return Err(bad(
                "lighting.shadow_width_m/shadow_softness_m",
                "must be >= 0",
            ));
        }
        if !pos(self.distractors.disc_radius_m) {
            return Err(bad("distractors.disc_radius_m", "must be > 0"));
        }
        let m = &self.markers;
        if !pos(m.spacing_m) || !pos(m.radius_m) {
            return Err(bad("markers.spacing_m/radius_m", "must be > 0"));
        }
        if !(m.hint_error_px.is_finite() && m.hint_error_px >= 0.0) {
            return Err(bad("markers.hint_error_px", "must be >= 0"));
        }
        if !(m.clearance_m.is_finite() && m.clearance_m >= 0.0) {
            return Err(bad("markers.clearance_m", "must be >= 0"));
        }
        Ok(())
    }
}
