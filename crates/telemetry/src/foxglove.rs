//! Foxglove's well-known `SceneUpdate` schema in JSON encoding, as far as the recordings use it
//! (cubes and lines), and the JSON Schemas written into the file. Foxglove and Lichtblick
//! recognise the schema by its name (`foxglove.SceneUpdate`) and draw it in the 3D panel; the
//! field names and enum values are those of Foxglove's published schema reference
//! (docs.foxglove.dev, "Message schemas"). The schema texts here are this project's own
//! description of the same fields.

use serde::Serialize;
use serde_json::{Value, json};

/// Time, as Foxglove's JSON encoding writes it.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Time {
    /// Seconds.
    pub sec: u32,
    /// Nanoseconds.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds.
    pub fn from_nanos(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A 3-vector (position, size); written to the micrometre.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Vec3 {
    /// x.
    #[serde(serialize_with = "micro")]
    pub x: f64,
    /// y.
    #[serde(serialize_with = "micro")]
    pub y: f64,
    /// z.
    #[serde(serialize_with = "micro")]
    pub z: f64,
}

fn micro<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(crate::records::micro(*x))
}

/// A rotation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// A pose.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Pose {
    /// Position, m.
    pub position: Vec3,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    /// At (x, y, z), turned by `yaw` about z.
    pub fn planar(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
        let (s, c) = (0.5 * yaw).sin_cos();
        Pose {
            position: Vec3 { x, y, z },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: s,
                w: c,
            },
        }
    }

    /// The identity.
    pub fn identity() -> Pose {
        Pose::planar(0.0, 0.0, 0.0, 0.0)
    }
}

/// RGBA, 0..1.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

/// A colour from its components.
pub const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A box.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CubePrimitive {
    /// Centre and orientation.
    pub pose: Pose,
    /// Size, m.
    pub size: Vec3,
    /// Colour.
    pub color: Color,
}

/// A polyline (`type` 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST).
#[derive(Debug, Clone, Serialize)]
pub struct LinePrimitive {
    /// Line type.
    #[serde(rename = "type")]
    pub kind: u8,
    /// Origin of the points.
    pub pose: Pose,
    /// Thickness, m (or pixels when scale invariant).
    pub thickness: f64,
    /// Thickness in pixels.
    pub scale_invariant: bool,
    /// The points.
    pub points: Vec<Vec3>,
    /// Colour of the whole line.
    pub color: Color,
    /// Per-point colours (unused: empty).
    pub colors: Vec<Color>,
    /// Indices (unused: empty).
    pub indices: Vec<u32>,
}

impl LinePrimitive {
    /// A strip (or a loop) through planar points at height `z`.
    pub fn planar(
        points: impl Iterator<Item = [f64; 2]>,
        z: f64,
        closed: bool,
        color: Color,
    ) -> Self {
        LinePrimitive {
            kind: u8::from(closed),
            pose: Pose::identity(),
            thickness: 0.008,
            scale_invariant: false,
            points: points.map(|[x, y]| Vec3 { x, y, z }).collect(),
            color,
            colors: Vec::new(),
            indices: Vec::new(),
        }
    }
}

/// Foxglove's `KeyValuePair`.
#[derive(Debug, Clone, Serialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// A drawable entity: the fields Foxglove's SceneEntity has; arrays not used are empty.
#[derive(Debug, Clone, Serialize)]
pub struct SceneEntity {
    /// Its time.
    pub timestamp: Time,
    /// Frame of reference (`track`: the track's coordinates).
    pub frame_id: &'static str,
    /// Replaces the earlier entity of the same id on the same topic.
    pub id: &'static str,
    /// Removed after this long (0: kept until replaced).
    pub lifetime: Time,
    /// Follows its frame.
    pub frame_locked: bool,
    /// Metadata.
    pub metadata: Vec<KeyValue>,
    /// Arrows (unused).
    pub arrows: [(); 0],
    /// Boxes.
    pub cubes: Vec<CubePrimitive>,
    /// Spheres (unused).
    pub spheres: [(); 0],
    /// Cylinders (unused).
    pub cylinders: [(); 0],
    /// Lines.
    pub lines: Vec<LinePrimitive>,
    /// Triangles (unused).
    pub triangles: [(); 0],
    /// Texts (unused).
    pub texts: [(); 0],
    /// Models (unused).
    pub models: [(); 0],
}

impl SceneEntity {
    /// An empty entity in the track frame.
    pub fn new(id: &'static str, at_ns: u64) -> SceneEntity {
        SceneEntity {
            timestamp: Time::from_nanos(at_ns),
            frame_id: FRAME,
            id,
            lifetime: Time::default(),
            frame_locked: false,
            metadata: Vec::new(),
            arrows: [],
            cubes: Vec::new(),
            spheres: [],
            cylinders: [],
            lines: Vec::new(),
            triangles: [],
            texts: [],
            models: [],
        }
    }
}

/// Foxglove's `SceneUpdate` (no deletions: every entity is replaced by id).
#[derive(Debug, Clone, Serialize)]
pub struct SceneUpdate {
    /// Deletions (unused).
    pub deletions: [(); 0],
    /// The entities.
    pub entities: Vec<SceneEntity>,
}

/// The frame every entity is in: the track's coordinates (x, y in m, z up).
pub const FRAME: &str = "track";

fn num() -> Value {
    json!({ "type": "number" })
}

fn int() -> Value {
    json!({ "type": "integer", "minimum": 0 })
}

fn obj(props: &[(&str, Value)]) -> Value {
    let mut p = serde_json::Map::new();
    for (k, v) in props {
        p.insert((*k).to_string(), v.clone());
    }
    json!({ "type": "object", "properties": p })
}

fn arr(items: Value) -> Value {
    json!({ "type": "array", "items": items })
}

/// The JSON Schema of `foxglove.SceneUpdate` as this project writes it.
pub fn scene_update_schema() -> Value {
    let time = obj(&[("sec", int()), ("nsec", int())]);
    let vec3 = obj(&[("x", num()), ("y", num()), ("z", num())]);
    let quat = obj(&[("x", num()), ("y", num()), ("z", num()), ("w", num())]);
    let pose = obj(&[("position", vec3.clone()), ("orientation", quat)]);
    let color = obj(&[("r", num()), ("g", num()), ("b", num()), ("a", num())]);
    let cube = obj(&[
        ("pose", pose.clone()),
        ("size", vec3.clone()),
        ("color", color.clone()),
    ]);
    let line = obj(&[
        (
            "type",
            json!({ "type": "integer", "enum": [0, 1, 2],
                    "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST" }),
        ),
        ("pose", pose),
        ("thickness", num()),
        ("scale_invariant", json!({ "type": "boolean" })),
        ("points", arr(vec3)),
        ("color", color.clone()),
        ("colors", arr(color)),
        ("indices", arr(int())),
    ]);
    let kv = obj(&[
        ("key", json!({ "type": "string" })),
        ("value", json!({ "type": "string" })),
    ]);
    let any = arr(json!({ "type": "object" }));
    let entity = obj(&[
        ("timestamp", time.clone()),
        ("frame_id", json!({ "type": "string" })),
        ("id", json!({ "type": "string" })),
        ("lifetime", time.clone()),
        ("frame_locked", json!({ "type": "boolean" })),
        ("metadata", arr(kv)),
        ("arrows", any.clone()),
        ("cubes", arr(cube)),
        ("spheres", any.clone()),
        ("cylinders", any.clone()),
        ("lines", arr(line)),
        ("triangles", any.clone()),
        ("texts", any.clone()),
        ("models", any),
    ]);
    let deletion = obj(&[
        ("timestamp", time),
        ("type", json!({ "type": "integer", "enum": [0, 1] })),
        ("id", json!({ "type": "string" })),
    ]);
    let mut s = obj(&[("deletions", arr(deletion)), ("entities", arr(entity))]);
    s["title"] = json!("foxglove.SceneUpdate");
    s["description"] = json!("An update to the entities of a 3D scene (Foxglove's SceneUpdate)");
    s
}

/// A permissive JSON Schema for one of this project's own record types (`racecars.*`): an
/// object; the fields are documented in `racecars_telemetry::records`.
pub fn record_schema(title: &str, description: &str) -> Value {
    json!({ "type": "object", "title": title, "description": description })
}
