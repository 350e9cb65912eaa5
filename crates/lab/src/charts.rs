//! The lab's charts: a line/scatter chart as PNG and SVG with plotters ([`Chart`], [`save`]),
//! and the plots of a recorded run that `vcu report` writes ([`vcu_plots`], [`vpu_plots`]).
//!
//! From a VCU recording (`/vcu/step`): the driven vs planned path with the borders (thesis
//! Figures 4.3/4.5), speed vs plan (4.4), steering and duty cycle with their bounds, step time
//! by phase with the Ts budget (4.1/4.2), the NMPC's solver time (its distribution at the run's
//! N; `vcu experiment --out` draws it against N, Table 4.1), lateral acceleration and P = a_y/g
//! (4.24, eq 4.2) and, when avoidance acted (`/vcu/avoid`), the grid of its first step and of
//! its busiest one (5.3-5.6). From a VPU recording (`/vpu/frame`): its phase times per frame
//! (1.8). Every plot has axis labels with units, a legend and the run's settings in its title.
//!
//! plotters draws text with ab_glyph from a font file registered at run time (no system font
//! libraries): DejaVu Sans from Debian's `fonts-dejavu-core` by default.

use crate::replay::restore;
use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use racecars_telemetry::{
    AvoidGrid, Recording, TOPIC_AVOID, TOPIC_STEP, TOPIC_VPU_FRAME, VcuStep, VpuFrame,
};
use std::path::{Path, PathBuf};

/// One line of a chart.
pub struct Series {
    /// Legend.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Draw as dots rather than a line.
    pub dots: bool,
}

impl Series {
    /// A line.
    pub fn line(label: &str, points: Vec<(f64, f64)>, color: RGBColor) -> Series {
        Series {
            label: label.into(),
            points,
            color,
            dots: false,
        }
    }

    /// Dots.
    pub fn dots(label: &str, points: Vec<(f64, f64)>, color: RGBColor) -> Series {
        Series {
            dots: true,
            ..Series::line(label, points, color)
        }
    }
}

/// A chart: title, axis labels (with units), series, and whether x and y share a scale.
pub struct Chart<'a> {
    /// Title (the run's settings go here).
    pub title: &'a str,
    /// x axis label.
    pub x_label: &'a str,
    /// y axis label.
    pub y_label: &'a str,
    /// The series.
    pub series: Vec<Series>,
    /// Equal scales (paths).
    pub equal: bool,
}

fn bounds(series: &[Series], equal: bool) -> Option<((f64, f64), (f64, f64))> {
    let pts = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        return None;
    }
    let pad = |a: f64, b: f64| {
        let d = ((b - a) * 0.05).max(1e-6);
        (a - d, b + d)
    };
    let (mut xr, mut yr) = (pad(x0, x1), pad(y0, y1));
    if equal {
        // The panel is 2:1; widen the narrower range so a metre is a metre both ways.
        let (w, h) = (xr.1 - xr.0, yr.1 - yr.0);
        if w < 2.0 * h {
            let c = 0.5 * (xr.0 + xr.1);
            xr = (c - h, c + h);
        } else {
            let c = 0.5 * (yr.0 + yr.1);
            yr = (c - 0.25 * w, c + 0.25 * w);
        }
    }
    Some((xr, yr))
}

fn draw<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, c: &Chart<'_>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let Some((xr, yr)) = bounds(&c.series, c.equal) else {
        bail!("{}: nothing to plot", c.title);
    };
    let mut ch = ChartBuilder::on(area)
        .caption(c.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    ch.configure_mesh()
        .x_desc(c.x_label)
        .y_desc(c.y_label)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for s in &c.series {
        let color = s.color;
        let pts = s
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite());
        let ann = if s.dots {
            ch.draw_series(pts.map(|p| Circle::new(p, 2, color.filled())))
                .map_err(|e| anyhow::anyhow!("{e}"))?
        } else {
            ch.draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("{e}"))?
        };
        ann.label(s.label.as_str()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
        });
    }
    ch.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    area.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Write `chart` as `DIR/NAME.png` and `DIR/NAME.svg`; the two paths.
pub fn save(dir: &Path, name: &str, chart: &Chart<'_>) -> Result<Vec<PathBuf>> {
    let (png, svg) = (
        dir.join(format!("{name}.png")),
        dir.join(format!("{name}.svg")),
    );
    {
        let root = BitMapBackend::new(&png, (1200, 600)).into_drawing_area();
        draw(&root, chart).with_context(|| format!("drawing {}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, (1200, 600)).into_drawing_area();
        draw(&root, chart).with_context(|| format!("drawing {}", svg.display()))?;
    }
    Ok(vec![png, svg])
}

/// The font plotters draws with (ab_glyph, registered once per process).
pub fn register_font(path: &Path) -> Result<()> {
    static DONE: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if DONE.get().is_some() {
        return Ok(());
    }
    let bytes = std::fs::read(path).with_context(|| {
        format!(
            "reading font {} (install fonts-dejavu-core, or pass --font)",
            path.display()
        )
    })?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
        .map_err(|_| anyhow::anyhow!("{}: not a usable TrueType font", path.display()))?;
    let _ = DONE.set(());
    Ok(())
}

/// The border and centre lines of the `/track` scene.
fn track_lines(rec: &Recording) -> Vec<Vec<(f64, f64)>> {
    let Some(m) = rec.topic(racecars_telemetry::TOPIC_TRACK).next() else {
        return Vec::new();
    };
    let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap_or_default();
    let mut out = Vec::new();
    if let Some(lines) = v["entities"][0]["lines"].as_array() {
        for l in lines.iter().take(2) {
            let pts: Vec<(f64, f64)> = l["points"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|p| Some((p["x"].as_f64()?, p["y"].as_f64()?)))
                        .collect()
                })
                .unwrap_or_default();
            // Drawn as a loop in Foxglove (LINE_LOOP): close it here too.
            let mut pts = pts;
            if let Some(&p0) = pts.first() {
                pts.push(p0);
            }
            out.push(pts);
        }
    }
    out
}

const GREY: RGBColor = RGBColor(120, 120, 120);
const ORANGE: RGBColor = RGBColor(230, 140, 0);
const GREEN_D: RGBColor = RGBColor(0, 150, 60);
const PURPLE: RGBColor = RGBColor(140, 0, 160);

/// The plots of a VCU run.
pub fn vcu_plots(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>> {
    let steps: Vec<VcuStep> = rec.parse(TOPIC_STEP)?;
    let scratch = std::env::temp_dir().join(format!("racecars-report-{}", std::process::id()));
    let restored = restore(rec, &scratch);
    let _ = std::fs::remove_dir_all(&scratch);
    let (spec, setup) = restored?;
    let drive: Vec<&VcuStep> = steps.iter().filter(|s| s.driving).collect();
    let settings = format!(
        "vcu {}, preset {}, N = {}, {} model, car {}",
        spec.command, spec.preset, setup.preset.horizon, spec.model, setup.car.name
    );
    let mut written = Vec::new();
    // Path (Figures 4.3/4.5).
    let mut series: Vec<Series> = track_lines(rec)
        .into_iter()
        .enumerate()
        .map(|(i, l)| {
            Series::line(
                if i == 0 {
                    "left border"
                } else {
                    "right border"
                },
                l,
                BLACK,
            )
        })
        .collect();
    series.push(Series::line(
        "planned",
        drive
            .iter()
            .filter_map(|s| s.reference.first().map(|r| (r[0], r[1])))
            .collect(),
        BLUE,
    ));
    series.push(Series::line(
        "driven",
        drive
            .iter()
            .map(|s| {
                let x = s.truth.unwrap_or(s.state);
                (x[0], x[1])
            })
            .collect(),
        RED,
    ));
    written.extend(save(
        dir,
        "path",
        &Chart {
            title: &format!("driven vs planned path: {settings}"),
            x_label: "x [m]",
            y_label: "y [m]",
            series,
            equal: true,
        },
    )?);
    // Speed (4.4).
    written.extend(save(
        dir,
        "speed",
        &Chart {
            title: &format!("speed vs plan: {settings}"),
            x_label: "t [s]",
            y_label: "v_x [m/s]",
            series: vec![
                Series::line(
                    "planned",
                    drive.iter().map(|s| (s.t_s, s.v_ref_mps)).collect(),
                    BLUE,
                ),
                Series::line(
                    "driven",
                    drive
                        .iter()
                        .map(|s| (s.t_s, s.truth.unwrap_or(s.state)[3]))
                        .collect(),
                    RED,
                ),
            ],
            equal: false,
        },
    )?);
    // Inputs with their bounds.
    let (t0, t1) = (
        steps.first().map_or(0.0, |s| s.t_s),
        steps.last().map_or(1.0, |s| s.t_s),
    );
    let lim = setup.car.limits;
    let hline = |label: &str, y: f64, c: RGBColor| Series::line(label, vec![(t0, y), (t1, y)], c);
    written.extend(save(
        dir,
        "steering",
        &Chart {
            title: &format!("steering and its bounds: {settings}"),
            x_label: "t [s]",
            y_label: "delta [rad]",
            series: vec![
                Series::line(
                    "steering command",
                    steps.iter().map(|s| (s.t_s, s.command.steering)).collect(),
                    BLUE,
                ),
                hline("bound", lim.steering_rad.hi, GREY),
                hline("bound (min)", lim.steering_rad.lo, GREY),
            ],
            equal: false,
        },
    )?);
    written.extend(save(
        dir,
        "duty_cycle",
        &Chart {
            title: &format!("duty cycle and its bounds: {settings}"),
            x_label: "t [s]",
            y_label: "D [-]",
            series: vec![
                Series::line(
                    "duty cycle command",
                    steps
                        .iter()
                        .map(|s| (s.t_s, s.command.duty_cycle))
                        .collect(),
                    BLUE,
                ),
                hline("bound", lim.duty_cycle.hi, GREY),
                hline("bound (min)", lim.duty_cycle.lo, GREY),
            ],
            equal: false,
        },
    )?);
    // Phases (4.1/4.2).
    let ph = |f: fn(&racecars_telemetry::PhaseTimes) -> f64| -> Vec<(f64, f64)> {
        steps.iter().map(|s| (s.t_s, f(&s.phases_ms))).collect()
    };
    let ts_ms = setup.preset.sample_time_s * 1e3;
    written.extend(save(
        dir,
        "phases",
        &Chart {
            title: &format!("step time by phase: {settings}"),
            x_label: "t [s]",
            y_label: "time [ms]",
            series: vec![
                Series::line("whole step", ph(|p| p.step), BLACK),
                Series::line("NMPC feedback", ph(|p| p.feedback), RED),
                Series::line("NMPC prepare", ph(|p| p.prepare), ORANGE),
                Series::line("reference", ph(|p| p.reference), BLUE),
                Series::line("avoidance + plan", ph(|p| p.avoid + p.plan), PURPLE),
                hline(&format!("Ts = {ts_ms:.0} ms budget"), ts_ms, GREY),
            ],
            equal: false,
        },
    )?);
    // Solver time (Table 4.1): its distribution at this N.
    let mut solver: Vec<f64> = drive
        .iter()
        .map(|s| s.phases_ms.prepare + s.phases_ms.feedback)
        .collect();
    solver.sort_by(f64::total_cmp);
    let n = solver.len().max(1) as f64;
    written.extend(save(
        dir,
        "solver_time",
        &Chart {
            title: &format!(
                "NMPC time (prepare + feedback), cumulative, N = {}: {settings}",
                setup.preset.horizon
            ),
            x_label: "time [ms]",
            y_label: "fraction of steps [-]",
            series: vec![Series::line(
                "steps at or below",
                solver
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| (x, (i + 1) as f64 / n))
                    .collect(),
                BLUE,
            )],
            equal: false,
        },
    )?);
    // Lateral acceleration (4.24): a_y = dv_y/dt + v_x r (body frame).
    let g = 9.81;
    let mut ay = Vec::new();
    for w in drive.windows(2) {
        let (a, b) = (
            w[0].truth.unwrap_or(w[0].state),
            w[1].truth.unwrap_or(w[1].state),
        );
        let dt = w[1].t_s - w[0].t_s;
        if dt > 0.0 {
            ay.push((w[1].t_s, (b[4] - a[4]) / dt + b[3] * b[5]));
        }
    }
    written.extend(save(
        dir,
        "lateral_acceleration",
        &Chart {
            title: &format!("lateral acceleration, P = a_y / g (eq 4.2): {settings}"),
            x_label: "t [s]",
            y_label: "a_y [m/s^2]",
            series: vec![
                Series::line("a_y", ay, BLUE),
                hline("P = 0.8 (challenging)", 0.8 * g, GREY),
                hline("P = -0.8", -0.8 * g, GREY),
            ],
            equal: false,
        },
    )?);
    // Avoidance (5.3-5.6).
    let grids: Vec<AvoidGrid> = rec.parse(TOPIC_AVOID)?;
    if let Some(first) = grids.first() {
        let busiest = grids
            .iter()
            .max_by_key(|g| g.nodes.iter().filter(|n| n[2] == 0.0).count())
            .unwrap_or(first);
        for (name, gr) in [("avoid_first", first), ("avoid_busiest", busiest)] {
            let at = steps.iter().find(|s| s.step == gr.step);
            let mut series: Vec<Series> = track_lines(rec)
                .into_iter()
                .map(|l| Series::line("border", l, BLACK))
                .collect();
            series.push(Series::dots(
                "free node",
                gr.nodes
                    .iter()
                    .filter(|n| n[2] != 0.0)
                    .map(|n| (n[0], n[1]))
                    .collect(),
                GREY,
            ));
            series.push(Series::dots(
                "occupied node",
                gr.nodes
                    .iter()
                    .filter(|n| n[2] == 0.0)
                    .map(|n| (n[0], n[1]))
                    .collect(),
                RED,
            ));
            series.push(Series::line(
                "new path",
                gr.path.iter().map(|p| (p[0], p[1])).collect(),
                GREEN_D,
            ));
            series.push(Series::line(
                "narrowed left",
                gr.border_left.iter().map(|p| (p[0], p[1])).collect(),
                PURPLE,
            ));
            series.push(Series::line(
                "narrowed right",
                gr.border_right.iter().map(|p| (p[0], p[1])).collect(),
                PURPLE,
            ));
            if let Some(s) = at {
                series.push(Series::line(
                    "horizon plan",
                    s.reference.iter().map(|r| (r[0], r[1])).collect(),
                    BLUE,
                ));
            }
            let (xs, ys): (Vec<f64>, Vec<f64>) = gr.nodes.iter().map(|n| (n[0], n[1])).unzip();
            // Zoom on the grid: clip the borders to its box.
            let (x0, x1) = (
                xs.iter().copied().fold(f64::INFINITY, f64::min) - 0.2,
                xs.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.2,
            );
            let (y0, y1) = (
                ys.iter().copied().fold(f64::INFINITY, f64::min) - 0.2,
                ys.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.2,
            );
            for s in &mut series {
                s.points
                    .retain(|p| p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1);
            }
            written.extend(save(
                dir,
                name,
                &Chart {
                    title: &format!(
                        "avoidance grid at t = {:.2} s, {} nodes a line: {settings}",
                        gr.t_s, gr.nodes_per_line
                    ),
                    x_label: "x [m]",
                    y_label: "y [m]",
                    series,
                    equal: true,
                },
            )?);
        }
    }
    Ok(written)
}

/// The plots of a VPU run (Figure 1.8).
pub fn vpu_plots(rec: &Recording, dir: &Path) -> Result<Vec<PathBuf>> {
    let frames: Vec<VpuFrame> = rec.parse(TOPIC_VPU_FRAME)?;
    let p = |f: fn(&racecars_telemetry::records::VpuPhases) -> f64| -> Vec<(f64, f64)> {
        frames
            .iter()
            .map(|fr| (fr.frame as f64, f(&fr.phases_ms)))
            .collect()
    };
    save(
        dir,
        "vpu_phases",
        &Chart {
            title: &format!(
                "VPU time per frame by phase, {} frames: {}",
                frames.len(),
                rec.metadata(racecars_telemetry::vcu::VPU_METADATA)
                    .and_then(|m| m.get("settings"))
                    .map_or("vpu run", String::as_str)
            ),
            x_label: "frame [-]",
            y_label: "time [ms]",
            series: vec![
                Series::line("processing (all but acquire)", p(|x| x.processing), BLACK),
                Series::line("convert", p(|x| x.convert), GREY),
                Series::line("threshold + morphology", p(|x| x.threshold), RED),
                Series::line("contours", p(|x| x.contours), GREEN_D),
                Series::line("filter", p(|x| x.filter), BLUE),
                Series::line("send", p(|x| x.send), ORANGE),
            ],
            equal: false,
        },
    )
}
