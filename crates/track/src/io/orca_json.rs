//! The ORCA layout of alexliniger/MPCC (`C++/Params/track.json`): arrays
//! `X, Y` (centre), `X_i, Y_i` (inner border), `X_o, Y_o` (outer border).

use serde::Deserialize;

use crate::Vec2;
use crate::data::TrackData;
use crate::error::{Locator, Side, TrackError};

#[derive(Deserialize)]
#[allow(non_snake_case)]
struct OrcaTrack {
    X: Vec<f64>,
    Y: Vec<f64>,
    X_i: Vec<f64>,
    Y_i: Vec<f64>,
    X_o: Vec<f64>,
    Y_o: Vec<f64>,
}

/// Imports the ORCA JSON track.
///
/// The driving direction is the array order (the MPCC code starts the car at
/// point 0 heading to point 1); the loop closes implicitly. The widths are
/// the distances between each centre point and its paired border points
/// (the conversion of tests/data/peers/README.md). Which border is right and
/// which left is decided from the geometry, not from the names: with the
/// central-difference tangent t_i, a border point b is on the left when
/// t_i x (b - c_i) > 0. The side that most points of the inner array are on
/// is the inner array's side; a point where a border is on the other side
/// (or both are on the same side) is an error naming its index.
pub fn parse_orca_json(text: &str, source_name: &str) -> Result<TrackData, TrackError> {
    let file = || source_name.to_string();
    let t: OrcaTrack = serde_json::from_str(text).map_err(|e| TrackError::Json {
        file: file(),
        message: e.to_string(),
    })?;
    let n = t.X.len();
    for (key, len) in [
        ("Y", t.Y.len()),
        ("X_i", t.X_i.len()),
        ("Y_i", t.Y_i.len()),
        ("X_o", t.X_o.len()),
        ("Y_o", t.Y_o.len()),
    ] {
        if len != n {
            return Err(TrackError::Json {
                file: file(),
                message: format!("key {key} has {len} values, X has {n}"),
            });
        }
    }
    if n < 4 {
        return Err(TrackError::TooFewPoints {
            file: file(),
            count: n,
        });
    }
    let centre: Vec<Vec2> = (0..n).map(|i| Vec2::new(t.X[i], t.Y[i])).collect();
    let inner: Vec<Vec2> = (0..n).map(|i| Vec2::new(t.X_i[i], t.Y_i[i])).collect();
    let outer: Vec<Vec2> = (0..n).map(|i| Vec2::new(t.X_o[i], t.Y_o[i])).collect();
    let cross = |i: usize, b: Vec2| {
        let tan = centre[(i + 1) % n] - centre[(i + n - 1) % n];
        let d = b - centre[i];
        tan.x * d.y - tan.y * d.x
    };
    let inner_left = (0..n).filter(|&i| cross(i, inner[i]) > 0.0).count();
    let inner_side = if 2 * inner_left >= n {
        Side::Left
    } else {
        Side::Right
    };
    let side_of = |c: f64| if c > 0.0 { Side::Left } else { Side::Right };
    let mut data = TrackData {
        name: source_name.to_string(),
        points: centre.clone(),
        width_right: Vec::with_capacity(n),
        width_left: Vec::with_capacity(n),
        origins: (0..n).map(Locator::Index).collect(),
    };
    for i in 0..n {
        let ci = cross(i, inner[i]);
        let co = cross(i, outer[i]);
        if side_of(ci) != inner_side || ci == 0.0 {
            return Err(TrackError::BorderSide {
                file: file(),
                at: Locator::Index(i),
                array: "X_i",
                side: side_of(ci),
            });
        }
        if side_of(co) == inner_side || co == 0.0 {
            return Err(TrackError::BorderSide {
                file: file(),
                at: Locator::Index(i),
                array: "X_o",
                side: side_of(co),
            });
        }
        let wi = (inner[i] - centre[i]).norm();
        let wo = (outer[i] - centre[i]).norm();
        let (wr, wl) = match inner_side {
            Side::Left => (wo, wi),
            Side::Right => (wi, wo),
        };
        data.width_right.push(wr);
        data.width_left.push(wl);
    }
    Ok(data)
}
