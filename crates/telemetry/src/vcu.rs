//! The VCU's and the VPU's recordings: what a service starts, fills and finishes.

use crate::foxglove::{
    CubePrimitive, LinePrimitive, Pose, SceneEntity, SceneUpdate, Vec3, record_schema, rgba,
    scene_update_schema,
};
use crate::records::{AvoidGrid, RunSpec, VcuStep, VpuFrame};
use crate::writer::{McapSink, RecordWriter, Recorder};
use crate::{
    Error, RUN_METADATA, TOPIC_AVOID, TOPIC_SCENE, TOPIC_STEP, TOPIC_TRACK, TOPIC_VPU_FRAME,
};
use std::collections::BTreeMap;
use std::path::Path;

/// Buffers in a recorder's pool: 5 s of steps at 100 Hz. The writer needs well under a
/// millisecond a step; the pool covers a stall of the disk, or of a machine whose cores are
/// all busy, of that long.
pub const POOL: usize = 500;

/// The track as drawn on `/track`.
#[derive(Debug, Clone, Default)]
pub struct TrackScene {
    /// Left border, x, y (m).
    pub left: Vec<[f64; 2]>,
    /// Right border.
    pub right: Vec<[f64; 2]>,
    /// Centre line.
    pub centre: Vec<[f64; 2]>,
    /// The global plan's line.
    pub plan: Vec<[f64; 2]>,
}

/// One pooled VCU record: the step and, when [`VcuRecord::has_grid`], the avoidance grid.
#[derive(Debug, Clone, Default)]
pub struct VcuRecord {
    /// The step.
    pub step: VcuStep,
    /// Whether `grid` belongs to this step.
    pub has_grid: bool,
    /// The grid.
    pub grid: AvoidGrid,
}

impl VcuRecord {
    /// Become a copy of `src` without allocating when the vectors have the room; the grid is
    /// copied only when `src` has one.
    pub fn copy_from(&mut self, src: &VcuRecord) {
        self.step.copy_from(&src.step);
        self.has_grid = src.has_grid;
        if src.has_grid {
            self.grid.copy_from(&src.grid);
        }
    }

    /// A record whose vectors hold a horizon of `stages` and `obstacles` obstacles and a grid
    /// of `nodes` nodes and `samples` border samples without growing.
    pub fn with_capacity(stages: usize, obstacles: usize, nodes: usize, samples: usize) -> Self {
        let mut r = VcuRecord::default();
        r.step.reference.reserve(stages);
        r.step.predicted.reserve(stages);
        r.step.obstacles.reserve(obstacles);
        r.step.received.reserve(crate::MAX_RECEIVED);
        r.grid.nodes.reserve(nodes);
        r.grid.path.reserve(samples);
        r.grid.border_left.reserve(samples);
        r.grid.border_right.reserve(samples);
        r
    }
}

/// Writes [`VcuRecord`]s: `/vcu/step`, `/vcu/avoid`, `/vcu/scene` and, every 5 s of log
/// time, `/track`.
pub struct VcuWriter {
    step: u16,
    avoid: u16,
    scene: u16,
    track_ch: u16,
    track: TrackScene,
    car: [f64; 2],
    t0_ns: u64,
    next_track_ns: u64,
    buf: Vec<u8>,
}

/// Seconds to log-time nanoseconds (negative: 0).
pub fn nanos(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        (t_s * 1e9).round() as u64
    } else {
        0
    }
}

impl VcuWriter {
    fn track_scene(&self, at_ns: u64) -> SceneUpdate {
        let mut e = SceneEntity::new("track", at_ns);
        let grey = rgba(0.85, 0.85, 0.85, 1.0);
        let t = &self.track;
        e.lines.push(LinePrimitive::planar(
            t.left.iter().copied(),
            0.0,
            true,
            grey,
        ));
        e.lines.push(LinePrimitive::planar(
            t.right.iter().copied(),
            0.0,
            true,
            grey,
        ));
        let mut centre = LinePrimitive::planar(
            t.centre.iter().copied(),
            0.0,
            true,
            rgba(0.5, 0.5, 0.5, 0.6),
        );
        centre.thickness = 0.003;
        e.lines.push(centre);
        let mut plan = LinePrimitive::planar(
            t.plan.iter().copied(),
            0.001,
            true,
            rgba(0.2, 0.6, 1.0, 0.8),
        );
        plan.thickness = 0.004;
        e.lines.push(plan);
        SceneUpdate {
            deletions: [],
            entities: vec![e],
        }
    }

    fn scene(&self, r: &VcuRecord, at_ns: u64) -> SceneUpdate {
        let s = &r.step;
        let mut car = SceneEntity::new("car", at_ns);
        car.cubes.push(CubePrimitive {
            pose: Pose::planar(s.state[0], s.state[1], 0.01, s.state[2]),
            size: Vec3 {
                x: self.car[0],
                y: self.car[1],
                z: 0.02,
            },
            color: if s.driving {
                rgba(0.9, 0.1, 0.1, 0.9)
            } else {
                rgba(0.5, 0.5, 0.5, 0.9)
            },
        });
        let mut reference = SceneEntity::new("reference", at_ns);
        reference.lines.push(LinePrimitive::planar(
            s.reference.iter().map(|p| [p[0], p[1]]),
            0.002,
            false,
            rgba(0.1, 0.8, 0.2, 1.0),
        ));
        let mut predicted = SceneEntity::new("predicted", at_ns);
        predicted.lines.push(LinePrimitive::planar(
            s.predicted.iter().map(|p| [p[0], p[1]]),
            0.003,
            false,
            rgba(1.0, 0.6, 0.0, 1.0),
        ));
        let mut obstacles = SceneEntity::new("obstacles", at_ns);
        for o in &s.obstacles {
            obstacles.cubes.push(CubePrimitive {
                pose: Pose::planar(o.x, o.y, 0.01, o.yaw),
                size: Vec3 {
                    x: o.length,
                    y: o.width,
                    z: 0.02,
                },
                color: rgba(0.3, 0.3, 0.9, 0.9),
            });
        }
        let mut avoid = SceneEntity::new("avoid", at_ns);
        if r.has_grid {
            let g = &r.grid;
            let c = rgba(0.9, 0.0, 0.9, 0.9);
            avoid.lines.push(LinePrimitive::planar(
                g.border_left.iter().copied(),
                0.002,
                false,
                c,
            ));
            avoid.lines.push(LinePrimitive::planar(
                g.border_right.iter().copied(),
                0.002,
                false,
                c,
            ));
            avoid.lines.push(LinePrimitive::planar(
                g.path.iter().copied(),
                0.002,
                false,
                rgba(0.0, 0.9, 0.9, 1.0),
            ));
            for n in g.nodes.iter().filter(|n| n[2] == 0.0) {
                avoid.cubes.push(CubePrimitive {
                    pose: Pose::planar(n[0], n[1], 0.0, 0.0),
                    size: Vec3 {
                        x: 0.01,
                        y: 0.01,
                        z: 0.005,
                    },
                    color: rgba(0.9, 0.0, 0.0, 0.7),
                });
            }
        }
        SceneUpdate {
            deletions: [],
            entities: vec![car, reference, predicted, obstacles, avoid],
        }
    }
}

impl RecordWriter<VcuRecord> for VcuWriter {
    fn write(&mut self, r: &VcuRecord, sink: &mut McapSink) -> Result<(), Error> {
        let at = self.t0_ns.saturating_add(nanos(r.step.t_s));
        if at >= self.next_track_ns {
            let scene = self.track_scene(at);
            sink.write_json(self.track_ch, at, &scene, &mut self.buf)?;
            self.next_track_ns = at.saturating_add(5_000_000_000);
        }
        sink.write_json(self.step, at, &r.step, &mut self.buf)?;
        if r.has_grid {
            sink.write_json(self.avoid, at, &r.grid, &mut self.buf)?;
        }
        let scene = self.scene(r, at);
        sink.write_json(self.scene, at, &scene, &mut self.buf)
    }
}

/// Start a VCU recording: the file, its channels, the run's files as attachments and its
/// [`RunSpec`] as metadata, and the writer thread. `t0_ns` is added to every step's `t_s` for
/// its log time (`vcu run`: the wall clock at start; `vcu simulate`: 0). `car` is the body's
/// length and width, m; `make` builds a pooled record.
pub fn start_vcu(
    path: &Path,
    spec: &RunSpec,
    track: TrackScene,
    car: [f64; 2],
    t0_ns: u64,
    make: impl Fn() -> VcuRecord,
) -> Result<Recorder<VcuRecord>, Error> {
    let mut sink = McapSink::create(path)?;
    for (role, file) in &spec.files {
        let p = Path::new(file);
        let data = std::fs::read(p).map_err(|e| Error::io(p, e))?;
        let media = if file.ends_with(".toml") {
            "application/toml"
        } else if file.ends_with(".csv") {
            "text/csv"
        } else {
            "application/octet-stream"
        };
        sink.attach(role, media, &data)?;
    }
    let json = serde_json::to_string(spec).map_err(|e| Error::json(path, e))?;
    sink.metadata(RUN_METADATA, BTreeMap::from([("json".to_string(), json)]))?;
    let scene = scene_update_schema();
    let w = VcuWriter {
        step: sink.channel(
            TOPIC_STEP,
            "racecars.VcuStep",
            &record_schema("racecars.VcuStep", "One control step of the VCU"),
        )?,
        avoid: sink.channel(
            TOPIC_AVOID,
            "racecars.AvoidGrid",
            &record_schema("racecars.AvoidGrid", "Obstacle avoidance's grid at a step"),
        )?,
        scene: sink.channel(TOPIC_SCENE, "foxglove.SceneUpdate", &scene)?,
        track_ch: sink.channel(TOPIC_TRACK, "foxglove.SceneUpdate", &scene)?,
        track,
        car,
        t0_ns,
        next_track_ns: 0,
        buf: Vec::with_capacity(64 * 1024),
    };
    sink.flush()?;
    Recorder::start(sink, w, POOL, make)
}

/// Writes [`VpuFrame`]s on `/vpu/frame`.
pub struct VpuWriter {
    frame: u16,
    t0_ns: u64,
    buf: Vec<u8>,
}

impl RecordWriter<VpuFrame> for VpuWriter {
    fn write(&mut self, r: &VpuFrame, sink: &mut McapSink) -> Result<(), Error> {
        let at = self.t0_ns.saturating_add(nanos(r.t_s));
        sink.write_json(self.frame, at, r, &mut self.buf)
    }
}

/// Name of the VPU recording's metadata record: `settings`, a line saying how it ran.
pub const VPU_METADATA: &str = "racecars.vpu";

/// Start a VPU recording (`targets`: the most targets a frame has; `settings`: how the VPU
/// runs, for the plots' titles).
pub fn start_vpu(
    path: &Path,
    t0_ns: u64,
    targets: usize,
    settings: &str,
) -> Result<Recorder<VpuFrame>, Error> {
    let mut sink = McapSink::create(path)?;
    sink.metadata(
        VPU_METADATA,
        BTreeMap::from([("settings".to_string(), settings.to_string())]),
    )?;
    let w = VpuWriter {
        frame: sink.channel(
            TOPIC_VPU_FRAME,
            "racecars.VpuFrame",
            &record_schema("racecars.VpuFrame", "One camera frame of the VPU"),
        )?,
        t0_ns,
        buf: Vec::with_capacity(8 * 1024),
    };
    sink.flush()?;
    Recorder::start(sink, w, POOL, || {
        let mut f = VpuFrame::default();
        f.targets.reserve(targets);
        f
    })
}
