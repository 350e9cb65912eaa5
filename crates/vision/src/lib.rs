//! Vision unit (VPU) core for the RaceCars testbed (thesis Chapter 1), computation only: no
//! sockets, no files except the TOML helpers, no windows.
//!
//! - [`detect`]: the colour detection pipeline of section 1.2 on OpenCV (HSV, inRange, track
//!   mask, morphology, contours, minAreaRect, sub-pixel moments, regions of interest).
//! - [`tracker`]: a frame in, a `StateEstimate` out: detection, half-turn, Kalman filters.
//! - [`kalman`]: the linear Kalman filter of section 1.2.3 (eq 1.1-1.8, with the corrections
//!   of docs/ERRATA.md), its track status (coasting, lost) and the body-frame velocities.
//! - [`calibration`]: the pixel -> track homography from marker correspondences (normalised
//!   DLT), radial distortion, roof-height parallax, its reprojection report and TOML file.
//! - [`markers`]: calibration markers (discs, crosses, checkerboard corners) found in an image;
//!   the synthetic camera's calibration. [`marker_file`]: the markers file of `vpu calibrate`.
//! - [`heading`]: the 180-degree disambiguation against the previous heading (section 1.2.3).
//! - [`teach`]: a target's colour range and apparent size measured from frames of it.
//! - [`camera`] and [`synthetic`]: a pinhole camera with tilt and distortion, and frames
//!   rendered from the simulator's Truth.
//!
//! Angles are radians, wrapped to (-pi, pi] by [`heading::wrap_angle`]; positions are track
//! metres; times are seconds; pixels are OpenCV's (x right, y down, centres at integers).
#![warn(missing_docs)]

pub mod calibration;
pub mod camera;
pub mod detect;
pub mod heading;
pub mod kalman;
pub mod marker_file;
pub mod markers;
pub mod synthetic;
pub mod teach;
pub mod toml_error;
pub mod tracker;
