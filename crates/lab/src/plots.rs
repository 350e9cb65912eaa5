//! The plots of `vcu plot`: a run's path over the track's borders with the plan, and its
//! speed over time, from the CSV of `vcu simulate --trace` or a `racecars-sim --log` file with
//! the raceline of `vcu plan --out` (the planned speed is the raceline's at the raceline point
//! nearest the car); a race's cars ([`plot_race`]); a minimum-time optimum
//! ([`plot_optimum`]); an avoidance grid as a third panel. The font is registered by
//! [`crate::charts::register_font`].

use crate::charts::register_font;
use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use std::path::Path;

/// One row of the trace: what the plot needs.
pub struct Row {
    t: f64,
    x: f64,
    y: f64,
    vx: f64,
    x_ref: f64,
    y_ref: f64,
    v_ref: f64,
}

/// The named columns of a CSV file whose header line names them (a leading `# ` allowed);
/// other `#` lines are comments.
fn read_columns(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut header: Option<(Vec<usize>, usize)> = None;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        let Some((cols, _)) = &header else {
            let fields: Vec<&str> = line
                .trim_start_matches('#')
                .trim()
                .split(',')
                .map(str::trim)
                .collect();
            if names.iter().all(|n| fields.contains(n)) {
                let idx = names
                    .iter()
                    .map(|n| fields.iter().position(|f| f == n).unwrap_or(0))
                    .collect();
                header = Some((idx, i));
            }
            continue;
        };
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let mut row = Vec::with_capacity(cols.len());
        for &c in cols {
            let v = f
                .get(c)
                .with_context(|| format!("{}: line {}: too few columns", path.display(), i + 1))?;
            row.push(v.trim().parse::<f64>().with_context(|| {
                format!("{}: line {}: not a number: {v:?}", path.display(), i + 1)
            })?);
        }
        rows.push(row);
    }
    if header.is_none() {
        bail!(
            "{}: no header line with the columns {}",
            path.display(),
            names.join(", ")
        );
    }
    if rows.len() < 2 {
        bail!("{}: fewer than 2 rows", path.display());
    }
    Ok(rows)
}

/// The rows of a `vcu simulate --trace` CSV.
pub fn read_trace(path: &Path) -> Result<Vec<Row>> {
    let cols = [
        "t_s",
        "x_m",
        "y_m",
        "vx_mps",
        "x_ref_m",
        "y_ref_m",
        "v_ref_mps",
    ];
    Ok(read_columns(path, &cols)?
        .into_iter()
        .map(|r| Row {
            t: r[0],
            x: r[1],
            y: r[2],
            vx: r[3],
            x_ref: r[4],
            y_ref: r[5],
            v_ref: r[6],
        })
        .collect())
}

/// A simulator log and a raceline as trace rows: the planned point of each row is the raceline
/// point nearest the car.
pub fn read_log(log: &Path, raceline: &Path) -> Result<Vec<Row>> {
    let line = read_columns(raceline, &["x_m", "y_m", "vx_mps"])?;
    Ok(read_columns(log, &["t_s", "x_m", "y_m", "vx_mps"])?
        .into_iter()
        .map(|r| {
            let q = line
                .iter()
                .min_by(|a, b| {
                    let d = |p: &Vec<f64>| (p[0] - r[1]).powi(2) + (p[1] - r[2]).powi(2);
                    d(a).total_cmp(&d(b))
                })
                .map_or([r[1], r[2], r[3]], |p| [p[0], p[1], p[2]]);
            Row {
                t: r[0],
                x: r[1],
                y: r[2],
                vx: r[3],
                x_ref: q[0],
                y_ref: q[1],
                v_ref: q[2],
            }
        })
        .collect())
}

/// The four corners of a box (x, y, yaw, length, width), closed.
fn box_outline(b: &[f64]) -> Vec<(f64, f64)> {
    let (x, y, yaw, l, w) = (b[0], b[1], b[2], 0.5 * b[3], 0.5 * b[4]);
    let (s, c) = yaw.sin_cos();
    let p = |a: f64, d: f64| (x + a * c - d * s, y + a * s + d * c);
    vec![p(l, w), p(l, -w), p(-l, -w), p(-l, w), p(l, w)]
}

/// Points `[[x, y], ...]` of a JSON array.
fn points(v: &serde_json::Value, key: &str) -> Result<Vec<(f64, f64)>> {
    let a = v[key]
        .as_array()
        .with_context(|| format!("grid file: no `{key}` list"))?;
    a.iter()
        .map(|p| match (p[0].as_f64(), p[1].as_f64()) {
            (Some(x), Some(y)) => Ok((x, y)),
            _ => bail!("grid file: `{key}`: not a list of [x, y]"),
        })
        .collect()
}

/// Boxes `[[x, y, yaw, length, width], ...]` (from index `from` of each row) of a JSON array.
fn boxes(v: &serde_json::Value, key: &str, from: usize) -> Result<Vec<Vec<f64>>> {
    let a = v[key]
        .as_array()
        .with_context(|| format!("grid file: no `{key}` list"))?;
    a.iter()
        .map(|b| {
            let r: Option<Vec<f64>> = (from..from + 5).map(|i| b[i].as_f64()).collect();
            r.with_context(|| format!("grid file: `{key}`: not a list of boxes"))
        })
        .collect()
}

/// Draw the run `rows` on `track` into `out`.
/// The track's borders and the path panel's extent (equal scales on both axes for a panel of
/// `w` x `h` pixels); the font registered and the output's folder made.
#[allow(clippy::type_complexity)]
fn frame(
    track: &Path,
    out: &Path,
    font: &Path,
    w: u32,
    h_path: u32,
) -> Result<(
    racecars_track::Track,
    Vec<(f64, f64)>,
    Vec<(f64, f64)>,
    (f64, f64, f64, f64),
)> {
    let track = racecars_track::from_file(track)?.track;
    register_font(font)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let n = 600;
    let border = |f: &dyn Fn(f64) -> racecars_track::Vec2| -> Vec<(f64, f64)> {
        (0..=n)
            .map(|i| {
                let p = f(track.length() * i as f64 / n as f64);
                (p.x, p.y)
            })
            .collect()
    };
    let right = border(&|s| track.border_right(s));
    let left = border(&|s| track.border_left(s));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in right.iter().chain(&left) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0);
    // Equal scales on both axes: widen the narrower span to the plot area's aspect ratio
    // (the area is the image less the label areas and margins).
    let aspect = f64::from(w - 80) / f64::from(h_path - 95);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (mut hx, mut hy) = (0.5 * (x1 - x0) + pad, 0.5 * (y1 - y0) + pad);
    if hx / hy > aspect {
        hy = hx / aspect;
    } else {
        hx = hy * aspect;
    }
    Ok((track, right, left, (cx - hx, cx + hx, cy - hy, cy + hy)))
}

/// The colour of car `k` in a race plot.
fn car_colour(k: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(20, 90, 200),
        RGBColor(40, 170, 40),
        RGBColor(230, 160, 20),
        RGBColor(200, 40, 180),
        RGBColor(220, 30, 30),
        RGBColor(20, 180, 190),
        RGBColor(120, 80, 40),
        RGBColor(90, 90, 90),
    ];
    C[k % C.len()]
}

/// A race's plot: every car's path over the track, and its speed over time.
pub fn plot_race(csv: &Path, track: &Path, out: &Path, font: &Path) -> Result<()> {
    let rows = read_columns(csv, &["t_s", "car", "x_m", "y_m", "vx_mps"])?;
    let cols: Vec<Vec<f64>> = (0..5)
        .map(|j| rows.iter().map(|r| r[j]).collect())
        .collect();
    let (w, h_path) = (1400u32, 900u32);
    let (_, right, left, (x0, x1, y0, y1)) = frame(track, out, font, w, h_path)?;
    if let Some(i) = cols[1].iter().position(|&c| {
        !(c.fract() == 0.0 && (0.0..racecars_protocol::MAX_CARS as f64).contains(&c))
    }) {
        bail!(
            "{}: data row {}: `car` must be a car id in 0..{}, got {}",
            csv.display(),
            i + 1,
            racecars_protocol::MAX_CARS,
            cols[1][i]
        );
    }
    let n_cars = cols[1].iter().fold(0.0_f64, |a, &c| a.max(c)) as usize + 1;
    let root = BitMapBackend::new(out, (w, h_path + 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(h_path);
    let mut path = ChartBuilder::on(&top)
        .caption(
            "the cars' paths (car 0 blue, 1 green, 2 orange, ...)",
            ("sans-serif", 26),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    path.configure_mesh()
        .x_desc("X [m]")
        .y_desc("Y [m]")
        .draw()?;
    path.draw_series(LineSeries::new(right, BLACK.stroke_width(2)))?;
    path.draw_series(LineSeries::new(left, BLACK.stroke_width(2)))?;
    // Each car's row indices.
    let mut by_car: Vec<Vec<usize>> = vec![Vec::new(); n_cars];
    for (i, &c) in cols[1].iter().enumerate() {
        by_car[c as usize].push(i);
    }
    for (k, rows) in by_car.iter().enumerate() {
        path.draw_series(LineSeries::new(
            rows.iter().map(|&i| (cols[2][i], cols[3][i])),
            car_colour(k),
        ))?;
    }
    let t_end = cols[0].iter().fold(1.0_f64, |a, &t| a.max(t));
    let v_top = cols[4].iter().fold(0.1_f64, |a, &v| a.max(v)) * 1.1;
    let mut speed = ChartBuilder::on(&bottom)
        .caption("speed of each car", ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, 0.0..v_top)?;
    speed
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("v [m/s]")
        .draw()?;
    for (k, rows) in by_car.iter().enumerate() {
        speed.draw_series(LineSeries::new(
            rows.iter().map(|&i| (cols[0][i], cols[4][i])),
            car_colour(k),
        ))?;
    }
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

/// The run's path over the track and its speed over time, with the avoidance grid when given,
/// as a PNG.
pub fn plot(
    rows: &[Row],
    track: &Path,
    out: &Path,
    font: &Path,
    grid: Option<&serde_json::Value>,
) -> Result<()> {
    let (_, right, left, (x0, x1, y0, y1)) = frame(track, out, font, 1400, 900)?;
    let (w, h_path) = (1400u32, 900u32);
    let h_grid = if grid.is_some() { 900 } else { 0 };
    let root = BitMapBackend::new(out, (w, h_path + 450 + h_grid)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(h_path);
    let (bottom, grid_area) = rest.split_vertically(450);
    let mut path = ChartBuilder::on(&top)
        .caption("driven (red) vs planned (blue) path", ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    path.configure_mesh()
        .x_desc("X [m]")
        .y_desc("Y [m]")
        .draw()?;
    path.draw_series(LineSeries::new(right.clone(), BLACK.stroke_width(2)))?;
    path.draw_series(LineSeries::new(left.clone(), BLACK.stroke_width(2)))?;
    path.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.x_ref, r.y_ref)),
        BLUE,
    ))?;
    path.draw_series(LineSeries::new(rows.iter().map(|r| (r.x, r.y)), RED))?;
    if let Some(g) = grid {
        // The obstacles' boxes along the run (every 0.5 s).
        for b in boxes(g, "obstacle_track", 1)? {
            path.draw_series(std::iter::once(PathElement::new(
                box_outline(&b),
                RGBColor(120, 120, 120).stroke_width(1),
            )))?;
        }
    }
    let t_end = rows.last().map_or(1.0, |r| r.t);
    let v_top = rows.iter().fold(0.1_f64, |a, r| a.max(r.vx).max(r.v_ref)) * 1.1;
    let mut speed = ChartBuilder::on(&bottom)
        .caption("speed: driven (red) vs planned (blue)", ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, 0.0..v_top)?;
    speed
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc("v [m/s]")
        .draw()?;
    speed.draw_series(LineSeries::new(rows.iter().map(|r| (r.t, r.v_ref)), BLUE))?;
    speed.draw_series(LineSeries::new(rows.iter().map(|r| (r.t, r.vx)), RED))?;
    if let Some(g) = grid {
        draw_grid(&grid_area, &right, &left, g)?;
    }
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

/// The avoidance grid of one step (Figures 5.3-5.6), zoomed on the grid.
fn draw_grid<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    right: &[(f64, f64)],
    left: &[(f64, f64)],
    g: &serde_json::Value,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let nodes = g["nodes"]
        .as_array()
        .context("grid file: no `nodes` list")?;
    let node_pts: Vec<(f64, f64, bool)> = nodes
        .iter()
        .filter_map(|n| Some((n[0].as_f64()?, n[1].as_f64()?, n[2].as_bool()?)))
        .collect();
    if node_pts.is_empty() {
        bail!("grid file: the step has no grid nodes");
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y, _) in &node_pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let (w, h) = area.dim_in_pixel();
    let aspect = f64::from(w.saturating_sub(80).max(1)) / f64::from(h.saturating_sub(95).max(1));
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (mut hx, mut hy) = (0.5 * (x1 - x0) + 0.15, 0.5 * (y1 - y0) + 0.15);
    if hx / hy > aspect {
        hy = hx / aspect;
    } else {
        hx = hy * aspect;
    }
    let step = g["step"].as_u64().unwrap_or(0);
    let t = g["t"].as_f64().unwrap_or(0.0);
    let mut c = ChartBuilder::on(area)
        .caption(
            format!(
                "avoidance at step {step} (t = {t:.2} s): grid nodes free (grey) / occupied (red), \
                 new path (green), narrowed borders (orange), horizon plan (blue)"
            ),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d((cx - hx)..(cx + hx), (cy - hy)..(cy + hy))?;
    c.configure_mesh().x_desc("X [m]").y_desc("Y [m]").draw()?;
    let inside = |p: &(f64, f64)| (p.0 - cx).abs() <= hx && (p.1 - cy).abs() <= hy;
    c.draw_series(LineSeries::new(
        right.iter().copied().filter(inside),
        BLACK.stroke_width(2),
    ))?;
    c.draw_series(LineSeries::new(
        left.iter().copied().filter(inside),
        BLACK.stroke_width(2),
    ))?;
    let orange = RGBColor(240, 140, 0);
    c.draw_series(LineSeries::new(
        points(g, "border_left")?,
        orange.stroke_width(2),
    ))?;
    c.draw_series(LineSeries::new(
        points(g, "border_right")?,
        orange.stroke_width(2),
    ))?;
    c.draw_series(LineSeries::new(points(g, "plan")?, BLUE.stroke_width(2)))?;
    c.draw_series(
        node_pts
            .iter()
            .filter(|n| n.2)
            .map(|n| Circle::new((n.0, n.1), 2, RGBColor(150, 150, 150).filled())),
    )?;
    c.draw_series(
        node_pts
            .iter()
            .filter(|n| !n.2)
            .map(|n| Cross::new((n.0, n.1), 4, RED.stroke_width(2))),
    )?;
    c.draw_series(LineSeries::new(
        points(g, "path")?,
        RGBColor(0, 160, 0).stroke_width(3),
    ))?;
    for b in boxes(g, "obstacles", 0)? {
        c.draw_series(std::iter::once(PathElement::new(
            box_outline(&b),
            BLACK.stroke_width(2),
        )))?;
    }
    let car = g["car"]
        .as_array()
        .context("grid file: no `car`")?
        .iter()
        .map(|v| v.as_f64().unwrap_or(0.0))
        .collect::<Vec<f64>>();
    if car.len() == 5 {
        c.draw_series(std::iter::once(PathElement::new(
            box_outline(&car),
            RED.stroke_width(2),
        )))?;
    }
    Ok(())
}

/// A minimum-time optimum's plot: its path, and its speed and sideslip over the centre line's s.
pub fn plot_optimum(csv: &Path, track: &Path, out: &Path, font: &Path) -> Result<()> {
    let rows = read_columns(csv, &["s_m", "x_m", "y_m", "speed_mps", "sideslip_rad"])?;
    anyhow::ensure!(
        rows.len() >= 3,
        "{}: {} nodes, need 3",
        csv.display(),
        rows.len()
    );
    let (w, h_path) = (1400u32, 900u32);
    let (_, right, left, (x0, x1, y0, y1)) = frame(track, out, font, w, h_path)?;
    let root = BitMapBackend::new(out, (w, h_path + 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(h_path);
    let (mid, bottom) = rest.split_vertically(350);
    let mut path = ChartBuilder::on(&top)
        .caption("the minimum-time optimum's path", ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    path.configure_mesh()
        .x_desc("X [m]")
        .y_desc("Y [m]")
        .draw()?;
    path.draw_series(LineSeries::new(right, BLACK.stroke_width(2)))?;
    path.draw_series(LineSeries::new(left, BLACK.stroke_width(2)))?;
    let mut closed: Vec<(f64, f64)> = rows.iter().map(|r| (r[1], r[2])).collect();
    closed.push(closed[0]);
    path.draw_series(LineSeries::new(closed, BLUE.stroke_width(2)))?;
    let s_end = rows.iter().fold(0.0_f64, |a, r| a.max(r[0])).max(1e-3);
    let v_top = rows.iter().fold(0.1_f64, |a, r| a.max(r[3])) * 1.1;
    let mut speed = ChartBuilder::on(&mid)
        .caption("speed along the lap", ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..s_end, 0.0..v_top)?;
    speed
        .configure_mesh()
        .x_desc("centre-line s [m]")
        .y_desc("|v| [m/s]")
        .draw()?;
    speed.draw_series(LineSeries::new(
        rows.iter().map(|r| (r[0], r[3])),
        BLUE.stroke_width(2),
    ))?;
    let b_top = rows.iter().fold(0.05_f64, |a, r| a.max(r[4].abs())) * 1.1;
    let mut slip = ChartBuilder::on(&bottom)
        .caption("sideslip atan(v_y / v_x) along the lap", ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..s_end, -b_top..b_top)?;
    slip.configure_mesh()
        .x_desc("centre-line s [m]")
        .y_desc("beta [rad]")
        .draw()?;
    slip.draw_series(LineSeries::new(
        rows.iter().map(|r| (r[0], r[4])),
        RED.stroke_width(2),
    ))?;
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
