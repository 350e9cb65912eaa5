//! `vpu eval --track FILE --laps N [--json]`: the synthetic camera on simulated laps, scored
//! against the simulator's truth.
//!
//! The simulator (`racecars_simulator::World`, the slip model at 1 kHz) drives the car with
//! a pure-pursuit driver on the centre line at a curvature-limited speed, on the truth (so
//! the score is the vision's alone and the run is repeatable). Every frame interval the
//! scene is rendered from the world's Truth, the VPU's tracker processes it, and its
//! estimates are compared with the truth of that instant: position and heading RMS, flips
//! (heading error beyond 90 degrees), Lost frames, and the processing time per frame
//! (detection and filter, without rendering, which a camera does not cost). Frames in which
//! the car touches an obstacle car are counted but not scored (the driver does not avoid
//! them; their bodies overlap in the picture).

use anyhow::{Context, Result};
use clap::Parser;
use opencv::core::Mat;
use racecars_control::{Histogram, Percentiles};
use racecars_model::CarParams;
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::{SimConfig, World};
use racecars_track::Vec2;
use racecars_vision::heading::wrap_angle;
use racecars_vision::kalman::TrackStatus;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use racecars_vision::tracker::TrackerPhases;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use crate::config::{SourceConfig, VpuConfig};
use crate::setup;

/// `vpu eval` options.
#[derive(Debug, Parser)]
pub struct Args {
    /// VPU configuration (targets, pipeline, filter; its source must be synthetic).
    #[arg(long, default_value = "configs/vpu/default.toml")]
    pub config: PathBuf,
    /// Track file (overrides the config's `track`).
    #[arg(long)]
    pub track: Option<PathBuf>,
    /// Car parameter file.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// Simulator settings (obstacles, start); defaults when absent.
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Laps to drive.
    #[arg(long, default_value_t = 10)]
    pub laps: u32,
    /// Camera frame rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Driver's lateral acceleration limit, m/s^2 (sets the speed in the bends).
    #[arg(long, default_value_t = 4.0)]
    pub lateral_accel: f64,
    /// Driver's top speed, m/s.
    #[arg(long, default_value_t = 3.0)]
    pub max_speed: f64,
    /// Per-frame CSV: truth, estimate, status, errors.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Median and p99, ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Ms {
    /// Median, ms.
    pub median: f64,
    /// 99th percentile, ms.
    pub p99: f64,
}

impl From<Percentiles> for Ms {
    fn from(p: Percentiles) -> Self {
        Self {
            median: p.median,
            p99: p.p99,
        }
    }
}

/// The score.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// Track file.
    pub track: String,
    /// Laps driven.
    pub laps: u32,
    /// Frames scored.
    pub frames: u64,
    /// Position error RMS of the sent estimate, m.
    pub position_rms_m: f64,
    /// Largest position error, m.
    pub position_max_m: f64,
    /// Heading error RMS, deg.
    pub heading_rms_deg: f64,
    /// Largest heading error, deg.
    pub heading_max_deg: f64,
    /// Body-frame longitudinal velocity error RMS (what the VCU receives), m/s.
    pub vx_rms_mps: f64,
    /// Body-frame lateral velocity error RMS, m/s.
    pub vy_rms_mps: f64,
    /// Yaw rate error RMS, rad/s.
    pub yaw_rate_rms_radps: f64,
    /// Frames with a heading error beyond 90 degrees.
    pub flips: u64,
    /// Frames the car was Lost (or not yet found).
    pub lost_frames: u64,
    /// Frames without a measurement of the car (coasting or lost).
    pub missed_frames: u64,
    /// Detection and filter time per frame, ms.
    pub frame_ms: Ms,
    /// Rendering time per frame (not part of the VPU's cost), ms.
    pub render_ms: Ms,
    /// Mean and top speed of the car, m/s.
    pub mean_speed_mps: f64,
    /// Top speed, m/s.
    pub max_speed_mps: f64,
    /// Frames with the car off the track (the driver's doing; the track mask rejects a car
    /// more than `track_margin_m` outside).
    pub off_track_frames: u64,
    /// Frames with the car touching another car (the driver does not avoid obstacles); they
    /// are not scored: the bodies overlap in the picture, and the car's is partly hidden.
    pub collision_frames: u64,
    /// Obstacles: position RMS over all frames they were tracked, m (none: null).
    pub obstacle_position_rms_m: Option<f64>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Frames skipped at the start while the filter's velocity settles from zero.
const SETTLE_FRAMES: u64 = 5;

/// The driver's braking deceleration, m/s^2.
const BRAKE_MPS2: f64 = 1.0;

/// Runs the evaluation.
pub fn run(args: &Args) -> Result<()> {
    let report = evaluate(args)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        super::print_json(&report)?;
    } else {
        let r = &report;
        writeln!(
            out,
            "vpu eval: {} laps of {}, {} frames",
            r.laps, r.track, r.frames
        )?;
        writeln!(
            out,
            "  position rms      {:8.2} mm   (max {:.2} mm)",
            r.position_rms_m * 1e3,
            r.position_max_m * 1e3
        )?;
        writeln!(
            out,
            "  heading rms       {:8.2} deg  (max {:.2} deg)",
            r.heading_rms_deg, r.heading_max_deg
        )?;
        writeln!(
            out,
            "  velocities rms    {:8.3} m/s v_x, {:.3} m/s v_y, {:.3} rad/s yaw rate",
            r.vx_rms_mps, r.vy_rms_mps, r.yaw_rate_rms_radps
        )?;
        writeln!(out, "  flips             {:8}", r.flips)?;
        writeln!(
            out,
            "  lost frames       {:8}   (missed measurements {})",
            r.lost_frames, r.missed_frames
        )?;
        writeln!(
            out,
            "  frame time        {:8.3} ms median, {:.3} ms p99",
            r.frame_ms.median, r.frame_ms.p99
        )?;
        writeln!(
            out,
            "  render time       {:8.3} ms median, {:.3} ms p99",
            r.render_ms.median, r.render_ms.p99
        )?;
        writeln!(
            out,
            "  speed             {:8.2} m/s mean, {:.2} m/s top",
            r.mean_speed_mps, r.max_speed_mps
        )?;
        writeln!(
            out,
            "  car off track     {:8} frames, touching another car {} frames",
            r.off_track_frames, r.collision_frames
        )?;
        if let Some(o) = r.obstacle_position_rms_m {
            writeln!(out, "  obstacles rms     {:8.2} mm", o * 1e3)?;
        }
    }
    Ok(())
}

/// The evaluation itself (also used by the tests).
pub fn evaluate(args: &Args) -> Result<EvalReport> {
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 1000.0) {
        anyhow::bail!("--rate must be in (0, 1000] Hz");
    }
    let mut cfg = VpuConfig::from_file(&args.config)?;
    if let Some(t) = &args.track {
        cfg.track = t.clone();
    }
    let SourceConfig::Synthetic { scene, .. } = &cfg.source else {
        anyhow::bail!(
            "{}: `source.kind` must be \"synthetic\" for vpu eval",
            args.config.display()
        );
    };
    let scene_cfg = match scene {
        Some(p) => SceneConfig::from_file(p)?,
        None => SceneConfig::default(),
    };
    let track = setup::load_track(&cfg.track)?;
    let car = CarParams::from_file(&args.car)?;
    let sim_cfg = match &args.sim_config {
        Some(p) => SimConfig::from_file(p)?,
        None => SimConfig::default(),
    };
    let mut camera = SyntheticCamera::new(&scene_cfg, &track)?;
    let calibration = setup::calibration(&cfg, Some(&camera), &track)?;
    let (w, h) = (camera.camera().width(), camera.camera().height());
    let mut tracker = setup::tracker(&cfg, calibration, track.clone(), w, h)?;
    let mut world = World::new(&car, track.clone(), &sim_cfg).context("simulator")?;
    let wheelbase = car.chassis.lf_m + car.chassis.lr_m;
    let car_index = tracker.car_index();

    let dt = 1.0 / args.rate;
    let max_time = 60.0 * args.laps.max(1) as f64;
    let mut frame = Mat::default();
    let mut phases = TrackerPhases::default();
    let (mut frame_h, mut render_h) = (Histogram::new(), Histogram::new());
    let (mut se_p, mut se_h, mut max_p, mut max_h) = (0.0, 0.0, 0.0f64, 0.0f64);
    let (mut se_vx, mut se_vy, mut se_r) = (0.0, 0.0, 0.0);
    let (mut n, mut flips, mut lost, mut missed) = (0u64, 0u64, 0u64, 0u64);
    let (mut se_obs, mut n_obs) = (0.0, 0u64);
    let (mut speed_sum, mut speed_max) = (0.0, 0.0f64);
    let (mut off_track, mut collisions) = (0u64, 0u64);
    let mut k: u64 = 0;
    let mut trace = match &args.trace {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("--trace {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(
                w,
                "t_s,x,y,yaw,v,est_x,est_y,est_yaw,status,found,position_error_m,heading_error_deg,full_frame"
            )?;
            Some(w)
        }
        None => None,
    };
    let start = Instant::now();
    while world.progress() < args.laps as f64 && world.time() < max_time {
        let t = k as f64 * dt;
        world.advance_to(t);
        let truth = world.truth();
        let t0 = Instant::now();
        camera.render(&truth, &mut frame)?;
        render_h.record(t0.elapsed().as_secs_f64());
        let t1 = Instant::now();
        tracker.process(&frame, truth.sim_time.as_secs_f64(), &mut phases)?;
        let results = tracker.results();
        frame_h.record(t1.elapsed().as_secs_f64());
        let car_truth = truth.cars.iter().find(|c| c.id == 0).copied();
        if let Some(c) = car_truth {
            let r = results[car_index];
            if r.detection.is_none() {
                missed += 1;
            }
            let e = r.estimate;
            let tracked = matches!(e.status, TrackStatus::Tracking | TrackStatus::Coasting(_));
            if !tracked {
                lost += 1;
            } else if k >= SETTLE_FRAMES && !world.is_colliding() {
                let dp = (e.x - c.pose.x).hypot(e.y - c.pose.y);
                let dh = wrap_angle(e.theta - c.pose.yaw).abs();
                if dh > std::f64::consts::FRAC_PI_2 {
                    flips += 1;
                }
                se_p += dp * dp;
                se_h += dh * dh;
                // The truth's velocities are world-frame; the estimate's body frame.
                let (sn, cs) = c.pose.yaw.sin_cos();
                let (bx, by) = (cs * c.vx + sn * c.vy, -sn * c.vx + cs * c.vy);
                se_vx += (e.v_x_body - bx).powi(2);
                se_vy += (e.v_y_body - by).powi(2);
                se_r += (e.yaw_rate - c.yaw_rate).powi(2);
                max_p = max_p.max(dp);
                max_h = max_h.max(dh);
                n += 1;
            }
            let v = c.vx.hypot(c.vy);
            if let Some(w) = trace.as_mut() {
                writeln!(
                    w,
                    "{t:.3},{:.5},{:.5},{:.4},{v:.3},{:.5},{:.5},{:.4},{:?},{},{:.5},{:.3},{}",
                    c.pose.x,
                    c.pose.y,
                    c.pose.yaw,
                    e.x,
                    e.y,
                    e.theta,
                    e.status,
                    r.detection.is_some() as u8,
                    (e.x - c.pose.x).hypot(e.y - c.pose.y),
                    wrap_angle(e.theta - c.pose.yaw).to_degrees(),
                    phases.detect.full_frame as u8
                )?;
            }
            speed_sum += v;
            speed_max = speed_max.max(v);
        }
        for (i, r) in results.iter().enumerate() {
            let target = &tracker.pipeline().targets()[i];
            if i == car_index
                || !matches!(
                    r.estimate.status,
                    TrackStatus::Tracking | TrackStatus::Coasting(_)
                )
            {
                continue;
            }
            if let Some(o) = truth.cars.iter().find(|c| c.id == target.id) {
                se_obs += (r.estimate.x - o.pose.x).powi(2) + (r.estimate.y - o.pose.y).powi(2);
                n_obs += 1;
            }
        }
        off_track += world.is_off_track() as u64;
        collisions += world.is_colliding() as u64;
        drive(&mut world, &track, wheelbase, &car, args, t);
        k += 1;
    }
    if let Some(mut w) = trace {
        w.flush()?;
    }
    if world.progress() < args.laps as f64 {
        anyhow::bail!(
            "the driver did not finish {} laps in {max_time} s of simulation (progress {:.2}); lower --max-speed or --lateral-accel",
            args.laps,
            world.progress()
        );
    }
    let nn = n.max(1) as f64;
    Ok(EvalReport {
        track: cfg.track.display().to_string(),
        laps: args.laps,
        frames: k,
        position_rms_m: (se_p / nn).sqrt(),
        position_max_m: max_p,
        heading_rms_deg: (se_h / nn).sqrt().to_degrees(),
        heading_max_deg: max_h.to_degrees(),
        vx_rms_mps: (se_vx / nn).sqrt(),
        vy_rms_mps: (se_vy / nn).sqrt(),
        yaw_rate_rms_radps: (se_r / nn).sqrt(),
        flips,
        lost_frames: lost,
        missed_frames: missed,
        frame_ms: Percentiles::from(&frame_h).into(),
        render_ms: Percentiles::from(&render_h).into(),
        mean_speed_mps: speed_sum / k.max(1) as f64,
        max_speed_mps: speed_max,
        off_track_frames: off_track,
        collision_frames: collisions,
        obstacle_position_rms_m: (n_obs > 0).then(|| (se_obs / n_obs as f64).sqrt()),
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Pure pursuit on the centre line (look-ahead 0.25 m) at the speed the curvature of the
/// next 1.5 m allows under `lateral_accel`; the duty cycle is a feed-forward of that speed
/// plus a proportional term.
fn drive(
    world: &mut World,
    track: &racecars_track::Track,
    wheelbase: f64,
    car: &CarParams,
    args: &Args,
    t: f64,
) {
    let c = world.car();
    let (s, _) = world.car_on_track();
    let ld = 0.25;
    let target = track.position(track.wrap(s + ld));
    let to = target - Vec2::new(c.x, c.y);
    let alpha = wrap_angle(to[1].atan2(to[0]) - c.yaw);
    let steering = car
        .limits
        .steering_rad
        .clamp((2.0 * wheelbase * alpha.sin() / to.norm().max(0.05)).atan());
    // The fastest speed from which every bend of the next 1.5 m can still be reached at its
    // own limit, braking at BRAKE_MPS2 (what drag and rolling resistance give with the motor off or reversed).
    let v_ref = (0..=15)
        .map(|i| {
            let d = 0.1 * i as f64;
            let kappa = track.curvature(track.wrap(s + d)).abs().max(1e-3);
            (args.lateral_accel / kappa + 2.0 * BRAKE_MPS2 * d).sqrt()
        })
        .fold(args.max_speed, f64::min);
    let duty = car
        .limits
        .duty_cycle
        .clamp(0.08 + v_ref / 4.2 + 0.6 * (v_ref - c.vx));
    world.command(&Command {
        seq: 0,
        steering,
        duty_cycle: duty,
        estimate_seq: 0,
        issue_time: Timestamp::from_secs_f64(t),
    });
}
