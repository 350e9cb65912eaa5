//! The NMPC's closed-loop harness: the simulator's World as the plant, a constant-speed
//! reference along a path, the NMPC in lock-step. The NMPC's tests use it, and so do this
//! crate's `closed_loop` example (a run for tuning) and `vcu bench nmpc`'s reference.

use std::path::PathBuf;

use racecars_model::CarParams;
use racecars_nmpc::reference::fill_along_path;
use racecars_nmpc::{Measurement, Nmpc, PathPoint, Preset, Reference, StepStatus, TrackingModel};
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::config::StartConfig;
use racecars_simulator::{SimConfig, World};
use racecars_track::{Track, Vec2};

/// `configs/` of the repository.
pub fn configs() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

pub fn track(name: &str) -> Track {
    racecars_track::from_file(configs().join("tracks").join(name))
        .expect("track loads")
        .track
}

pub fn car(name: &str) -> CarParams {
    CarParams::from_file(configs().join("cars").join(name)).expect("car loads")
}

pub fn preset(name: &str) -> Preset {
    Preset::from_file(configs().join("controllers").join(format!("{name}.toml")))
        .expect("preset loads")
}

/// A path point of a track's centre line.
pub fn centre(track: &Track, s: f64) -> PathPoint {
    let p = track.position(s);
    let t = track.tangent(s);
    PathPoint {
        x: p.x,
        y: p.y,
        phi: t.y.atan2(t.x),
        kappa: track.curvature(s),
    }
}

/// What a closed-loop run measured.
#[derive(Debug, Default, Clone)]
pub struct RunStats {
    pub steps: usize,
    /// E_rr per step: distance between the reference's stage 0 (where the plan made one
    /// sample earlier puts the car now) and the car.
    pub err: Vec<f64>,
    /// Lateral offset from the path per step (signed, right positive).
    pub lateral: Vec<f64>,
    pub speed: Vec<f64>,
    pub off_track_steps: u64,
    pub max_lateral_offset: f64,
    pub not_solved: usize,
    pub stopped: usize,
    pub qp_iterations: Vec<u32>,
    /// QP iterations that used the square-root factorisation.
    pub square_root_iterations: u32,
    pub step_us: Vec<f64>,
    pub lap_times: Vec<f64>,
    pub progress: f64,
}

impl RunStats {
    pub fn mean(v: &[f64]) -> f64 {
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }
    pub fn mean_err(&self) -> f64 {
        Self::mean(&self.err)
    }
    pub fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }
}

/// A path to follow and the speed along it.
pub trait PathSource {
    fn point(&self, s: f64) -> PathPoint;
    /// Arc length and signed lateral offset (right positive) of a point, near `hint`.
    fn project(&self, x: f64, y: f64, hint: f64) -> (f64, f64);
}

impl PathSource for Track {
    fn point(&self, s: f64) -> PathPoint {
        centre(self, s)
    }
    fn project(&self, x: f64, y: f64, hint: f64) -> (f64, f64) {
        let p = Track::project(self, Vec2::new(x, y), Some(hint));
        (p.s, p.offset)
    }
}

/// Runs `steps` samples of the NMPC on the plant in `world`, the reference at `speed`
/// along `path` from the projection of the predicted position (of the car itself at the
/// first step). `path` is usually the world's track; `on_step` may alter the measurement
/// (failure injection).
pub fn run<M: TrackingModel<NX>, const NX: usize>(
    nmpc: &mut Nmpc<M, NX>,
    world: &mut World,
    path: &dyn PathSource,
    speed: f64,
    steps: usize,
    mut on_step: impl FnMut(usize, &mut Nmpc<M, NX>, &mut Measurement),
) -> RunStats {
    let n = nmpc.horizon();
    let ts = nmpc.sample_time();
    let mut reference = Reference::new(n);
    let mut stats = RunStats::default();
    let c0 = world.car();
    let (mut s_hint, _) = path.project(c0.x, c0.y, world.car_on_track().0);
    let t0 = world.time();
    for i in 0..steps {
        let car = world.car();
        let (px, py) = if i == 0 {
            (car.x, car.y)
        } else {
            let x1 = nmpc.predicted_state(1);
            (x1[0], x1[1])
        };
        let (s, _) = path.project(px, py, s_hint);
        s_hint = s;
        fill_along_path(&mut reference, s, ts, |s| path.point(s), |_| speed);
        nmpc.prepare(&reference).expect("reference accepted");
        let mut m = Measurement {
            x: car.x,
            y: car.y,
            yaw: car.yaw,
            vx: car.vx,
            vy: car.vy,
            yaw_rate: car.yaw_rate,
        };
        on_step(i, nmpc, &mut m);
        let report = nmpc.feedback(&m);
        let r0 = reference.stages()[0];
        stats.err.push((r0.x - car.x).hypot(r0.y - car.y));
        let (_, lat) = path.project(car.x, car.y, s_hint);
        stats.lateral.push(lat);
        stats.speed.push(car.vx);
        if report.status != StepStatus::Solved {
            stats.not_solved += 1;
        }
        if report.status == StepStatus::Stopped {
            stats.stopped += 1;
        }
        assert!(
            report.command.steering.is_finite() && report.command.duty_cycle.is_finite(),
            "step {i}: non-finite command {:?}",
            report.command
        );
        stats.qp_iterations.push(report.qp_iterations);
        stats.square_root_iterations += nmpc
            .last_qp_outcome()
            .map_or(0, |o| o.square_root_iterations);
        stats
            .step_us
            .push(report.timings.total().as_secs_f64() * 1e6);
        world.command(&Command {
            seq: i as u64,
            steering: report.command.steering,
            duty_cycle: report.command.duty_cycle,
            estimate_seq: 0,
            issue_time: Timestamp::from_secs_f64(world.time()),
        });
        world.advance_to(t0 + (i + 1) as f64 * ts);
        stats.steps += 1;
    }
    let st = world.stats();
    stats.off_track_steps = st.off_track_steps;
    stats.max_lateral_offset = st.max_lateral_offset_m;
    stats.lap_times = st.lap_times_s.clone();
    stats.progress = world.progress();
    stats
}

/// A world on `track` with the car at `s` with a lateral offset (right positive), heading
/// offset and speed.
pub fn world_at(
    car: &CarParams,
    track: Track,
    s: f64,
    offset: f64,
    heading: f64,
    speed: f64,
) -> World {
    let cfg = SimConfig {
        start: StartConfig {
            s_m: s,
            offset_m: offset,
            heading_rad: heading,
            speed_mps: speed,
        },
        ..SimConfig::default()
    };
    World::new(car, track, &cfg).expect("world")
}
