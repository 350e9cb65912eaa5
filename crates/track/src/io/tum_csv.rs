//! The TUM racetrack-database CSV: `# x_m,y_m,w_tr_right_m,w_tr_left_m`.

use std::fmt::Write as _;

use crate::Vec2;
use crate::data::TrackData;
use crate::error::{Locator, Side, TrackError};

/// The header line [`write_tum_csv`] writes.
pub const TUM_HEADER: &str = "# x_m,y_m,w_tr_right_m,w_tr_left_m";

/// Parses the TUM racetrack-database CSV.
///
/// Lines starting with `#` are comments (the header is one), blank lines are
/// skipped, fields are separated by commas and may carry spaces. Rows have
/// 4 fields `x, y, w_right, w_left` (metres; widths from the centre to the
/// right/left border along the normal, relative to the driving direction =
/// row order), or, as in the TUM importer, 3 fields `x, y, w_total` (split
/// in half) or 5 fields `x, y, z, w_right, w_left` (z ignored); the first row
/// fixes the count for the file. The loop closes implicitly (the last point
/// is not a copy of the first; one that is gets dropped with a warning when
/// the track is built).
///
/// Errors name `source_name` and the 1-based line number in the text
/// (header and comment lines included, as an editor shows it).
pub fn parse_tum_csv(text: &str, source_name: &str) -> Result<TrackData, TrackError> {
    let file = || source_name.to_string();
    let mut data = TrackData {
        name: source_name.to_string(),
        points: Vec::new(),
        width_right: Vec::new(),
        width_left: Vec::new(),
        origins: Vec::new(),
    };
    let mut columns: Option<(usize, usize)> = None;
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut values = [0.0; 5];
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let found = trimmed.split(',').count();
        let expected = match columns {
            None => {
                if !(3..=5).contains(&found) {
                    return Err(TrackError::ColumnCount {
                        file: file(),
                        line,
                        found,
                        expected: "3 (x, y, total width), 4 (x, y, right width, left width) \
                                   or 5 (x, y, z, right width, left width)"
                            .into(),
                    });
                }
                columns = Some((found, line));
                found
            }
            Some((count, first_line)) => {
                if found != count {
                    return Err(TrackError::ColumnCount {
                        file: file(),
                        line,
                        found,
                        expected: format!("{count}, as on line {first_line}"),
                    });
                }
                count
            }
        };
        for (k, field) in trimmed.split(',').enumerate() {
            let field = field.trim();
            match field.parse::<f64>() {
                Ok(v) if v.is_finite() => values[k] = v,
                _ => {
                    return Err(TrackError::NotANumber {
                        file: file(),
                        line,
                        column: k + 1,
                        text: field.to_string(),
                    });
                }
            }
        }
        let (wr, wl) = match expected {
            3 => (0.5 * values[2], 0.5 * values[2]),
            4 => (values[2], values[3]),
            _ => (values[3], values[4]),
        };
        let at = Locator::Line(line);
        for (side, w) in [(Side::Right, wr), (Side::Left, wl)] {
            if w <= 0.0 {
                return Err(TrackError::NonPositiveWidth {
                    file: file(),
                    at,
                    side,
                    value: w,
                });
            }
        }
        data.points.push(Vec2::new(values[0], values[1]));
        data.width_right.push(wr);
        data.width_left.push(wl);
        data.origins.push(at);
    }
    Ok(data)
}

/// Writes track data as TUM CSV (4 columns, the [`TUM_HEADER`] line, 6
/// decimals = 1 micrometre, `\n` line ends, last point not repeated).
pub fn write_tum_csv(data: &TrackData) -> String {
    let mut out = String::with_capacity(48 * (data.points.len() + 1));
    out.push_str(TUM_HEADER);
    out.push('\n');
    for ((p, wr), wl) in data
        .points
        .iter()
        .zip(&data.width_right)
        .zip(&data.width_left)
    {
        // Writing into a String cannot fail.
        let _ = writeln!(out, "{:.6},{:.6},{:.6},{:.6}", p.x, p.y, wr, wl);
    }
    out
}
