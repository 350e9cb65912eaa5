//! `--record FILE.mcap` of `vcu run` and `vcu simulate`: what a step writes into its pooled
//! record (see `racecars_telemetry` for the file's channels), and the recording's start.
//! Filling a record copies into vectors sized at start: nothing is allocated per step.

use crate::setup::Setup;
use anyhow::{Context, Result};
use racecars_control::{Controller, StepOutcome, Tracker};
use racecars_telemetry::vcu::{TrackScene, VcuRecord};
use racecars_telemetry::{ObstacleRecord, Recorder, RunSpec};
use std::path::Path;

/// A recording's options beyond the setup.
pub struct SpecArgs<'a> {
    /// `run` or `simulate`.
    pub command: &'a str,
    /// `slip` or `kinematic`.
    pub model: &'a str,
    /// Replanning every step.
    pub replan: bool,
    /// `--speed`.
    pub constant_speed: Option<f64>,
}

/// How a run was set up, for `vcu replay`.
fn run_spec(setup: &Setup, a: &SpecArgs<'_>) -> RunSpec {
    RunSpec {
        command: a.command.into(),
        model: a.model.into(),
        preset: setup.preset.name.clone(),
        replan: a.replan,
        avoid: setup.avoid.is_some(),
        constant_speed_mps: a.constant_speed,
        files: setup
            .files
            .iter()
            .map(|(r, p)| ((*r).to_string(), p.display().to_string()))
            .collect(),
        command_line: std::env::args().collect::<Vec<_>>().join(" "),
        estimator: setup
            .estimator
            .map(|c| serde_json::to_value(c).expect("settings are plain numbers")),
    }
}

/// The track's borders, centre line and the global plan, every 2.5 cm.
pub fn track_scene(setup: &Setup) -> TrackScene {
    let t = &setup.track;
    let n = (t.length() / 0.025).ceil().max(3.0) as usize;
    let mut scene = TrackScene::default();
    for i in 0..n {
        let smp = t.sample(i as f64 * t.length() / n as f64);
        let (r, l, c) = (smp.point_at(0.0), smp.point_at(1.0), smp.position);
        scene.right.push([r.x, r.y]);
        scene.left.push([l.x, l.y]);
        scene.centre.push([c.x, c.y]);
    }
    scene.plan = setup.plan.points.iter().map(|p| [p.x, p.y]).collect();
    scene
}

/// A record sized for this setup: a horizon of `horizon` stages, the most obstacles, the
/// avoidance's grid.
pub fn new_record(setup: &Setup, horizon: usize) -> VcuRecord {
    let (nodes, samples) = setup.avoid.as_ref().map_or((0, 0), |a| {
        (
            a.lines * a.nodes,
            setup.planner_config.horizon.samples.max(a.lines),
        )
    });
    VcuRecord::with_capacity(horizon + 1, racecars_avoid::MAX_OBSTACLES, nodes, samples)
}

/// Start recording the run `how` describes to `path`; `t0_ns` is the log time of t = 0.
pub fn start(
    path: &Path,
    setup: &Setup,
    how: &SpecArgs<'_>,
    t0_ns: u64,
) -> Result<Recorder<VcuRecord>> {
    let spec = run_spec(setup, how);
    let body = [setup.car.body.length_m, setup.car.body.width_m];
    racecars_telemetry::vcu::start_vcu(path, &spec, track_scene(setup), body, t0_ns, || {
        new_record(setup, setup.preset.horizon)
    })
    .with_context(|| format!("--record {}", path.display()))
}

/// Start the web view of this setup on `addr` (loopback only unless `insecure`) and print its
/// address and e-stop token on stderr, with `note` after them.
pub fn start_web(
    setup: &Setup,
    addr: std::net::SocketAddr,
    insecure: bool,
    note: &str,
) -> Result<crate::web::Publisher> {
    anyhow::ensure!(
        addr.ip().is_loopback() || insecure,
        "--web {addr}: not a loopback address; the page shows the car and its stop needs only \
         the token printed here: pass --insecure to serve it to the network"
    );
    let (view, publisher) = crate::web::start(
        addr,
        &track_scene(setup),
        [setup.car.body.length_m, setup.car.body.width_m],
        setup.preset.sample_time_s,
        || new_record(setup, setup.preset.horizon),
    )?;
    eprintln!(
        "vcu: web view on http://{}/ (e-stop token {}){note}",
        view.addr, view.token
    );
    Ok(publisher)
}

/// The obstacles as recorded.
pub fn obstacles_into(obstacles: &[racecars_avoid::ObstacleState], out: &mut Vec<ObstacleRecord>) {
    out.clear();
    out.extend(obstacles.iter().map(|o| ObstacleRecord {
        id: o.id,
        x: o.x,
        y: o.y,
        yaw: o.yaw,
        vx: o.vx,
        vy: o.vy,
        length: o.length,
        width: o.width,
    }));
}

/// The recorded obstacles as the controller takes them.
pub fn obstacles_from(recorded: &[ObstacleRecord], out: &mut Vec<racecars_avoid::ObstacleState>) {
    out.clear();
    out.extend(recorded.iter().map(|o| racecars_avoid::ObstacleState {
        id: o.id,
        x: o.x,
        y: o.y,
        yaw: o.yaw,
        vx: o.vx,
        vy: o.vy,
        length: o.length,
        width: o.width,
    }));
}

/// What drawing the narrowed borders needs: the planner's horizon samples and the margin.
#[derive(Debug, Clone, Copy)]
pub struct BorderGeometry {
    /// Samples of the planner's horizon.
    pub samples: usize,
    /// Their spacing, m.
    pub spacing_m: f64,
    /// Half the car's width plus the planner's safety margin, m.
    pub margin_m: f64,
}

impl BorderGeometry {
    /// The setup's.
    pub fn of(setup: &Setup) -> BorderGeometry {
        let pc = &setup.planner_config;
        BorderGeometry {
            samples: pc.horizon.samples,
            spacing_m: pc.horizon.spacing_m,
            margin_m: 0.5 * setup.limits.car_width + pc.geometry.safety_margin_m,
        }
    }
}

/// What the controller made of a step: outcome, reference, prediction and, when avoidance
/// acted, its grid and narrowed borders.
pub fn fill_controller<T: Tracker>(
    rec: &mut VcuRecord,
    geom: &BorderGeometry,
    track: &racecars_track::Track,
    ctl: &Controller<T>,
    out: &StepOutcome,
) {
    let s = &mut rec.step;
    s.s_m = out.s;
    s.offset_m = out.offset;
    s.e_rr_m = out.e_rr;
    s.v_ref_mps = out.v_ref;
    s.qp_iterations = out.answer.qp_iterations;
    s.fallback = out.answer.fallback;
    s.avoid_active = out.avoid.active;
    s.avoid_blocked = out.avoid.blocked;
    s.avoid_stop = out.avoid.stop;
    s.finishing = out.finish != racecars_control::FinishPhase::Off;
    s.phases_ms.prepare = out.answer.prepare_s * 1e3;
    s.phases_ms.feedback = out.answer.feedback_s * 1e3;
    s.phases_ms.avoid = out.avoid.avoid_s * 1e3;
    s.phases_ms.plan = out.avoid.plan_s * 1e3;
    s.reference.clear();
    let cap = s.reference.capacity();
    s.reference.extend(
        ctl.last_reference()
            .iter()
            .take(cap)
            .map(|p| [p.x, p.y, p.phi, p.vx]),
    );
    s.predicted.clear();
    let t = ctl.tracker();
    let cap = s.predicted.capacity();
    s.predicted
        .extend((0..=t.horizon()).take(cap).map_while(|k| t.predicted(k)));
    rec.has_grid = false;
    let Some(a) = ctl.avoidance().filter(|_| out.avoid.active) else {
        return;
    };
    let av = a.avoider();
    let g = &mut rec.grid;
    if g.nodes.capacity() == 0 {
        return;
    }
    rec.has_grid = true;
    let n = av.config().nodes;
    g.step = rec.step.step;
    g.t_s = rec.step.t_s;
    g.nodes_per_line = n as u32;
    g.nodes.clear();
    g.path.clear();
    for (k, line) in av.lines().iter().enumerate() {
        for j in 0..n {
            let p = av.node_positions()[k * n + j];
            if g.nodes.len() < g.nodes.capacity() {
                g.nodes
                    .push([p.x, p.y, f64::from(u8::from(line.free & (1 << j) != 0))]);
            }
        }
        if k < av.outcome().path_lines && g.path.len() < g.path.capacity() {
            let p = av.node_positions()[k * n + line.path_node];
            g.path.push([p.x, p.y]);
        }
    }
    let margin = geom.margin_m;
    g.border_left.clear();
    g.border_right.clear();
    let samples = geom.samples.min(g.border_left.capacity());
    for i in 0..samples {
        let smp = track.sample(out.s + i as f64 * geom.spacing_m);
        let w = smp.width_left + smp.width_right;
        let (mut lo, mut hi) = (margin / w, 1.0 - margin / w);
        if let Some(nw) = av.outcome().narrowings.iter().find(|nw| nw.index == i) {
            (lo, hi) = (nw.lo, nw.hi);
        }
        let (r, l) = (smp.point_at(lo), smp.point_at(hi));
        g.border_right.push([r.x, r.y]);
        g.border_left.push([l.x, l.y]);
    }
}

/// Print what a recording wrote on stderr, and fail loudly if records were lost or the
/// writer failed.
pub fn finish(rec: Recorder<VcuRecord>, path: &Path) -> Result<racecars_telemetry::RecordSummary> {
    let failure = rec.failure();
    let s = rec
        .finish()
        .with_context(|| format!("--record {}", path.display()))?;
    eprintln!(
        "recorded {} steps ({} messages, {:.1} MB) to {}; {} dropped",
        s.records,
        s.messages,
        s.bytes as f64 / 1e6,
        path.display(),
        s.dropped
    );
    if let Some(f) = failure {
        anyhow::bail!("--record {}: the writer failed: {f}", path.display());
    }
    Ok(s)
}
