//! Reading and writing track files: the TUM racetrack-database CSV and the
//! ORCA (alexliniger/MPCC) JSON layout. Parsers take text; `from_file` and
//! `read_track_data` are the thin file wrappers.

mod orca_json;
mod tum_csv;

pub use orca_json::parse_orca_json;
pub use tum_csv::{TUM_HEADER, parse_tum_csv, write_tum_csv};

use std::path::Path;

use crate::data::TrackData;
use crate::error::TrackError;
use crate::options::TrackOptions;
use crate::track::{LoadedTrack, Track};

/// Reads a track file, choosing the format by extension: `.csv` (TUM) or
/// `.json` (ORCA), case-insensitive.
pub fn read_track_data(path: impl AsRef<Path>) -> Result<TrackData, TrackError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let parse: fn(&str, &str) -> Result<TrackData, TrackError> = match ext.as_deref() {
        Some("csv") => parse_tum_csv,
        Some("json") => parse_orca_json,
        _ => return Err(TrackError::UnknownFormat { file: name }),
    };
    let text = std::fs::read_to_string(path).map_err(|e| TrackError::Io {
        file: name.clone(),
        message: e.to_string(),
    })?;
    parse(&text, &name)
}

impl Track {
    /// Parses TUM CSV text and builds the track (default options).
    pub fn from_tum_csv(text: &str, source_name: &str) -> Result<LoadedTrack, TrackError> {
        Self::from_data(parse_tum_csv(text, source_name)?)
    }
}

/// Reads and builds a track with the default options (see
/// [`Track::build`]).
pub fn from_file(path: impl AsRef<Path>) -> Result<LoadedTrack, TrackError> {
    from_file_with(path, &TrackOptions::default())
}

/// Reads and builds a track with the given options.
pub fn from_file_with(
    path: impl AsRef<Path>,
    options: &TrackOptions,
) -> Result<LoadedTrack, TrackError> {
    Track::build(read_track_data(path)?, options)
}
