//! `vcu run --config FILE`: the VCU as a service (thesis Figure 3): StateEstimates in over
//! UDP, planner reference and NMPC per step, Commands out through the car link. The service
//! is `racecars_vcu_runtime::serve`; this file holds its flags and its report's table.
//!
//! On stdout at exit: a table, or with `--json` the report (the keys of `vcu simulate`'s
//! report, plus `overruns`, `stale_stops`, `datagrams` (the receive counters) and
//! `phases_ms`). `braking` is the braking to a standstill on the line after the run's end
//! (laps, duration, SIGINT or SIGTERM; a second signal cuts it): its `end` is `stopped`, or
//! `overdue` / `cut` when the motor was cut before a standstill.

use anyhow::Result;
use racecars_vcu_runtime::serve::RunRequest;
use racecars_vcu_runtime::service::ServiceReport;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Arguments of `vcu run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The service's settings (TOML; see configs/vcu/default.toml). Relative paths in it are
    /// relative to its own directory.
    #[arg(long)]
    pub config: PathBuf,
    /// Print the exit report as JSON on stdout (nothing else goes there).
    #[arg(long)]
    pub json: bool,
    /// Stop after this many laps (overrides `laps`).
    #[arg(long)]
    pub laps: Option<u32>,
    /// Stop after this much wall time, s (overrides `duration_s`).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Drive car K of a race (overrides `car_id`): only estimates of car K are taken, and the
    /// other cars in them are obstacles.
    #[arg(long, value_name = "K")]
    pub car_id: Option<u32>,
    /// Drive at this fraction of the car's speed limit, in (0, 1] (overrides `pace`).
    #[arg(long, value_name = "F")]
    pub pace: Option<f64>,
    /// Where the estimates arrive, IP:PORT (overrides `net.listen`).
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<SocketAddr>,
    /// Where the commands go with the simulator's link, IP:PORT (overrides
    /// `link.sim.send_to`).
    #[arg(long, value_name = "ADDR")]
    pub link_to: Option<SocketAddr>,
    /// Without a key, bind to and send to addresses other than loopback anyway (anyone who
    /// can reach them can forge estimates and commands); warned once at start.
    #[arg(long)]
    pub insecure: bool,
    /// Every S seconds, one line on stderr: `vcu stats: {JSON}` with the interval's step
    /// times (p50, p99, max, ms), steps, overruns, watchdog stops and datagram counters so far
    /// (`vcu bench soak` reads it).
    #[arg(long, value_name = "S")]
    pub stats_every: Option<f64>,
    /// Record every step to this MCAP file (Foxglove's schemas; `vcu replay`, `vcu report`
    /// and `vcu export` read it). A writer thread does the writing; a record it could not take
    /// is counted as dropped and makes the run fail at exit.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Serve the live view (and its e-stop) on this address, e.g. 127.0.0.1:8080 (port 0:
    /// any; the address and the e-stop token are printed on stderr). Loopback only unless
    /// --insecure.
    #[arg(long, value_name = "ADDR")]
    pub web: Option<SocketAddr>,
    /// Real-time flags of the control thread.
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    /// `--transport udp|zenoh`, `--zenoh-config`, `--zenoh-track`. With zenoh the estimates
    /// arrive on `<prefix>/<track>/estimates` and the `sim` link puts the commands on
    /// `<prefix>/<track>/car/<car_id>/command`; `net.listen` and `link.sim.send_to` are then
    /// unused.
    #[command(flatten)]
    pub transport: racecars_transport::TransportArgs,
    /// `vcu identify run`: drive an identification experiment instead of the preset's plan
    /// (not a flag of `vcu run`).
    #[arg(skip)]
    pub identify: Option<racecars_ident::experiment::Kind>,
    /// `vcu identify run --reverse`: the config's track replaced (not a flag of `vcu run`).
    #[arg(skip)]
    pub track_override: Option<PathBuf>,
}

/// The opt-in real-time flags on the command line (`vcu run`, passed on by `vcu bench loop`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RealtimeArgs {
    /// SCHED_FIFO priority of the control thread (overrides `realtime.sched_fifo_priority`).
    #[arg(long, value_name = "PRIORITY")]
    pub sched_fifo: Option<i32>,
    /// Pin the control thread to this CPU (overrides `realtime.cpu`).
    #[arg(long, value_name = "CPU")]
    pub cpu: Option<usize>,
    /// Lock all memory, mlockall(MCL_CURRENT | MCL_FUTURE) (sets `realtime.mlockall`).
    #[arg(long)]
    pub mlockall: bool,
}

impl RealtimeArgs {
    /// The flags as `vcu run` arguments, and a short description of each.
    pub fn to_cli(&self) -> (Vec<String>, Vec<String>) {
        let (mut args, mut what) = (Vec::new(), Vec::new());
        if let Some(p) = self.sched_fifo {
            args.extend(["--sched-fifo".into(), p.to_string()]);
            what.push(format!("SCHED_FIFO {p}"));
        }
        if let Some(c) = self.cpu {
            args.extend(["--cpu".into(), c.to_string()]);
            what.push(format!("CPU {c}"));
        }
        if self.mlockall {
            args.push("--mlockall".into());
            what.push("mlockall".into());
        }
        (args, what)
    }
}

impl Args {
    /// What the service is asked.
    pub fn request(&self) -> RunRequest {
        RunRequest {
            config: self.config.clone(),
            laps: self.laps,
            duration_s: self.duration,
            car_id: self.car_id,
            pace: self.pace,
            listen: self.listen,
            link_to: self.link_to,
            insecure: self.insecure,
            stats_every_s: self.stats_every,
            record: self.record.clone(),
            web: self.web,
            sched_fifo: self.realtime.sched_fifo,
            cpu: self.realtime.cpu,
            mlockall: self.realtime.mlockall,
            identify: self.identify,
            track_override: self.track_override.clone(),
        }
    }
}

/// Run `vcu run`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    super::init_tracing();
    let done = racecars_vcu_runtime::serve::run(&args.request(), &args.transport)?;
    if args.json {
        let mut v = serde_json::to_value(&done.report)?;
        if let Some(r) = &done.recorded {
            v["recording"] = serde_json::to_value(r)?;
        }
        super::print_json(out, &v)?;
    } else {
        print_table(&done.report, out)?;
    }
    if let Some(r) = done.recorded
        && r.dropped > 0
    {
        anyhow::bail!(
            "--record: {} of {} records were dropped (the writer fell behind)",
            r.dropped,
            r.records + r.dropped
        );
    }
    Ok(())
}

fn print_table(r: &ServiceReport, out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "vcu run: preset {}, N = {}, loop {}, link {}",
        r.preset, r.horizon, r.loop_mode, r.link
    )?;
    crate::output::write_lap_table(&r.run.laps, out)?;
    let d = &r.datagrams;
    let rows: [(&str, String); 9] = [
        ("completed laps", r.run.completed_laps.to_string()),
        (
            "off-track steps (estimate)",
            r.run.off_track_steps.to_string(),
        ),
        (
            "max lateral offset",
            format!("{:.3} m", r.run.max_lateral_offset_m),
        ),
        (
            "steps / overruns / stopped",
            format!("{} / {} / {}", r.run.steps, r.overruns, r.stopped_steps),
        ),
        ("watchdog stops", r.stale_stops.to_string()),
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
        (
            "commands sent / dropped",
            format!("{} / {}", r.link_stats.sent, r.link_stats.dropped),
        ),
        (
            "latency compensated [ms]",
            format!(
                "median {:.2}  p99 {:.2}",
                r.latency_ms.median, r.latency_ms.p99
            ),
        ),
        ("wall time", format!("{:.2} s", r.wall_time_s)),
    ];
    for (k, v) in rows {
        writeln!(out, "  {k:<34} {v}")?;
    }
    if let Some(b) = &r.run.braking {
        let line = crate::output::braking_line(b);
        writeln!(out, "  {:<34} {line}", "braking at the end (estimate)")?;
    }
    if let Some(a) = &r.avoidance {
        writeln!(
            out,
            "  {:<34} {} on the grid / {} blocked / {} stopping / {} failed plans",
            "avoidance steps", a.avoidance_steps, a.blocked_steps, a.stop_steps, a.plan_failures
        )?;
    }
    if let Some(g) = r.min_gap_m {
        writeln!(
            out,
            "  {:<34} {g:.3} m, {} contacts",
            "min gap to obstacles (estimate)", r.run.collisions
        )?;
    }
    if r.estop_steps > 0 || r.estop_refused > 0 {
        writeln!(
            out,
            "  {:<34} {} steps latched, {} requests refused, request -> stop {}",
            "e-stop (web view)",
            r.estop_steps,
            r.estop_refused,
            r.estop_latency_ms
                .map_or("-".to_string(), |l| format!("{l:.2} ms"))
        )?;
    }
    for a in &r.alarms {
        writeln!(
            out,
            "  {:<34} {} (first at {:.2} s)",
            format!("ALARM {}", a.cause),
            a.count,
            a.first_s
        )?;
    }
    writeln!(out, "  phase [ms]        median      p99      max")?;
    let p = &r.phases_ms;
    for (name, v) in [
        ("receive", p.receive),
        ("predict", p.predict),
        ("reference", p.reference),
        ("avoid", p.avoid),
        ("plan (avoiding)", p.plan),
        ("prepare", p.prepare),
        ("feedback", p.feedback),
        ("send", p.send),
        ("step", p.step),
        ("estimate->command", p.estimate_in_to_command_out),
    ] {
        writeln!(
            out,
            "  {name:<17} {:>7.3}  {:>7.3}  {:>7.3}",
            v.median, v.p99, v.max
        )?;
    }
    Ok(())
}
