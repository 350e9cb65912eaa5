//! Vision unit (VPU) core for the RaceCars testbed: the parts of thesis
//! Chapter 1 that need no image library.
//!
//! - [`kalman`]: the linear Kalman filter of section 1.2.3 (eq 1.1-1.8, with
//!   the corrections of SEED_NOTES), its track status (coasting, lost) and the
//!   body-frame velocities the VCU's model needs.
//! - [`calibration`]: the pixel -> track homography from marker
//!   correspondences (normalised DLT), its reprojection report and its TOML file.
//! - [`heading`]: the 180-degree disambiguation of a minimum-area rectangle's
//!   angle against the previous heading (section 1.2.3).
//!
//! Angles are radians, wrapped to (-pi, pi] by [`heading::wrap_angle`];
//! positions are track metres; times are seconds.
#![warn(missing_docs)]

pub mod calibration;
pub mod camera;
pub mod detect;
pub mod heading;
pub mod kalman;
pub mod markers;
pub mod synthetic;
pub mod tracker;
