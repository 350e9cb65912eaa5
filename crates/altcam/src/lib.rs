//! `altcam`: an independent camera renderer for testing the vision unit on pictures its own
//! synthetic camera did not draw.
//!
//! - [`camera`]: a pinhole at a 3-D position (yaw, tilt, roll) with a division-model lens.
//! - [`render`]: the table as a texture map seen by ray casting (`imgproc::remap`), the car
//!   and the still object as projected 3-D prisms, lighting, optics, noise, JPEG.
//! - [`trajectory`]: laps along an offset of the centre line, curvature-limited speed, slip.
//! - [`scene`]: the scene file.
//! - [`output`]: [`render_to_dir`], the files `altcam render` writes.
//!
//! See the crate's README.md for the camera model, the scene keys and how this differs from
//! `racecars_vision::synthetic`.

pub mod camera;
pub mod car;
pub mod output;
pub mod render;
pub mod rng;
pub mod scene;
pub mod trajectory;

pub use camera::PerspectiveCamera;
pub use output::{CarTruth, RenderSummary, render_to_dir};
pub use render::{AltCam, ColourStats, Distractor, DistractorKind, Frame, Marker};
pub use scene::SceneConfig;
pub use trajectory::{Pose, Trajectory};

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
pub enum AltCamError {
    /// A scene key out of range.
    #[error("scene key `{key}`: {message}")]
    Scene {
        /// The key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The scene file does not parse.
    #[error("scene file: {message}")]
    Toml {
        /// The parser's message.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The system's message.
        message: String,
    },
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}
