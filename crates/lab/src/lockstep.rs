//! The lock-step closed loop of the lab: a [`Scenario`] (the VCU's [`Setup`] beside a
//! simulated world) and [`run_loop`], which `vcu simulate`, `vcu scenes`, `vcu experiment`,
//! `vcu identify` and the benches share. Each control step (the preset's Ts): the car's true
//! state (or the fake VPU's noisy estimate through the VCU's estimator) goes to the same
//! control step the service runs ([`racecars_vcu_runtime::step::Driver`]); its command goes to
//! the simulated car, which is then integrated at 1 kHz for Ts. No sockets: as fast as the
//! machine goes, or paced in real time with a web view.
//!
//! When the laps are done (or `max_time` is reached), a run with [`LoopOptions::brake_at_end`]
//! goes on in the controller's finish mode ([`racecars_control::finish`]): the car brakes to a
//! standstill along its line, as `vcu run` ends, and the loop ends once it is stopped, or
//! overdue (then the motor is cut and a warning says so). The braking's steps count no lap;
//! their off-track steps count (`braking` in the report has them apart).

use anyhow::{Context, Result};
use racecars_control::{
    BrakingEnd, CarMeasurement, Controller, FinishPhase, RunReport, RunStats, Tracker, controller,
};
use racecars_model::CarParams;
use racecars_planner::Reference;
use racecars_protocol::{Command, Timestamp};
use racecars_simulator::{SceneConfig, SimConfig, World};
use racecars_telemetry::Recorder;
use racecars_telemetry::vcu::VcuRecord;
use racecars_track::Track;
use racecars_vcu_runtime::record as rec;
use racecars_vcu_runtime::{Driver, Setup, SetupOptions, StateInput};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Where the simulated car starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StartAt {
    /// On the plan at the start/finish line (s = 0), along its heading.
    Line,
    /// As the simulator settings say.
    Config,
}

/// Where the plan crosses the start line, in the simulator's `[start]` terms: arc length,
/// offset to the right of the centre line and heading relative to the track's tangent.
pub fn start_on_line(reference: &Reference, track: &Track) -> (f64, f64, f64) {
    let p = reference.at_time(reference.time_at_s(0.0));
    let pr = track.project(racecars_track::Vec2::new(p.x, p.y), Some(0.0));
    let t = track.tangent(pr.s);
    let dphi = p.phi - t.y.atan2(t.x);
    let heading = dphi - std::f64::consts::TAU * (dphi / std::f64::consts::TAU).round();
    (pr.s, pr.offset, heading)
}

/// A lock-step run's world: the VCU's [`Setup`] (it derefs to it) and the simulator's
/// settings, with the plant's own car when it differs from the controller's.
pub struct Scenario {
    /// What the controller is built from.
    pub vcu: Setup,
    /// Simulator settings.
    pub sim: SimConfig,
    /// The simulated car when it differs from the car the controller knows (a sim-to-real
    /// scenario: model mismatch); none: the same car.
    pub plant_car: Option<CarParams>,
}

impl std::ops::Deref for Scenario {
    type Target = Setup;
    fn deref(&self) -> &Setup {
        &self.vcu
    }
}

impl std::ops::DerefMut for Scenario {
    fn deref_mut(&mut self) -> &mut Setup {
        &mut self.vcu
    }
}

impl Scenario {
    /// Load car, track, preset, planner and simulator settings; plan the lap.
    pub fn load(
        track: &Path,
        car: &Path,
        preset: &str,
        planner: Option<&Path>,
        sim: Option<&Path>,
        start: StartAt,
    ) -> Result<Scenario> {
        Self::load_with(track, car, preset, planner, sim, start, &Extras::default())
    }

    /// [`Scenario::load`] with an obstacle scene and the avoidance settings.
    #[allow(clippy::too_many_arguments)]
    pub fn load_with(
        track: &Path,
        car: &Path,
        preset: &str,
        planner: Option<&Path>,
        sim: Option<&Path>,
        start: StartAt,
        extras: &Extras,
    ) -> Result<Scenario> {
        let mut sim = match sim {
            Some(p) => SimConfig::from_file(p)?,
            None => SimConfig::default(),
        };
        if let Some(scene) = &extras.scene {
            sim.obstacles = SceneConfig::from_file(scene)?.obstacles;
        }
        let vcu = Setup::load(
            track,
            car,
            preset,
            planner,
            &SetupOptions {
                constant_speed: extras.constant_speed,
                pace: extras.pace,
                avoid_config: extras.avoid_config.clone(),
                avoid: (extras.always || !sim.obstacles.is_empty()) && !extras.no_avoid,
                exact_files: extras.exact_files,
            },
        )?;
        if start == StartAt::Line {
            (sim.start.s_m, sim.start.offset_m, sim.start.heading_rad) =
                start_on_line(&vcu.reference, &vcu.track);
        }
        Ok(Scenario {
            vcu,
            sim,
            plant_car: None,
        })
    }

    /// The simulated world, with the plan as the racing line of obstacles that drive it.
    pub fn world(&self) -> Result<World> {
        let points: Vec<(f64, f64, f64)> =
            self.plan.points.iter().map(|p| (p.x, p.y, p.vx)).collect();
        let line = racecars_simulator::RacingLine::from_points(&self.track, &points)
            .map_err(|e| anyhow::anyhow!("the plan as a racing line: {e}"))?;
        Ok(World::with_racing_line(
            self.plant_car.as_ref().unwrap_or(&self.car),
            self.track.clone(),
            &self.sim,
            Some(line),
        )?)
    }
}

/// The options of `vcu simulate` beyond car, track and preset (obstacles, avoidance, a
/// constant speed), for it and the tools built on it.
#[derive(Debug, Clone, Default)]
pub struct Extras {
    /// Drive the preset at this constant speed instead of its own profile, m/s.
    pub constant_speed: Option<f64>,
    /// Drive at this fraction of the car's speed limit (`vcu run --pace`, `vcu simulate
    /// --pace`).
    pub pace: Option<f64>,
    /// Scene file replacing the simulator settings' obstacles.
    pub scene: Option<PathBuf>,
    /// Avoidance settings file.
    pub avoid_config: Option<PathBuf>,
    /// Drive as if the track were empty.
    pub no_avoid: bool,
    /// Avoid even when the simulator settings have no obstacles (`vcu run`: they come with
    /// the estimates).
    pub always: bool,
    /// Use exactly the planner and avoidance files given (none: the built-in defaults), with
    /// no look-up of configs/planner/<preset>.toml or configs/avoid/default.toml (`vcu
    /// replay`: the recording says which files there were).
    pub exact_files: bool,
}

/// Avoidance in a `vcu simulate` report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AvoidReport {
    /// Counters.
    #[serde(flatten)]
    pub stats: racecars_control::AvoidStats,
    /// The avoider's step (threats, grid, DP, borders), ms over all steps.
    pub avoid_ms: racecars_control::Percentiles,
    /// The horizon plan in the narrowed borders, ms over the steps with a threat.
    pub plan_ms: racecars_control::Percentiles,
}

/// How [`run_loop`] runs.
pub struct LoopOptions {
    /// Laps to drive.
    pub laps: u32,
    /// Give up after this much simulated time, s.
    pub max_time: f64,
    /// Feed the fake VPU's estimates instead of the truth (through the setup's estimator).
    pub estimates: bool,
    /// Replan over the horizon every step.
    pub replan: bool,
    /// Write one step's avoidance grid.
    pub grid: Option<GridRequest>,
    /// Keep the true state of every step in [`LoopResult::path`].
    pub keep_path: bool,
    /// At the end (laps or `max_time`), brake to a standstill along the line before the loop
    /// ends (see the module docs); false: end on the last lap's step.
    pub brake_at_end: bool,
}

/// Which step's avoidance grid to write, and where.
pub struct GridRequest {
    /// The step (none: the first with an obstacle on the grid).
    pub step: Option<u64>,
    /// The JSON file.
    pub path: PathBuf,
}

/// The avoidance's state after one step, as JSON for `vcu plot --grid`: the grid (lines,
/// nodes, free or occupied, the new path's node), the narrowed borders of the planner's
/// samples, the horizon plan, the car and the obstacles.
fn grid_snapshot<T: Tracker>(
    setup: &Setup,
    ctl: &Controller<T>,
    step: u64,
    t: f64,
    m: &CarMeasurement,
    s: f64,
    obstacles: &[racecars_avoid::ObstacleState],
) -> serde_json::Value {
    let Some(a) = ctl.avoidance() else {
        return serde_json::json!({ "step": step, "t": t });
    };
    let av = a.avoider();
    let n = av.config().nodes;
    let track = &setup.track;
    let mut nodes = Vec::new();
    let mut path = Vec::new();
    for (k, line) in av.lines().iter().enumerate() {
        for j in 0..n {
            let p = av.node_positions()[k * n + j];
            nodes.push(serde_json::json!([p.x, p.y, line.free & (1 << j) != 0]));
        }
        if k < av.outcome().path_lines {
            let p = av.node_positions()[k * n + line.path_node];
            path.push([p.x, p.y]);
        }
    }
    let pc = &setup.planner_config;
    let margin = 0.5 * setup.limits.car_width + pc.geometry.safety_margin_m;
    let (mut left, mut right) = (Vec::new(), Vec::new());
    for i in 0..pc.horizon.samples {
        let si = s + i as f64 * pc.horizon.spacing_m;
        let smp = track.sample(si);
        let w = smp.width_left + smp.width_right;
        let (mut lo, mut hi) = (margin / w, 1.0 - margin / w);
        if let Some(nw) = av.outcome().narrowings.iter().find(|nw| nw.index == i) {
            (lo, hi) = (nw.lo, nw.hi);
        }
        let (r, l) = (smp.point_at(lo), smp.point_at(hi));
        right.push([r.x, r.y]);
        left.push([l.x, l.y]);
    }
    let plan: Vec<[f64; 2]> = a.last_plan().points.iter().map(|p| [p.x, p.y]).collect();
    let boxes: Vec<[f64; 5]> = obstacles
        .iter()
        .map(|o| [o.x, o.y, o.yaw, o.length, o.width])
        .collect();
    serde_json::json!({
        "step": step,
        "t": t,
        "car": [m.x, m.y, m.yaw, setup.car.body.length_m, setup.car.body.width_m],
        "nodes": nodes,
        "nodes_per_line": n,
        "path": path,
        "border_left": left,
        "border_right": right,
        "plan": plan,
        "obstacles": boxes,
        "blocked": av.outcome().blocked.map(|b| b.stop_s),
    })
}

/// What [`run_loop`] measured.
pub struct LoopResult {
    /// Laps, errors, step times.
    pub run: RunReport,
    /// Control step CPU time, ms.
    pub cpu: racecars_control::Percentiles,
    /// Steps on a fallback.
    pub fallbacks: u64,
    /// Simulated time, s.
    pub sim_time: f64,
    /// Smallest body gap to an obstacle, m.
    pub min_gap_m: Option<f64>,
    /// Avoidance, when on.
    pub avoidance: Option<AvoidReport>,
    /// With [`LoopOptions::keep_path`]: after each step, the time and the true state (t, x,
    /// y, yaw, v_x, v_y, yaw rate) and whether the car was off the track.
    pub path: Vec<([f64; 7], bool)>,
    /// With a preset's `violation_probability`: the borders' uncertainty margin against
    /// where the car truly went ([`crate::calibration`]).
    pub calibration: Option<crate::calibration::CalibrationReport>,
}

/// Run the closed loop with `tracker` until `laps` laps or `max_time`.
pub fn run_loop<T: Tracker>(
    setup: &Scenario,
    tracker: T,
    opts: &LoopOptions,
    mut trace: Option<&mut dyn Write>,
    mut recorder: Option<&mut Recorder<VcuRecord>>,
    mut web: Option<&mut racecars_vcu_runtime::web::Publisher>,
) -> Result<LoopResult> {
    let LoopOptions {
        laps,
        max_time,
        estimates,
        replan,
        ref grid,
        keep_path,
        brake_at_end,
    } = *opts;
    let mut path = Vec::new();
    let grid = grid.as_ref();
    let ts = tracker.ts();
    let mut world = setup.world()?;
    let (s0, _) = world.car_on_track();
    let mut stats = RunStats::new(setup.track.length(), 0.0, s0, laps as usize + 1);
    let mut cpu = racecars_control::Histogram::new();
    let mut avoid_h = racecars_control::Histogram::new();
    let mut plan_h = racecars_control::Histogram::new();
    let ctl = setup.controller(tracker, replan)?;
    let mut calibration = setup.preset.track.violation_probability.map(|p| {
        crate::calibration::Calibration::new(p, racecars_nmpc::config::normal_upper_quantile(p), ts)
    });
    let mut snapshot: Option<serde_json::Value> = None;
    let mut obstacle_track: Vec<[f64; 6]> = Vec::new();
    let mut fallbacks = 0u64;
    let mut seq = 0u64;
    let mut last_estimate: Option<(CarMeasurement, racecars_protocol::ObstacleList)> = None;
    // The fake VPU stamps simulated time: the capture time is on the step clock already.
    let filter = racecars_vcu_runtime::estimator::StateFilter::new(&setup.car, setup.estimator);
    let horizon = ctl.tracker().horizon();
    let mut driver = Driver::new(ctl, filter, &setup.car);
    let geom = rec::BorderGeometry::of(setup);
    // One record a step, filled once, then copied to the recorder and the web view.
    let mut scratch =
        (recorder.is_some() || web.is_some()).then(|| Box::new(rec::new_record(setup, horizon)));
    // With a web view the run is paced in real time, so that a person can watch it.
    let wall_start = std::time::Instant::now();
    let mut last_steering = setup.car.limits.steering_rad.clamp(0.0);
    if let Some(w) = trace.as_deref_mut() {
        writeln!(
            w,
            "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,yaw_rate_radps,x_ref_m,y_ref_m,v_ref_mps,steering_rad,duty_cycle,s_m,offset_m,e_rr_m,step_ms,avoid_active,avoid_blocked,avoid_stop,gap_m,off_track,obstacle_x_m,obstacle_y_m,braking,qp_iterations,fallback,border_slack_m"
        )?;
    }
    loop {
        let over = stats.completed_laps() >= laps as usize || world.time() >= max_time;
        if over && stats.braking().is_none() {
            if !brake_at_end {
                break;
            }
            // The run is over: brake along the line (from the next step), as `vcu run` does.
            let c = world.car();
            driver.finish();
            stats.begin_braking(world.time(), c.vx.hypot(c.vy));
        }
        let t = world.time();
        let car = world.car();
        let truth = car;
        if let Some(c) = &mut calibration {
            c.truth(t, truth.x, truth.y);
        }
        let m = if estimates {
            while let Some(e) = world.pop_estimate() {
                driver
                    .filter_mut()
                    .on_estimate(&e, e.capture_time.as_secs_f64());
                let m = racecars_control::state_from_estimate(&e, truth.steering, truth.duty_cycle);
                last_estimate = Some((m, e.obstacles));
            }
            match &last_estimate {
                Some((m, list)) => {
                    driver.obstacles_from_list(list);
                    // No latency to compensate: the fake VPU's delay is in its capture time.
                    driver.state(
                        t,
                        StateInput::Estimated {
                            measured: m,
                            latency_s: 0.0,
                        },
                    )
                }
                None => {
                    driver.obstacles_from_list(world.obstacle_list());
                    truth
                }
            }
        } else {
            driver.obstacles_from_list(world.obstacle_list());
            truth
        };
        // The web view's e-stop: D = 0 with the steering held, the controller idle (as in `vcu
        // run`), latched until released; the controller starts afresh after it.
        let estop = web
            .as_deref()
            .is_some_and(racecars_vcu_runtime::web::Publisher::estop);
        let step_start = std::time::Instant::now();
        let out = if estop {
            driver.hold();
            racecars_control::StepOutcome {
                answer: racecars_control::TrackerAnswer {
                    steering: last_steering,
                    duty_cycle: setup.car.limits.duty_cycle.clamp(0.0),
                    ..Default::default()
                },
                ..Default::default()
            }
        } else {
            driver.drive(t, StateInput::Exact(&m), &setup.track).1
        };
        if let Some(c) = &mut calibration {
            let ctl = driver.controller();
            let (tr, borders) = (ctl.tracker(), ctl.last_borders());
            c.plan(
                t,
                (1..=horizon).map(|k| {
                    let (Some(p), Some(cov), Some(b)) =
                        (tr.predicted(k), tr.position_covariance(k), borders.get(k))
                    else {
                        return [0.0; 5];
                    };
                    let var =
                        b.nx * b.nx * cov[0] + 2.0 * b.nx * b.ny * cov[1] + b.ny * b.ny * cov[2];
                    [p[0], p[1], b.nx, b.ny, var.max(0.0).sqrt()]
                }),
            );
        }
        let braking = stats.braking().is_some();
        let step_s = step_start.elapsed().as_secs_f64();
        if let Some(g) = grid {
            if seq.is_multiple_of(50) {
                for o in world.obstacle_list().iter() {
                    obstacle_track.push([t, o.pose.x, o.pose.y, o.pose.yaw, o.length, o.width]);
                }
            }
            let wanted = g.step.map_or(out.avoid.active, |k| k == seq);
            if snapshot.is_none() && wanted {
                snapshot = Some(grid_snapshot(
                    setup,
                    driver.controller(),
                    seq,
                    t,
                    &m,
                    out.s,
                    driver.obstacles(),
                ));
            }
        }
        fallbacks += u64::from(out.answer.fallback);
        cpu.record(out.answer.cpu_s);
        avoid_h.record(out.avoid.avoid_s);
        if out.avoid.active {
            plan_h.record(out.avoid.plan_s);
        }
        seq += 1;
        if let Some(w) = web.as_deref_mut() {
            if estop {
                w.stop_sent();
            } else {
                w.released();
            }
        }
        let (steering, duty_cycle) = (out.answer.steering, out.answer.duty_cycle);
        last_steering = steering;
        driver.on_command(t, steering, duty_cycle);
        world.command(&Command {
            seq,
            steering,
            duty_cycle,
            estimate_seq: seq,
            issue_time: Timestamp::from_secs_f64(t),
        });
        let collisions = world.stats().collisions;
        world.advance_to(t + ts);
        let new_collisions = world.stats().collisions - collisions;
        if keep_path {
            let c = world.car();
            path.push((
                [world.time(), c.x, c.y, c.yaw, c.vx, c.vy, c.yaw_rate],
                world.is_off_track(),
            ));
        }
        if let Some(slot) = scratch.as_deref_mut() {
            let st = &mut slot.step;
            st.step = seq - 1;
            st.t_s = t;
            st.driving = !estop;
            st.measured = m.to_array();
            st.latency_s = None;
            st.state = st.measured;
            st.frame_seq = 0;
            st.capture_time_ns = 0;
            rec::obstacles_into(driver.obstacles(), &mut st.obstacles);
            st.overrun = false;
            st.command = racecars_telemetry::CommandRecord {
                seq,
                steering,
                duty_cycle,
                estimate_seq: seq,
            };
            st.off_track = world.is_off_track();
            st.truth = Some(world.car().to_array());
            driver
                .filter_mut()
                .take_received(&mut st.received, &mut st.received_dropped);
            rec::fill_controller(slot, &geom, &setup.track, driver.controller(), &out);
            let ph = &mut slot.step.phases_ms;
            ph.step = step_s * 1e3;
            ph.reference = (ph.step - ph.prepare - ph.feedback - ph.avoid - ph.plan).max(0.0);
            // Lock-step: wait for the writer rather than lose a record.
            if let Some(r) = recorder.as_deref_mut()
                && let Some(mut buf) = r.slot_waiting()
            {
                buf.copy_from(slot);
                r.commit(buf);
            }
            if let Some(w) = web.as_deref_mut() {
                let laps = stats.laps();
                let counters = racecars_vcu_runtime::web::counters(0, 0, 0, 0, 0, seq, 0, 0);
                w.publish(|s| {
                    s.record.copy_from(slot);
                    s.laps.clear();
                    let n = laps.len().min(s.laps.capacity());
                    s.laps.extend_from_slice(&laps[..n]);
                    s.counters = counters;
                });
            }
        }
        driver.filter_mut().clear_received();
        if web.is_some() {
            let due = wall_start + std::time::Duration::from_secs_f64(world.time());
            if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        // The step is judged where the car really is (truth), not where the estimate says.
        let (s_true, off_true) = world.car_on_track();
        let judged = racecars_control::StepOutcome {
            s: s_true,
            offset: off_true,
            ..out
        };
        controller::record(
            &mut stats,
            world.time(),
            &judged,
            world.is_off_track(),
            new_collisions,
        );
        if let Some(w) = trace.as_deref_mut() {
            let r = driver
                .controller()
                .last_reference()
                .first()
                .copied()
                .unwrap_or_default();
            // The obstacle nearest the car (its centre), for plots of a pass.
            let nearest = world.obstacle_list().iter().min_by(|a, b| {
                let d =
                    |o: &racecars_protocol::Obstacle| (o.pose.x - car.x).hypot(o.pose.y - car.y);
                d(a).total_cmp(&d(b))
            });
            writeln!(
                w,
                "{:.3},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.5},{:.5},{:.4},{},{},{},{:.4},{},{:.5},{:.5},{},{},{},{:.5}",
                t,
                car.x,
                car.y,
                car.yaw,
                car.vx,
                car.vy,
                car.yaw_rate,
                r.x,
                r.y,
                r.vx,
                out.answer.steering,
                out.answer.duty_cycle,
                out.s,
                out.offset,
                out.e_rr,
                (out.answer.prepare_s + out.answer.feedback_s) * 1e3,
                u8::from(out.avoid.active),
                u8::from(out.avoid.blocked),
                u8::from(out.avoid.stop),
                world.gap().unwrap_or(f64::INFINITY),
                u8::from(world.is_off_track()),
                nearest.map_or(f64::NAN, |o| o.pose.x),
                nearest.map_or(f64::NAN, |o| o.pose.y),
                u8::from(braking),
                out.answer.qp_iterations,
                u8::from(out.answer.fallback),
                out.answer.border_slack_m,
            )?;
        }
        if braking {
            // Stopped, overdue, or cut by the e-stop: the run ends.
            let end = match out.finish {
                // The controller's deadline ends the braking; this only guards against a
                // controller that never answers (a non-finite state).
                _ if estop || world.time() > max_time + 600.0 => Some(BrakingEnd::Cut),
                FinishPhase::Stopped => Some(BrakingEnd::Stopped),
                FinishPhase::Overdue => Some(BrakingEnd::Overdue),
                _ => None,
            };
            if let Some(end) = end {
                if end != BrakingEnd::Stopped {
                    tracing::warn!(
                        "the braking at the end did not bring the car to a standstill ({end:?}, at {:.2} m/s): D = 0",
                        world.car().vx
                    );
                }
                stats.end_braking(end);
                break;
            }
        }
    }
    if let Some(g) = grid {
        let mut v = snapshot.with_context(|| match g.step {
            Some(k) => format!("--grid-step {k}: the run ended before that step"),
            None => "--grid-out: no step had an obstacle on the grid".to_string(),
        })?;
        v["obstacle_track"] = serde_json::json!(obstacle_track);
        std::fs::write(&g.path, serde_json::to_string(&v)?)
            .with_context(|| format!("writing {}", g.path.display()))?;
    }
    let avoidance = driver.controller().avoidance().map(|a| AvoidReport {
        stats: *a.stats(),
        avoid_ms: (&avoid_h).into(),
        plan_ms: (&plan_h).into(),
    });
    Ok(LoopResult {
        run: stats.report(),
        cpu: racecars_control::Percentiles::from(&cpu),
        fallbacks,
        sim_time: world.time(),
        min_gap_m: world.stats().min_gap_m,
        avoidance,
        path,
        calibration: calibration
            .as_ref()
            .map(crate::calibration::Calibration::report),
    })
}
