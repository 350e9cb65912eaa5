//! `vcu bench soak [--minutes M] [--sample-s S] [--json]`: the service left running. Starts
//! `racecars-sim` (fake VPU, real time) and `vcu run` (this binary) on loopback, keyed, with
//! the fault proxy (`racecars-faultproxy`) on the estimate and the command paths (loss 5 %,
//! duplication 2 %, reordering 5 %, jitter 0-2 ms, corruption 1 %), for M minutes (default
//! 30). Every S seconds (default 60) it samples the VCU process's resident memory
//! (`/proc/<pid>/status` VmRSS) and the VCU's own `vcu stats:` line (`vcu run --stats-every`):
//! step p50/p99/max of the interval, steps, datagrams accepted and refused, overruns, watchdog
//! stops; and the proxies' fault counts.
//!
//! The goals: RSS growth <= 1 MiB from the first sample to the last (the first is
//! taken after one interval, when start-up is over), and no drift of the step p99: the median
//! p99 of the second half of the intervals at most 1.25 times the first half's (a shared,
//! noisy machine: a single slow interval moves neither median). Also reported: the
//! simulator's plant steps off the track. A goal not met is printed as NOT met and in
//! `goals` of the JSON; the command fails only when a process fails.

use super::loopback::{Proc, abs};
use anyhow::{Context, Result};
use racecars_faultproxy::{Faults, Proxy, ProxyCounts};
use serde::Serialize;
use serde_json::Value;
use std::io::Write;
use std::time::{Duration, Instant};

/// Arguments of `vcu bench soak`.
#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// How long to run, minutes.
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    /// Seconds between samples.
    #[arg(long, default_value_t = 60.0)]
    pub sample_s: f64,
    /// Preset, track and car.
    #[command(flatten)]
    pub setup: super::loopback::LoopSetup,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// The faults of the soak, on both paths.
pub const SOAK_FAULTS: Faults = Faults {
    loss: 0.05,
    duplicate: 0.02,
    reorder: 0.05,
    jitter_ms: 2.0,
    corrupt: 0.01,
};

/// One sample.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Time since the start, s.
    pub t_s: f64,
    /// The VCU's resident memory, KiB.
    pub rss_kib: u64,
    /// The interval's `vcu stats:` line (null when none arrived yet).
    pub vcu: Value,
    /// The estimate path's proxy so far.
    pub estimates: ProxyCounts,
    /// The command path's proxy so far.
    pub commands: ProxyCounts,
}

/// The goals and the figures they are judged on.
#[derive(Debug, Clone, Serialize)]
pub struct Goals {
    /// Last sample's RSS - first sample's, KiB.
    pub rss_growth_kib: i64,
    /// `rss_growth_kib <= 1024`.
    pub rss_growth_met: bool,
    /// Median step p99 of the first half of the intervals, ms.
    pub p99_first_half_ms: f64,
    /// Median step p99 of the second half, ms.
    pub p99_second_half_ms: f64,
    /// Second half / first half.
    pub p99_drift_ratio: f64,
    /// `p99_drift_ratio <= 1.25`.
    pub p99_drift_met: bool,
    /// The simulator's plant steps off the track.
    pub off_track_steps: u64,
}

/// The whole report.
#[derive(Debug, Serialize)]
pub struct SoakReport {
    /// Minutes asked for.
    pub minutes: f64,
    /// The faults on both paths.
    pub faults: Faults,
    /// Every sample.
    pub samples: Vec<Sample>,
    /// The goals.
    pub goals: Goals,
    /// The VCU's exit report.
    pub vcu: Value,
    /// The simulator's summary.
    pub sim: Value,
}

fn rss_kib(pid: u32) -> Result<u64> {
    let path = format!("/proc/{pid}/status");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {path}"))?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .with_context(|| format!("no VmRSS in {path}"))
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn goals(samples: &[Sample], sim: &Value) -> Goals {
    let rss_growth_kib = match (samples.first(), samples.last()) {
        (Some(a), Some(b)) => b.rss_kib as i64 - a.rss_kib as i64,
        _ => 0,
    };
    let p99: Vec<f64> = samples
        .iter()
        .filter_map(|s| s.vcu["step_p99_ms"].as_f64())
        .collect();
    let half = p99.len() / 2;
    let first = median(&mut p99[..half].to_vec());
    let second = median(&mut p99[half..].to_vec());
    let ratio = second / first;
    Goals {
        rss_growth_kib,
        rss_growth_met: rss_growth_kib <= 1024 && !samples.is_empty(),
        p99_first_half_ms: first,
        p99_second_half_ms: second,
        p99_drift_ratio: ratio,
        p99_drift_met: ratio <= 1.25,
        off_track_steps: sim["off_track_steps"].as_u64().unwrap_or(u64::MAX),
    }
}

/// Runs `vcu bench soak`.
pub fn run(args: &SoakArgs, out: &mut impl Write) -> Result<()> {
    anyhow::ensure!(
        args.minutes.is_finite() && args.minutes > 0.0,
        "--minutes must be positive"
    );
    anyhow::ensure!(
        args.sample_s.is_finite() && args.sample_s >= 1.0,
        "--sample-s must be at least 1"
    );
    let (vcu_exe, sim_exe) = super::loopback::exes()?;
    let tmp = std::env::temp_dir().join(format!("racecars-soak-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let key_path = tmp.join("key.hex");
    let key: String = (0..32)
        .map(|_| format!("{:02x}", rand::random::<u8>()))
        .collect();
    std::fs::write(&key_path, key).context("writing the soak's key file")?;
    let mut est = Proxy::start_unset(SOAK_FAULTS, 0x50A4_0001);
    let mut cmd = Proxy::start_unset(SOAK_FAULTS, 0x50A4_0002);
    est.set_recording(false);
    cmd.set_recording(false);
    let cfg = tmp.join("vcu.toml");
    std::fs::write(
        &cfg,
        format!(
            "track = {:?}\ncar = {:?}\npreset = {:?}\nkey_file = {:?}\n\n[net]\nlisten = \"127.0.0.1:0\"\n\n[link.sim]\nsend_to = \"{}\"\n",
            abs(&args.setup.track)?,
            abs(&args.setup.car)?,
            super::loopback::preset_for_config(&args.setup.preset)?,
            key_path.display().to_string(),
            cmd.addr()
        ),
    )
    .context("writing the soak's vcu config")?;
    eprintln!(
        "bench soak: vcu run + racecars-sim over loopback with faults ({}), keyed, {} min, \
         a sample every {} s",
        SOAK_FAULTS.describe(),
        args.minutes,
        args.sample_s
    );
    let vcu = Proc::start(
        "vcu",
        &vcu_exe,
        &[
            "run".into(),
            "--config".into(),
            cfg.display().to_string(),
            "--json".into(),
            "--stats-every".into(),
            args.sample_s.to_string(),
        ],
        false,
    )?;
    est.set_to(vcu.listening_addr(Duration::from_secs(60))?);
    let total = Duration::from_secs_f64(args.minutes * 60.0);
    let key_arg = key_path.display().to_string();
    let sim_args = super::loopback::fake_vpu_args(
        &est.addr().to_string(),
        &args.setup,
        total.as_secs_f64() + 120.0,
        &["--key-file", &key_arg],
    );
    let sim = Proc::start("racecars-sim", &sim_exe, &sim_args, false)?;
    cmd.set_to(sim.listening_addr(Duration::from_secs(20))?);
    let start = Instant::now();
    let mut samples = Vec::new();
    // A sample per `vcu stats:` line, one per interval of the VCU's own clock: the VCU's
    // intervals start with the VCU (before the simulator), so sampling on this process's
    // clock would take two lines in one window and none in the next.
    let n = (total.as_secs_f64() / args.sample_s).round().max(1.0) as usize;
    let patience = Duration::from_secs_f64(args.sample_s + 10.0);
    while samples.len() < n {
        let until = Instant::now() + patience;
        let mut line = None;
        while line.is_none() && Instant::now() < until {
            let left = until.saturating_duration_since(Instant::now());
            if let Some(l) = vcu.next_line(left)
                && let Some(j) = l.split("vcu stats: ").nth(1)
            {
                line = Some(
                    serde_json::from_str::<Value>(j)
                        .with_context(|| format!("the VCU's stats line is not JSON: {j}"))?,
                );
            }
        }
        let Some(v) = line else {
            anyhow::bail!(
                "no `vcu stats:` line from the VCU for {:.0} s (expected one every {} s)",
                patience.as_secs_f64(),
                args.sample_s
            );
        };
        let s = Sample {
            t_s: start.elapsed().as_secs_f64(),
            rss_kib: rss_kib(vcu.pid())?,
            vcu: v,
            estimates: est.counts(),
            commands: cmd.counts(),
        };
        eprintln!(
            "  {:>6.1} min  RSS {:>7} KiB  step p99 {} ms",
            s.t_s / 60.0,
            s.rss_kib,
            s.vcu["step_p99_ms"]
        );
        samples.push(s);
    }
    est.stop();
    cmd.stop();
    std::thread::sleep(Duration::from_millis(300));
    vcu.terminate();
    let vcu_report = vcu.json(Duration::from_secs(20));
    sim.terminate();
    let sim_report = sim.json(Duration::from_secs(20));
    let _ = std::fs::remove_dir_all(&tmp);
    let (vcu_report, sim_report) = (vcu_report?, sim_report?);
    let report = SoakReport {
        minutes: args.minutes,
        faults: SOAK_FAULTS,
        goals: goals(&samples, &sim_report),
        samples,
        vcu: vcu_report,
        sim: sim_report,
    };
    if args.json {
        crate::output::print_json(out, &report)?;
        return Ok(());
    }
    print_table(&report, out)
}

fn print_table(r: &SoakReport, out: &mut impl Write) -> Result<()> {
    writeln!(
        out,
        "Soak: vcu run + racecars-sim over loopback, keyed, faults on both paths ({}), {} min",
        r.faults.describe(),
        r.minutes
    )?;
    writeln!(
        out,
        "  {:>7} {:>9} {:>9} {:>9} {:>9} {:>7} {:>9} {:>8} {:>8} {:>6}",
        "min",
        "RSS KiB",
        "p50 ms",
        "p99 ms",
        "max ms",
        "steps",
        "accepted",
        "refused",
        "overrun",
        "stops"
    )?;
    let f = |v: &Value, k: &str| v[k].as_f64().map_or("-".into(), |x| format!("{x:.3}"));
    let u = |v: &Value, k: &str| v[k].as_u64().map_or("-".into(), |x| x.to_string());
    for s in &r.samples {
        writeln!(
            out,
            "  {:>7.1} {:>9} {:>9} {:>9} {:>9} {:>7} {:>9} {:>8} {:>8} {:>6}",
            s.t_s / 60.0,
            s.rss_kib,
            f(&s.vcu, "step_p50_ms"),
            f(&s.vcu, "step_p99_ms"),
            f(&s.vcu, "step_max_ms"),
            u(&s.vcu, "steps"),
            u(&s.vcu, "accepted"),
            u(&s.vcu, "rejected"),
            u(&s.vcu, "overruns"),
            u(&s.vcu, "stale_stops"),
        )?;
    }
    let g = &r.goals;
    let met = |b: bool| if b { "met" } else { "NOT met" };
    writeln!(
        out,
        "  RSS growth {} KiB (goal <= 1024): {}",
        g.rss_growth_kib,
        met(g.rss_growth_met)
    )?;
    writeln!(
        out,
        "  step p99 median {:.3} ms first half, {:.3} ms second half, ratio {:.2} (goal <= 1.25): {}",
        g.p99_first_half_ms,
        g.p99_second_half_ms,
        g.p99_drift_ratio,
        met(g.p99_drift_met)
    )?;
    writeln!(
        out,
        "  plant steps off the track: {}; laps completed {}, watchdog stops {}, overruns {}",
        g.off_track_steps, r.vcu["completed_laps"], r.vcu["stale_stops"], r.vcu["overruns"]
    )?;
    Ok(())
}
