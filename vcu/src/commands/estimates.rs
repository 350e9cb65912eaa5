//! `vcu estimates FILE.mcap --truth LOG.csv`: how good were the states the VCU was given? Every
//! estimate a recorded run received (`/vcu/step`'s `received`) against the true state at its
//! capture time, for the VPU's own filter (the estimate as it arrived) and, when the run used
//! it, the EKF (its posterior at the same capture time): RMS of position, heading, v_x, v_y
//! and yaw rate.
//!
//! The truth is a CSV with a header naming at least `t_s`, `x_m`, `y_m`, `yaw_rad`, `vx_mps`,
//! `vy_mps` and `yaw_rate_radps` (`racecars-sim --log` writes one row per published truth,
//! `vcu simulate --trace` one per step), on the clock of the estimates' capture times (the
//! simulator stamps its simulated time, so both are simulated seconds). It is interpolated
//! linearly at each capture time; a capture time outside the truth's span is left out and
//! counted. Only frames where the car was seen are scored (a coasting frame is a prediction).

use anyhow::{Context, Result, bail};
use racecars_telemetry::{Recording, TOPIC_STEP, VcuStep};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `vcu estimates`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (`vcu run --record`, `vcu simulate --record`).
    pub file: PathBuf,
    /// The true states (see the command's description).
    #[arg(long, value_name = "LOG.csv")]
    pub truth: PathBuf,
    /// Leave out the first this many seconds of capture time (the filter's start).
    #[arg(long, default_value_t = 0.5)]
    pub skip_s: f64,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// RMS errors of one estimator.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, PartialEq)]
pub struct Errors {
    /// Frames scored.
    pub frames: usize,
    /// Position, mm.
    pub position_mm: f64,
    /// Heading, deg.
    pub heading_deg: f64,
    /// v_x, m/s.
    pub vx_mps: f64,
    /// v_y, m/s.
    pub vy_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
}

/// What `vcu estimates` found.
#[derive(Debug, serde::Serialize)]
pub struct EstimatesReport {
    /// The VPU's estimates as received.
    pub vpu: Errors,
    /// The EKF's posteriors (none: the run did not use it).
    pub ekf: Option<Errors>,
    /// Seen frames whose capture time is outside the truth's span.
    pub outside_truth: usize,
    /// Seen frames the EKF did not fuse (refused as too old, a repeat or an outlier).
    pub not_fused: usize,
}

/// The truth: rows of (t, x, y, yaw unwrapped, vx, vy, yaw rate), by time.
pub struct Truth(Vec<[f64; 7]>);

impl Truth {
    /// Read a CSV (see the module docs); errors name the file and line.
    pub fn from_file(path: &Path) -> Result<Truth> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .with_context(|| format!("{}: empty file", path.display()))?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let want = [
            "t_s",
            "x_m",
            "y_m",
            "yaw_rad",
            "vx_mps",
            "vy_mps",
            "yaw_rate_radps",
        ];
        let mut cols = [0usize; 7];
        for (k, w) in want.iter().enumerate() {
            cols[k] = names
                .iter()
                .position(|n| n == w)
                .with_context(|| format!("{}:1: no column `{w}` in the header", path.display()))?;
        }
        let mut rows: Vec<[f64; 7]> = Vec::new();
        for (i, line) in lines.enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split(',').collect();
            let mut r = [0.0; 7];
            for (k, &c) in cols.iter().enumerate() {
                let v = f.get(c).map(|s| s.trim().parse::<f64>());
                r[k] = match v {
                    Some(Ok(v)) if v.is_finite() => v,
                    _ => bail!(
                        "{}:{}: column `{}` is not a finite number",
                        path.display(),
                        i + 2,
                        want[k]
                    ),
                };
            }
            if let Some(prev) = rows.last() {
                if r[0] < prev[0] {
                    bail!("{}:{}: time goes backwards", path.display(), i + 2);
                }
                // Unwrapped against the previous row.
                r[3] = prev[3] + racecars_estimation::wrap_pi(r[3] - prev[3]);
                if r[0] == prev[0] {
                    continue;
                }
            }
            rows.push(r);
        }
        if rows.len() < 2 {
            bail!("{}: fewer than two rows of truth", path.display());
        }
        Ok(Truth(rows))
    }

    /// The state at `t` (linear interpolation), none outside the span.
    pub fn at(&self, t: f64) -> Option<[f64; 6]> {
        let r = &self.0;
        if !(r[0][0]..=r[r.len() - 1][0]).contains(&t) {
            return None;
        }
        let i = r.partition_point(|row| row[0] <= t).clamp(1, r.len() - 1);
        let (a, b) = (&r[i - 1], &r[i]);
        let w = (t - a[0]) / (b[0] - a[0]);
        Some(std::array::from_fn(|k| {
            a[k + 1] + w * (b[k + 1] - a[k + 1])
        }))
    }
}

#[derive(Default)]
struct Acc {
    n: usize,
    sq: [f64; 5],
}

impl Acc {
    fn add(&mut self, est: &[f64; 6], truth: &[f64; 6]) {
        let d = |k: usize| est[k] - truth[k];
        self.sq[0] += d(0).powi(2) + d(1).powi(2);
        self.sq[1] += racecars_estimation::wrap_pi(est[2] - truth[2]).powi(2);
        for k in 0..3 {
            self.sq[2 + k] += d(3 + k).powi(2);
        }
        self.n += 1;
    }
    fn errors(&self) -> Errors {
        let rms = |k: usize| (self.sq[k] / self.n.max(1) as f64).sqrt();
        Errors {
            frames: self.n,
            position_mm: rms(0) * 1e3,
            heading_deg: rms(1).to_degrees(),
            vx_mps: rms(2),
            vy_mps: rms(3),
            yaw_rate_radps: rms(4),
        }
    }
}

/// Score the estimates of `steps` against `truth`.
pub fn score(steps: &[VcuStep], truth: &Truth, ekf: bool, skip_s: f64) -> EstimatesReport {
    let (mut vpu, mut kf) = (Acc::default(), Acc::default());
    let (mut outside, mut not_fused) = (0, 0);
    let t0 = steps
        .iter()
        .flat_map(|s| s.received.first())
        .map(|r| r.capture_time_ns)
        .next();
    for r in steps.iter().flat_map(|s| &s.received).filter(|r| r.seen) {
        let t = r.capture_time_ns as f64 * 1e-9;
        if t0.is_some_and(|t0| t - (t0 as f64 * 1e-9) < skip_s) {
            continue;
        }
        let Some(truth_now) = truth.at(t) else {
            outside += 1;
            continue;
        };
        vpu.add(&r.vpu, &truth_now);
        if ekf {
            match (r.fused, r.posterior) {
                (true, Some(p)) => kf.add(&p, &truth_now),
                _ => not_fused += 1,
            }
        }
    }
    EstimatesReport {
        vpu: vpu.errors(),
        ekf: ekf.then(|| kf.errors()),
        outside_truth: outside,
        not_fused,
    }
}

/// Run `vcu estimates`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    let rec = Recording::read_topics(&args.file, |t| t == TOPIC_STEP)?;
    let steps: Vec<VcuStep> = rec.parse(TOPIC_STEP)?;
    let truth = Truth::from_file(&args.truth)?;
    let meta = rec
        .metadata(racecars_telemetry::RUN_METADATA)
        .with_context(|| format!("{}: no racecars.run metadata", args.file.display()))?;
    let spec: racecars_telemetry::RunSpec =
        serde_json::from_str(meta.get("json").map_or("", String::as_str))
            .with_context(|| format!("{}: racecars.run metadata", args.file.display()))?;
    let ekf = spec.estimator.is_some();
    let r = score(&steps, &truth, ekf, args.skip_s);
    if r.vpu.frames == 0 {
        bail!(
            "{}: no seen estimate inside the truth's time span ({} outside): the recording has \
             no `received` estimates (a run with the true state, or an older recording), or the \
             truth is on another clock",
            args.file.display(),
            r.outside_truth
        );
    }
    if args.json {
        return super::print_json(out, &r);
    }
    writeln!(
        out,
        "  {:<10} {:>7} {:>10} {:>10} {:>9} {:>9} {:>11}",
        "estimator", "frames", "pos mm", "head deg", "vx m/s", "vy m/s", "yaw r rad/s"
    )?;
    let row = |out: &mut dyn Write, name: &str, e: &Errors| -> std::io::Result<()> {
        writeln!(
            out,
            "  {:<10} {:>7} {:>10.3} {:>10.3} {:>9.4} {:>9.4} {:>11.4}",
            name, e.frames, e.position_mm, e.heading_deg, e.vx_mps, e.vy_mps, e.yaw_rate_radps
        )
    };
    row(out, "vpu", &r.vpu)?;
    if let Some(e) = &r.ekf {
        row(out, "ekf", e)?;
    }
    if r.outside_truth + r.not_fused > 0 {
        writeln!(
            out,
            "  {} frames outside the truth's span, {} not fused by the EKF",
            r.outside_truth, r.not_fused
        )?;
    }
    Ok(())
}
