//! Parameter identification of the 1:43 car (thesis section 2.3, eq 2.46-2.47, Figure 2.5,
//! Tables 2.2-2.3): what `vcu identify` computes.
//!
//! - [`experiment`]: the experiments' driver (steady-state cornering, longitudinal steps and
//!   coast-downs), a tracker that keeps the car on the track.
//! - [`signals`]: velocities and accelerations from the logged poses (local cubic fits).
//! - [`forces`]: axle forces and slip angles per sample (eq 2.44-2.47 with the inertial
//!   terms kept).
//! - [`fit`]: Pacejka per axle (Levenberg-Marquardt) and the drivetrain (linear least
//!   squares), with 95 % intervals.
//!
//! The mechanical parameters (m, I_z, l_f, l_r: Table 2.2) are measured, not fitted: they come
//! from the car file given.

pub mod experiment;
pub mod fit;
pub mod forces;
pub mod signals;
