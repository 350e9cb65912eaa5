//! `vcu bench record [--minutes 10] [--json]`: what `--record` costs the control step. Two
//! runs of the service over loopback one after the other, the same in all but the recording:
//! `vcu run` (100 Hz, `clock` loop) driven by `racecars-sim` as the fake VPU, each for
//! `--minutes`; first without `--record`, then with it. Reported: each run's step p50/p99/max
//! (the exit report, every step), the median of its per-interval p99s (`--stats-every`, so a
//! burst of machine noise moves one interval, not the figure), the recorded run's records,
//! drops and file size, and the ratios. The goals: 0 dropped records and step p99
//! within 5 % of the run without recording. On a shared machine, compare the ratio of one
//! invocation, not figures of different ones.

use super::loopback::{LoopSetup, Proc, abs, fake_vpu_args};
use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Arguments of `vcu bench record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Length of each run, minutes.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Seconds per `--stats-every` interval.
    #[arg(long, default_value_t = 30.0)]
    pub interval_s: f64,
    /// Keep the recording here (default: a temporary file, removed).
    #[arg(long, value_name = "FILE.mcap")]
    pub keep: Option<PathBuf>,
    /// Preset, track and car.
    #[command(flatten)]
    pub setup: LoopSetup,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RunFigures {
    /// Steps.
    pub steps: u64,
    /// Overruns.
    pub overruns: u64,
    /// Step time over every step, ms.
    pub step_p50_ms: f64,
    /// Step time p99 over every step, ms.
    pub step_p99_ms: f64,
    /// Step time max, ms.
    pub step_max_ms: f64,
    /// Median of the per-interval p99s, ms.
    pub interval_p99_median_ms: f64,
    /// The plant's steps off the track.
    pub sim_off_track_steps: u64,
}

/// The report.
#[derive(Debug, Serialize)]
pub struct RecordReport {
    /// Minutes per run.
    pub minutes: f64,
    /// Without recording.
    pub plain: RunFigures,
    /// With recording.
    pub recorded: RunFigures,
    /// Records handed to the writer.
    pub records: u64,
    /// Records dropped.
    pub dropped: u64,
    /// File size, bytes.
    pub file_bytes: u64,
    /// Bytes per recorded step.
    pub bytes_per_step: f64,
    /// recorded / plain step p99 (every step).
    pub p99_ratio: f64,
    /// recorded / plain median interval p99.
    pub interval_p99_ratio: f64,
    /// `dropped == 0`.
    pub goal_no_drops: bool,
    /// `p99_ratio <= 1.05`.
    pub goal_p99_within_5_percent: bool,
}

fn one_run(args: &RecordArgs, tmp: &Path, record: Option<&Path>) -> Result<(RunFigures, Value)> {
    let (vcu_exe, sim_exe) = super::loopback::exes()?;
    let cfg = tmp.join("vcu.toml");
    std::fs::write(
        &cfg,
        format!(
            "track = {:?}\ncar = {:?}\npreset = {:?}\n\n[net]\nlisten = \"127.0.0.1:0\"\n\n[link.sim]\nreply_to_sender = true\n",
            abs(&args.setup.track)?,
            abs(&args.setup.car)?,
            super::loopback::preset_for_config(&args.setup.preset)?,
        ),
    )
    .context("writing the benchmark's vcu config")?;
    let seconds = args.minutes * 60.0;
    let mut vcu_args: Vec<String> = vec![
        "run".into(),
        "--config".into(),
        cfg.display().to_string(),
        "--json".into(),
        "--duration".into(),
        seconds.to_string(),
        "--stats-every".into(),
        args.interval_s.to_string(),
    ];
    if let Some(p) = record {
        vcu_args.extend(["--record".into(), p.display().to_string()]);
    }
    let mut vcu = Proc::start("vcu", &vcu_exe, &vcu_args, false)?;
    let addr = vcu.listening_addr(Duration::from_secs(60))?;
    let sim = Proc::start(
        "racecars-sim",
        &sim_exe,
        &fake_vpu_args(&addr.to_string(), &args.setup, seconds + 120.0, &[]),
        false,
    )?;
    let _ = sim.listening_addr(Duration::from_secs(20))?;
    let mut p99s = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs_f64(seconds + 60.0);
    while std::time::Instant::now() < deadline {
        let Some(l) = vcu.next_line(Duration::from_secs(2)) else {
            if vcu.exited() {
                break;
            }
            continue;
        };
        if let Some(j) = l.split("vcu stats: ").nth(1)
            && let Ok(v) = serde_json::from_str::<Value>(j)
            && let Some(p) = v["step_p99_ms"].as_f64()
        {
            p99s.push(p);
        }
        if l.contains("exiting") {
            break;
        }
    }
    let report = vcu.json(Duration::from_secs(60))?;
    sim.terminate();
    let sim_report = sim.json(Duration::from_secs(20))?;
    p99s.sort_by(f64::total_cmp);
    let get = |v: &Value, path: &str| -> Result<f64> {
        path.split('.')
            .try_fold(v, |v, k| v.get(k))
            .and_then(Value::as_f64)
            .with_context(|| format!("the report has no number `{path}`"))
    };
    let f = RunFigures {
        steps: get(&report, "steps")? as u64,
        overruns: get(&report, "overruns")? as u64,
        step_p50_ms: get(&report, "phases_ms.step.median")?,
        step_p99_ms: get(&report, "phases_ms.step.p99")?,
        step_max_ms: get(&report, "phases_ms.step.max")?,
        interval_p99_median_ms: p99s.get(p99s.len() / 2).copied().unwrap_or(f64::NAN),
        sim_off_track_steps: get(&sim_report, "off_track_steps")? as u64,
    };
    Ok((f, report))
}

/// Run `vcu bench record`.
pub fn run(args: &RecordArgs, out: &mut impl Write) -> Result<()> {
    anyhow::ensure!(
        args.minutes.is_finite() && args.minutes > 0.0,
        "--minutes must be positive"
    );
    let tmp = std::env::temp_dir().join(format!("racecars-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let file = args.keep.clone().unwrap_or_else(|| tmp.join("run.mcap"));
    eprintln!(
        "bench record: vcu run + racecars-sim over loopback, {} min without recording, then {} min with --record {}",
        args.minutes,
        args.minutes,
        file.display()
    );
    let result = (|| {
        let (plain, _) = one_run(args, &tmp, None)?;
        let (recorded, report) = one_run(args, &tmp, Some(&file))?;
        let rec = &report["recording"];
        let n = |k: &str| rec[k].as_u64().with_context(|| format!("recording.{k}"));
        let (records, dropped, bytes) = (n("records")?, n("dropped")?, n("bytes")?);
        let p99_ratio = recorded.step_p99_ms / plain.step_p99_ms;
        Ok::<_, anyhow::Error>(RecordReport {
            minutes: args.minutes,
            records,
            dropped,
            file_bytes: bytes,
            bytes_per_step: bytes as f64 / records.max(1) as f64,
            p99_ratio,
            interval_p99_ratio: recorded.interval_p99_median_ms / plain.interval_p99_median_ms,
            goal_no_drops: dropped == 0,
            goal_p99_within_5_percent: p99_ratio <= 1.05,
            plain,
            recorded,
        })
    })();
    if args.keep.is_none() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    let r = result?;
    if args.json {
        crate::output::print_json(out, &r)?;
        return Ok(());
    }
    writeln!(out, "vcu bench record: {} min per run, 100 Hz", r.minutes)?;
    writeln!(
        out,
        "  {:<12} {:>8} {:>8} {:>9} {:>9} {:>9} {:>14} {:>5}",
        "run", "steps", "overruns", "p50 [ms]", "p99 [ms]", "max [ms]", "interval p99", "off"
    )?;
    for (name, f) in [("plain", &r.plain), ("--record", &r.recorded)] {
        writeln!(
            out,
            "  {:<12} {:>8} {:>8} {:>9.3} {:>9.3} {:>9.3} {:>14.3} {:>5}",
            name,
            f.steps,
            f.overruns,
            f.step_p50_ms,
            f.step_p99_ms,
            f.step_max_ms,
            f.interval_p99_median_ms,
            f.sim_off_track_steps
        )?;
    }
    writeln!(
        out,
        "  recorded {} steps, {} dropped, {:.1} MB ({:.0} bytes a step)",
        r.records,
        r.dropped,
        r.file_bytes as f64 / 1e6,
        r.bytes_per_step
    )?;
    writeln!(
        out,
        "  p99 ratio {:.3} (interval medians {:.3}); goals: no drops {}, p99 within 5 % {}",
        r.p99_ratio,
        r.interval_p99_ratio,
        if r.goal_no_drops { "met" } else { "NOT MET" },
        if r.goal_p99_within_5_percent {
            "met"
        } else {
            "NOT MET"
        }
    )?;
    Ok(())
}
