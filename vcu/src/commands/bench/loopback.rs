//! `vcu bench loop [--laps N] [--preset NAME] [--json]`: the benchmark of the service, the
//! closed loop over real sockets. Starts `racecars-sim --mode fake-vpu --clock realtime` (the
//! binary next to this `vcu`) and a `vcu run` child (this binary) on loopback with ephemeral
//! ports, lets the car drive N laps (default 10: about 85 s with `constant_mid`), and reads
//! both JSON summaries: the VCU's datagram-in -> command-out latency (p50, p99, max), its
//! step times, overruns (steps whose work exceeded Ts), watchdog stops, datagram counters and
//! lap times, and the simulator's lap times and off-track count. The goal: p99 of
//! datagram in -> command out <= 2 ms at N = 40 and zero overruns at 100 Hz. Run it in
//! release: `cargo run --release -p racecars-vcu -- bench loop` (build `racecars-sim` in the
//! same profile first).
//!
//! The VCU's `--sched-fifo`, `--cpu` and `--mlockall` are passed through (off by default:
//! the figures are those of a plain process on a shared machine).

use anyhow::{Context, Result, bail};
use racecars_protocol::ReceiveCounters;
use serde::Serialize;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// What the closed loop of `bench loop` and `bench soak` drives.
#[derive(Debug, clap::Args)]
pub struct LoopSetup {
    /// Controller preset: a name in configs/controllers/ or a file.
    #[arg(long, default_value = "constant_mid")]
    pub preset: String,
    /// Track file.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/tracks/default.csv"
    )]
    pub track: PathBuf,
    /// Car parameter file (the VCU's and the simulator's).
    #[arg(long, value_name = "FILE", default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
}

/// The arguments of `racecars-sim` as the fake VPU of a loop benchmark: real time, estimates
/// to `send_to`, the setup's track and car, ending after `duration_s`, then `extra`.
pub(crate) fn fake_vpu_args(
    send_to: &str,
    setup: &LoopSetup,
    duration_s: f64,
    extra: &[&str],
) -> Vec<String> {
    let mut a: Vec<String> = [
        "--mode",
        "fake-vpu",
        "--clock",
        "realtime",
        "--listen",
        "127.0.0.1:0",
        "--send-to",
        send_to,
        "--track",
        &setup.track.display().to_string(),
        "--car",
        &setup.car.display().to_string(),
        "--duration",
        &duration_s.to_string(),
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// Arguments of `vcu bench loop`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Laps to drive (constant_mid laps the default track in about 8.5 s).
    #[arg(long, default_value_t = 10)]
    pub laps: u32,
    /// Preset, track and car.
    #[command(flatten)]
    pub setup: LoopSetup,
    /// The VCU's loop: "clock" (100 Hz on its own clock) or "estimates".
    #[arg(long, default_value = "clock")]
    pub r#loop: String,
    /// The VCU's real-time flags, passed on to `vcu run`.
    #[command(flatten)]
    pub realtime: crate::commands::run::RealtimeArgs,
    /// Print one JSON object (the figures plus both summaries) instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// A child killed when dropped, its stderr lines sent to a channel.
pub(crate) struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
    name: &'static str,
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

impl Proc {
    /// The next stderr line, waiting up to `timeout`.
    pub(crate) fn next_line(&self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Whether the child has exited.
    pub(crate) fn exited(&mut self) -> bool {
        !matches!(self.child.try_wait(), Ok(None))
    }

    /// The child's process id.
    pub(crate) fn pid(&self) -> u32 {
        self.child.id()
    }

    pub(crate) fn start(
        name: &'static str,
        exe: &Path,
        args: &[String],
        echo_laps: bool,
    ) -> Result<Self> {
        let mut child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        let stderr = child.stderr.take().context("stderr piped")?;
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if echo_laps && line.contains(" lap ") {
                    eprintln!("  {name}: {}", strip_ansi(&line));
                }
                let _ = tx.send(line);
            }
        });
        Ok(Proc { child, lines, name })
    }

    /// The address after `listening on ` in a stderr line; if the child ends first, an error
    /// with what it printed.
    pub(crate) fn listening_addr(&self, timeout: Duration) -> Result<SocketAddr> {
        let until = Instant::now() + timeout;
        let mut seen = Vec::new();
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    if let Some(i) = l.find("listening on ") {
                        let rest = &l[i + "listening on ".len()..];
                        let a = rest.split(',').next().unwrap_or("").trim();
                        return a
                            .parse()
                            .with_context(|| format!("{}: address in {l:?}", self.name));
                    }
                    seen.push(strip_ansi(&l));
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    bail!("{} ended before listening: {}", self.name, seen.join("\n"))
                }
                Err(mpsc::RecvTimeoutError::Timeout) => bail!(
                    "{} printed no `listening on` line within {timeout:?}",
                    self.name
                ),
            }
        }
    }

    pub(crate) fn terminate(&self) {
        // SAFETY: kill() on our own child's pid with a signal number touches no memory.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }

    /// Wait for the exit (up to `timeout`, then kill) and parse stdout as JSON.
    pub(crate) fn json(mut self, timeout: Duration) -> Result<Value> {
        let until = Instant::now() + timeout;
        let status = loop {
            if let Some(s) = self.child.try_wait()? {
                break s;
            }
            if Instant::now() > until {
                let _ = self.child.kill();
                bail!("{} did not finish within {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let mut out = String::new();
        if let Some(mut s) = self.child.stdout.take() {
            s.read_to_string(&mut out)?;
        }
        if !status.success() {
            let err: Vec<String> = self.lines.try_iter().collect();
            bail!("{} exited with {status}: {}", self.name, err.join("\n"));
        }
        serde_json::from_str(&out).with_context(|| format!("{}'s JSON summary", self.name))
    }
}

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut esc = false;
    for c in s.chars() {
        match (esc, c) {
            (false, '\u{1b}') => esc = true,
            (true, 'm') => esc = false,
            (true, _) => {}
            (false, c) => out.push(c),
        }
    }
    out
}

/// Percentiles in ms.
#[derive(Debug, Clone, Copy, Serialize)]
struct Ms {
    p50: f64,
    p99: f64,
    max: f64,
}

/// The benchmark's figures.
#[derive(Debug, Serialize)]
struct Figures {
    laps_requested: u32,
    preset: String,
    #[serde(rename = "N")]
    horizon: u64,
    loop_mode: String,
    ts_s: f64,
    realtime: Vec<String>,
    /// Datagram in (the freshest estimate leaving the socket) -> command out, ms.
    estimate_in_to_command_out_ms: Ms,
    /// The whole control step, ms.
    step_ms: Ms,
    /// The NMPC's preparation + feedback, ms.
    nmpc_ms: Ms,
    steps: u64,
    overruns: u64,
    stale_stops: u64,
    stopped_steps: u64,
    datagrams: ReceiveCounters,
    commands_sent: u64,
    lap_times_vcu_s: Vec<f64>,
    lap_times_sim_s: Vec<f64>,
    vcu_off_track_steps: u64,
    sim_off_track_steps: u64,
    sim_off_track_events: u64,
    goal_p99_le_2ms: bool,
    goal_zero_overruns: bool,
    wall_time_s: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    #[serde(flatten)]
    figures: Figures,
    vcu: Value,
    sim: Value,
}

fn get<'a>(v: &'a Value, path: &str, what: &str) -> Result<&'a Value> {
    path.split('.')
        .try_fold(v, |v, k| v.get(k))
        .with_context(|| format!("{what}'s summary has no `{path}`"))
}
fn f64_at(v: &Value, path: &str, what: &str) -> Result<f64> {
    get(v, path, what)?
        .as_f64()
        .with_context(|| format!("{what}: `{path}` is not a number"))
}
fn u64_at(v: &Value, path: &str, what: &str) -> Result<u64> {
    get(v, path, what)?
        .as_u64()
        .with_context(|| format!("{what}: `{path}` is not a count"))
}
fn ms_at(v: &Value, path: &str) -> Result<Ms> {
    Ok(Ms {
        p50: f64_at(v, &format!("{path}.median"), "vcu")?,
        p99: f64_at(v, &format!("{path}.p99"), "vcu")?,
        max: f64_at(v, &format!("{path}.max"), "vcu")?,
    })
}

fn figures(
    args: &Args,
    ts_s: f64,
    realtime: Vec<String>,
    vcu: &Value,
    sim: &Value,
) -> Result<Figures> {
    let in_out = ms_at(vcu, "phases_ms.estimate_in_to_command_out")?;
    let overruns = u64_at(vcu, "overruns", "vcu")?;
    let laps_vcu = get(vcu, "laps", "vcu")?
        .as_array()
        .context("vcu: `laps` is not a list")?
        .iter()
        .map(|l| f64_at(l, "time_s", "vcu"))
        .collect::<Result<Vec<_>>>()?;
    let laps_sim = get(sim, "lap_times_s", "racecars-sim")?
        .as_array()
        .context("racecars-sim: `lap_times_s` is not a list")?
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    Ok(Figures {
        laps_requested: args.laps,
        preset: get(vcu, "preset", "vcu")?
            .as_str()
            .unwrap_or_default()
            .to_string(),
        horizon: u64_at(vcu, "N", "vcu")?,
        loop_mode: get(vcu, "loop_mode", "vcu")?
            .as_str()
            .unwrap_or_default()
            .to_string(),
        ts_s,
        realtime,
        estimate_in_to_command_out_ms: in_out,
        step_ms: ms_at(vcu, "phases_ms.step")?,
        nmpc_ms: ms_at(vcu, "step_ms")?,
        steps: u64_at(vcu, "steps", "vcu")?,
        overruns,
        stale_stops: u64_at(vcu, "stale_stops", "vcu")?,
        stopped_steps: u64_at(vcu, "stopped_steps", "vcu")?,
        datagrams: serde_json::from_value(get(vcu, "datagrams", "vcu")?.clone())
            .context("vcu: `datagrams`")?,
        commands_sent: u64_at(vcu, "link_stats.sent", "vcu")?,
        lap_times_vcu_s: laps_vcu,
        lap_times_sim_s: laps_sim,
        vcu_off_track_steps: u64_at(vcu, "off_track_steps", "vcu")?,
        sim_off_track_steps: u64_at(sim, "off_track_steps", "racecars-sim")?,
        sim_off_track_events: u64_at(sim, "off_track_events", "racecars-sim")?,
        goal_p99_le_2ms: in_out.p99 <= 2.0,
        goal_zero_overruns: overruns == 0,
        wall_time_s: f64_at(vcu, "wall_time_s", "vcu")?,
    })
}

/// This `vcu` and the `racecars-sim` beside it (built in the same profile).
pub(crate) fn exes() -> Result<(PathBuf, PathBuf)> {
    let vcu_exe = std::env::current_exe().context("the path of this vcu")?;
    let sim_exe = vcu_exe
        .parent()
        .context("the directory of this vcu")?
        .join("racecars-sim");
    anyhow::ensure!(
        sim_exe.exists(),
        "{} not found: build it in the same profile",
        sim_exe.display()
    );
    Ok((vcu_exe, sim_exe))
}

/// `p` as an absolute path, for a config the child reads from another directory.
pub(crate) fn abs(p: &Path) -> Result<String> {
    Ok(std::fs::canonicalize(p)
        .with_context(|| format!("{}", p.display()))?
        .display()
        .to_string())
}

/// The preset for a config the child reads from another directory: a name as it is, a file
/// as an absolute path (a config's relative paths are its directory's).
pub(crate) fn preset_for_config(preset: &str) -> Result<String> {
    if racecars_vcu_runtime::config::is_preset_file(preset) {
        abs(Path::new(preset))
    } else {
        Ok(preset.to_string())
    }
}

fn write_config(dir: &Path, args: &Args) -> Result<PathBuf> {
    let text = format!(
        "track = {:?}\ncar = {:?}\npreset = {:?}\nloop = {:?}\nlaps = {}\n\n[net]\nlisten = \"127.0.0.1:0\"\n\n[link.sim]\nreply_to_sender = true\n",
        abs(&args.setup.track)?,
        abs(&args.setup.car)?,
        preset_for_config(&args.setup.preset)?,
        args.r#loop,
        args.laps
    );
    let p = dir.join("vcu.toml");
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Runs `vcu bench loop`.
pub fn run(args: &Args, out: &mut impl Write) -> Result<()> {
    anyhow::ensure!(args.laps > 0, "--laps must be at least 1");
    let vcu_exe = std::env::current_exe().context("the path of this vcu")?;
    let dir = vcu_exe.parent().context("the directory of this vcu")?;
    let sim_exe = dir.join("racecars-sim");
    anyhow::ensure!(
        sim_exe.exists(),
        "{} not found: build it in the same profile (cargo build --release -p racecars-sim)",
        sim_exe.display()
    );
    let ts_s = racecars_nmpc::Preset::from_file(racecars_vcu_runtime::setup::preset_path(
        &args.setup.preset,
    ))?
    .sample_time_s;
    let tmp = std::env::temp_dir().join(format!("racecars-bench-loop-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let cfg = write_config(&tmp, args)?;
    let mut vcu_args: Vec<String> = vec![
        "run".into(),
        "--config".into(),
        cfg.display().to_string(),
        "--json".into(),
    ];
    let (rt_args, realtime) = args.realtime.to_cli();
    vcu_args.extend(rt_args);
    eprintln!(
        "bench loop: vcu run + racecars-sim (fake VPU, real time) on loopback, {} laps of {} with {}",
        args.laps,
        args.setup.track.display(),
        args.setup.preset
    );
    let vcu = Proc::start("vcu", &vcu_exe, &vcu_args, true)?;
    // The planning at start takes a few seconds in a dev build.
    let vcu_addr = vcu.listening_addr(Duration::from_secs(60))?;
    // A lap takes about 8.5 s; the simulator's own limit is a safety net only.
    let budget = 30.0 * f64::from(args.laps) + 60.0;
    let sim_args = fake_vpu_args(&vcu_addr.to_string(), &args.setup, budget, &[]);
    let sim = Proc::start("racecars-sim", &sim_exe, &sim_args, false)?;
    let _ = sim.listening_addr(Duration::from_secs(20))?;
    let vcu_report = vcu.json(Duration::from_secs_f64(budget));
    sim.terminate();
    let sim_report = sim.json(Duration::from_secs(10));
    let _ = std::fs::remove_dir_all(&tmp);
    let (vcu_report, sim_report) = (vcu_report?, sim_report?);
    let f = figures(args, ts_s, realtime, &vcu_report, &sim_report)?;
    if args.json {
        let r = Report {
            figures: f,
            vcu: vcu_report,
            sim: sim_report,
        };
        crate::output::print_json(out, &r)?;
        return Ok(());
    }
    print_table(&f, out)
}

fn print_table(f: &Figures, out: &mut impl Write) -> Result<()> {
    let yes = |b: bool| if b { "met" } else { "NOT met" };
    writeln!(
        out,
        "Closed loop vcu run + racecars-sim over loopback UDP: preset {}, N = {}, loop {} at Ts {} s, {} laps{}",
        f.preset,
        f.horizon,
        f.loop_mode,
        f.ts_s,
        f.laps_requested,
        if f.realtime.is_empty() {
            String::new()
        } else {
            format!(", real time: {}", f.realtime.join(", "))
        }
    )?;
    writeln!(
        out,
        "  {:<30} {:>8} {:>8} {:>8}",
        "[ms]", "p50", "p99", "max"
    )?;
    for (k, m) in [
        (
            "datagram in -> command out",
            f.estimate_in_to_command_out_ms,
        ),
        ("control step", f.step_ms),
        ("NMPC prepare + feedback", f.nmpc_ms),
    ] {
        writeln!(
            out,
            "  {k:<30} {:>8.3} {:>8.3} {:>8.3}",
            m.p50, m.p99, m.max
        )?;
    }
    let d = &f.datagrams;
    let laps = |v: &[f64]| {
        v.iter()
            .map(|t| format!("{t:.2}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let rows: [(&str, String); 9] = [
        (
            "steps / overruns",
            format!(
                "{} / {}  (goal 0: {})",
                f.steps,
                f.overruns,
                yes(f.goal_zero_overruns)
            ),
        ),
        ("p99 in -> out <= 2 ms", yes(f.goal_p99_le_2ms).to_string()),
        (
            "watchdog stops / stopped steps",
            format!("{} / {}", f.stale_stops, f.stopped_steps),
        ),
        (
            "datagrams ok / dup / stale / bad",
            format!(
                "{} / {} / {} / {}",
                d.accepted,
                d.duplicates,
                d.stale,
                d.decode_errors()
            ),
        ),
        ("commands sent", f.commands_sent.to_string()),
        ("lap times, VCU [s]", laps(&f.lap_times_vcu_s)),
        ("lap times, simulator [s]", laps(&f.lap_times_sim_s)),
        (
            "off track: sim steps / events",
            format!(
                "{} / {}  (VCU's estimate: {} steps)",
                f.sim_off_track_steps, f.sim_off_track_events, f.vcu_off_track_steps
            ),
        ),
        ("wall time", format!("{:.1} s", f.wall_time_s)),
    ];
    for (k, v) in rows {
        writeln!(out, "  {k:<32} {v}")?;
    }
    Ok(())
}
