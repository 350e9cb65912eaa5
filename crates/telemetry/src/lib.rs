//! Telemetry of the racecars services: MCAP recordings that Foxglove (or Lichtblick) opens
//! as they are, read back for replay, reports and CSV export.
//!
//! # The file (the contract a reader may rely on)
//! An MCAP file, zstd-compressed chunks, every channel JSON-encoded (`message_encoding` =
//! `json`, schema encoding `jsonschema`). Log times are ns: `vcu run` and `vpu run` the wall
//! clock (Unix epoch), `vcu simulate` the simulated time from 0. Channels:
//!
//! | topic | schema | what | rate |
//! | --- | --- | --- | --- |
//! | `/vcu/step` | `racecars.VcuStep` | [`records::VcuStep`]: estimate, compensated state, command, reference and NMPC prediction over the horizon, obstacles, phase times, statuses | every control step |
//! | `/vcu/avoid` | `racecars.AvoidGrid` | [`records::AvoidGrid`]: the obstacle grid, the new path, the narrowed borders | steps with a threat |
//! | `/vcu/scene` | `foxglove.SceneUpdate` | the car's box (`car`), reference (`reference`), prediction (`predicted`), obstacles (`obstacles`), narrowed borders and occupied nodes (`avoid`) | every control step |
//! | `/track` | `foxglove.SceneUpdate` | borders, centre line and planned line (`track`) | at start and every 5 s of log time |
//! | `/vpu/frame` | `racecars.VpuFrame` | [`records::VpuFrame`]: per-frame detections and phase times | every camera frame |
//!
//! Entities are in the frame `track` (x, y in m, z up). The attachments `track`, `car`,
//! `preset`, `planner` and `avoid` are the configuration files a VCU run used, and the
//! metadata record `racecars.run` (key `json`) is a [`records::RunSpec`]: together they let
//! `vcu replay` rebuild the controller.
//!
//! # Never in the control step's way
//! [`writer::Recorder`] hands records to a writer thread through a fixed pool of buffers: no
//! allocation and no blocking on the control thread; a record with no free buffer is dropped
//! and counted. Chunks are flushed at least every 0.5 s, so a killed process leaves a file
//! readable up to its last complete chunk ([`reader::Recording::truncated`] says so).
#![warn(missing_docs)]

pub mod csv;
pub mod foxglove;
pub mod reader;
pub mod records;
pub mod vcu;
pub mod writer;

pub use reader::Recording;
pub use records::{
    AvoidGrid, CommandRecord, MAX_RECEIVED, ObstacleRecord, PhaseTimes, ReceivedEstimate, RunSpec,
    VcuStep, VpuFrame,
};
pub use writer::{McapSink, RecordSummary, RecordWriter, Recorder};

/// Topic of the VCU's steps.
pub const TOPIC_STEP: &str = "/vcu/step";
/// Topic of the avoidance grids.
pub const TOPIC_AVOID: &str = "/vcu/avoid";
/// Topic of the VCU's scene.
pub const TOPIC_SCENE: &str = "/vcu/scene";
/// Topic of the track's scene.
pub const TOPIC_TRACK: &str = "/track";
/// Topic of the VPU's frames.
pub const TOPIC_VPU_FRAME: &str = "/vpu/frame";
/// Name of the metadata record holding the [`RunSpec`].
pub const RUN_METADATA: &str = "racecars.run";

/// What can go wrong writing or reading a recording.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The MCAP library refused.
    #[error("{path}: MCAP: {message}")]
    Mcap {
        /// The file.
        path: String,
        /// Its message.
        message: String,
    },
    /// A record could not be (de)serialised.
    #[error("{path}: JSON: {message}")]
    Json {
        /// The file.
        path: String,
        /// Its message.
        message: String,
    },
    /// The file is not what it should be.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// The writer thread could not start or died.
    #[error("recorder thread: {0}")]
    Thread(String),
    /// The recorder has already stopped.
    #[error("the recorder has stopped")]
    Stopped,
}

impl Error {
    fn io(path: &std::path::Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.display().to_string(),
            source,
        }
    }

    fn mcap(path: &std::path::Path, e: mcap::McapError) -> Error {
        Error::Mcap {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }

    fn json(path: &std::path::Path, e: serde_json::Error) -> Error {
        Error::Json {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}
