//! `vcu run --config FILE`: the VCU as a service (thesis Figure 3): StateEstimates in over
//! UDP, planner reference and NMPC per step, Commands out through the car link.
//!
//! The settings are one TOML file (`configs/vcu/default.toml` shows every key). The loop runs
//! on a current-thread tokio runtime; the control step itself is synchronous. Loop modes:
//! `clock` (a step every Ts on the VCU's own clock) or `estimates` (a step per arriving
//! estimate; when none arrives before the newest turns stale, a step runs anyway so the
//! watchdog stops the car, and then one every Ts). Ctrl-C and
//! SIGTERM send D = 0 (steering held) before the summary and exit; so does the end of the
//! lap count or of `duration_s`. Real-time flags (`[realtime]`, or `--sched-fifo`, `--cpu`,
//! `--mlockall`) are opt-in and applied to the control thread before the first step
//! ([`realtime`]); one the system refuses ends the run with an error naming it.
//!
//! On stderr: `vcu: listening on ADDR` once the estimate socket is bound (scripts and tests
//! read it to find an ephemeral port), then tracing logs (a line per lap). On stdout at exit:
//! a table, or with `--json` the report (the keys of `vcu simulate`'s report, plus
//! `overruns`, `stale_stops`, `datagrams` (the receive counters) and `phases_ms`).

#[path = "../run/alarms.rs"]
pub mod alarms;
#[path = "../run/config.rs"]
pub mod config;
#[path = "../run/link.rs"]
pub mod link;
#[path = "../run/predict.rs"]
pub mod predict;
#[path = "../run/realtime.rs"]
pub mod realtime;
#[path = "../run/service.rs"]
pub mod service;

use anyhow::{Context, Result};
use config::{LinkKind, LoopMode, ModelChoice, RunConfig};
use link::{CarLink, DryRunLink, LinkGuard, SerialLink, SimLink};
use racecars_control::{Controller, NmpcTracker, Tracker};
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use racecars_protocol::{Encoder, Key, Receiver};
use racecars_transport::{Endpoint, UdpEndpoint, Wire};
use service::{Service, ServiceParts, ServiceReport, StepEnd};
use socket2::{Domain, Protocol, Socket, Type};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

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

fn udp_socket(addr: SocketAddr, net: &config::NetConfig, bind: bool) -> Result<Socket> {
    let s = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    if bind {
        s.set_reuse_address(net.reuse_address)
            .context("SO_REUSEADDR")?;
        s.set_recv_buffer_size(net.recv_buffer_bytes)
            .context("SO_RCVBUF (net.recv_buffer_bytes)")?;
    }
    if let Some(tos) = net.tos {
        if addr.is_ipv4() {
            s.set_tos_v4(tos).context("IP_TOS (net.tos)")?;
        } else {
            s.set_tclass_v6(tos).context("IPV6_TCLASS (net.tos)")?;
        }
    }
    s.set_nonblocking(true)?;
    let at: SocketAddr = if bind {
        addr
    } else if addr.is_ipv4() {
        if addr.ip().is_loopback() {
            "127.0.0.1:0".parse()?
        } else {
            "0.0.0.0:0".parse()?
        }
    } else {
        "[::]:0".parse()?
    };
    s.bind(&at.into())
        .with_context(|| format!("binding {at}"))?;
    Ok(s)
}

fn read_key(path: &std::path::Path) -> Result<Key> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading key file {}", path.display()))?;
    Key::from_hex(text.trim()).with_context(|| format!("key file {}", path.display()))
}

/// Run `vcu run`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
    let mut cfg = RunConfig::from_file(&args.config)?;
    if let Some(t) = &args.track_override {
        cfg.track = t.clone();
    }
    if let Some(l) = args.laps {
        anyhow::ensure!(l > 0, "--laps must be at least 1");
        cfg.laps = Some(l);
    }
    if let Some(d) = args.duration {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration must be positive");
        cfg.duration_s = Some(d);
    }
    if let Some(k) = args.car_id {
        cfg.car_id = k;
    }
    if let Some(p) = args.pace {
        anyhow::ensure!(
            p.is_finite() && p > 0.0 && p <= 1.0,
            "--pace must be in (0, 1], got {p}"
        );
        cfg.pace = Some(p);
    }
    if let Some(a) = args.listen {
        cfg.net.listen = a;
    }
    if let Some(a) = args.link_to {
        cfg.link.sim.send_to = a;
    }
    if let Some(s) = args.stats_every {
        anyhow::ensure!(
            s.is_finite() && s > 0.0,
            "--stats-every must be a positive number of seconds"
        );
    }
    if let Some(p) = args.realtime.sched_fifo {
        anyhow::ensure!(
            p > 0,
            "--sched-fifo must be a positive priority (1..=99 on Linux)"
        );
        cfg.realtime.sched_fifo_priority = Some(p);
    }
    if let Some(c) = args.realtime.cpu {
        cfg.realtime.cpu = Some(c);
    }
    cfg.realtime.mlockall |= args.realtime.mlockall;
    let mut setup = super::simulate::Setup::load_with(
        &cfg.track,
        &cfg.car,
        &cfg.preset,
        cfg.planner.as_deref(),
        None,
        super::simulate::StartAt::Config,
        &super::simulate::Extras {
            scene: None,
            avoid_config: cfg.avoidance.config.clone(),
            no_avoid: !cfg.avoidance.enabled,
            always: true,
            exact_files: false,
            constant_speed: None,
            pace: cfg.pace,
        },
    )?;
    setup.estimator = cfg.estimator.ekf();
    // An identification run drives the experiment's schedule and ends with it (the car then
    // coasts to rest).
    let driver = args.identify.map(|kind| {
        racecars_ident::experiment::ExperimentDriver::new(
            kind,
            &setup.car,
            &setup.track,
            setup.preset.sample_time_s,
            setup.preset.horizon,
            super::identify::SPEED_LEVELS,
        )
    });
    if let Some(d) = &driver
        && cfg.duration_s.is_none()
    {
        cfg.duration_s = Some(d.max_duration_s());
    }
    let key = cfg.key_file.as_deref().map(read_key).transpose()?;
    let mut exposed = vec![("net.listen", cfg.net.listen)];
    if cfg.link.kind == LinkKind::Sim {
        exposed.push(("link.sim.send_to", cfg.link.sim.send_to));
    }
    let insecure = racecars_protocol::check_all_exposures(&exposed, key.is_some(), args.insecure)
        .with_context(|| format!("{}", args.config.display()))?;
    if insecure {
        tracing::warn!(
            "--insecure: no key, and {} not only on loopback: anyone who can reach them can \
             forge estimates and commands",
            exposed
                .iter()
                .map(|(w, a)| format!("{w} = {a}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    // The recorder's and the web view's threads start before the real-time flags, so that
    // they do not inherit the control thread's scheduling.
    let outputs = outputs(args, &cfg, &setup)?;
    let wire = args.transport.open("racecars-vcu")?;
    // The control loop runs on this thread (current-thread runtime): the flags go here, after
    // the planning at start and before the first step.
    if cfg.realtime.any() {
        for applied in realtime::apply(&cfg.realtime)? {
            tracing::info!("real time: {applied}");
        }
    }
    let opts = ServeOptions {
        stats_every: args.stats_every,
        outputs,
        wire,
    };
    let (report, outputs) = rt.block_on(async {
        if let Some(t) = driver {
            return serve(&args.config, &cfg, &setup, key, t, opts).await;
        }
        match cfg.model {
            ModelChoice::Slip => {
                let t = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
                serve(&args.config, &cfg, &setup, key, t, opts).await
            }
            ModelChoice::Kinematic => {
                let t = NmpcTracker::new(KinematicNmpc::new(&setup.car, &setup.preset)?);
                serve(&args.config, &cfg, &setup, key, t, opts).await
            }
        }
    })?;
    let recorded = match (outputs.and_then(|o| o.recorder), &args.record) {
        (Some(r), Some(p)) => Some(super::record::finish(r, p)?),
        _ => None,
    };
    if args.json {
        let mut v = serde_json::to_value(&report)?;
        if let Some(r) = recorded {
            v["recording"] = serde_json::to_value(r)?;
        }
        serde_json::to_writer_pretty(&mut *out, &v)?;
        writeln!(out)?;
    } else {
        print_table(&report, out)?;
    }
    if let Some(r) = recorded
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

/// What `serve` takes beyond the settings.
struct ServeOptions {
    stats_every: Option<f64>,
    outputs: Option<service::Outputs>,
    /// The transport `--transport` opened (a Zenoh session is opened before the real-time
    /// flags, so that zenoh's threads do not inherit them).
    wire: Wire,
}

/// `--record` and `--web`, started.
fn outputs(
    args: &Args,
    cfg: &RunConfig,
    setup: &super::simulate::Setup,
) -> Result<Option<service::Outputs>> {
    if args.record.is_none() && args.web.is_none() {
        return Ok(None);
    }
    let recorder = match &args.record {
        Some(p) => {
            let how = super::record::SpecArgs {
                command: "run",
                // An identification run is not the preset's controller: `vcu replay` refuses it.
                model: match (args.identify, cfg.model) {
                    (Some(_), _) => "identify",
                    (None, ModelChoice::Slip) => "slip",
                    (None, ModelChoice::Kinematic) => "kinematic",
                },
                replan: false,
                constant_speed: None,
            };
            Some(super::record::start(
                p,
                setup,
                &how,
                service::realtime_now().0,
            )?)
        }
        None => None,
    };
    let web = args
        .web
        .map(|addr| super::record::start_web(setup, addr, args.insecure, ""))
        .transpose()?;
    Ok(Some(service::Outputs {
        recorder,
        web,
        geometry: super::record::BorderGeometry::of(setup),
        scratch: Box::new(super::record::new_record(setup, setup.preset.horizon)),
    }))
}

async fn serve<T: Tracker>(
    cfg_path: &std::path::Path,
    cfg: &RunConfig,
    setup: &super::simulate::Setup,
    key: Option<Key>,
    tracker: T,
    opts: ServeOptions,
) -> Result<(ServiceReport, Option<service::Outputs>)> {
    let ServeOptions {
        stats_every,
        outputs,
        wire,
    } = opts;
    use tokio::signal::unix::{SignalKind, signal};
    let (socket, zenoh_link): (Endpoint, Option<Box<dyn CarLink>>) = match wire {
        Wire::Udp => {
            let sock = udp_socket(cfg.net.listen, &cfg.net, true)?;
            let socket = UdpEndpoint::from_std(sock.into(), None)?;
            let local = socket.local_addr();
            eprintln!("vcu: listening on {local}, link {:?}", cfg.link.kind);
            (socket.into(), None)
        }
        #[cfg(feature = "zenoh")]
        Wire::Zenoh(session, keys) => {
            let estimates = keys.estimates();
            let socket = session
                .endpoint(&keys, None, Some(&estimates))
                .context("the Zenoh estimate endpoint")?;
            let link = match cfg.link.kind {
                LinkKind::Sim => {
                    let to = keys.command(cfg.car_id);
                    let e = session
                        .endpoint(&keys, Some(&to), None)
                        .context("the Zenoh command endpoint")?;
                    eprintln!(
                        "vcu: listening on zenoh {estimates}, link {:?} on zenoh {to}",
                        cfg.link.kind
                    );
                    Some(
                        Box::new(link::TransportLink::new(e.into(), key.clone(), "sim-zenoh"))
                            as Box<dyn CarLink>,
                    )
                }
                _ => {
                    eprintln!(
                        "vcu: listening on zenoh {estimates}, link {:?}",
                        cfg.link.kind
                    );
                    None
                }
            };
            (socket.into(), link)
        }
    };
    let inner: Box<dyn CarLink> = match (cfg.link.kind, zenoh_link) {
        (_, Some(link)) => link,
        (LinkKind::Sim, None) => {
            let to = cfg.link.sim.send_to;
            let s = udp_socket(to, &cfg.net, false)?;
            Box::new(SimLink::new(
                s.into(),
                to,
                cfg.link.sim.reply_to_sender,
                key.clone(),
            )?)
        }
        (LinkKind::Serial, None) => {
            let s = &cfg.link.serial;
            let mut link = SerialLink::new(
                s.path.clone(),
                s.baud,
                s.calibration,
                s.backoff_min_s,
                s.backoff_max_s,
            );
            if let Err(e) = link.open_now() {
                anyhow::ensure!(
                    s.reconnect,
                    "{}: link.serial.path = {}: cannot open it: {e} (set \
                     link.serial.reconnect = true to start anyway and keep trying)",
                    cfg_path.display(),
                    s.path.display()
                );
                tracing::warn!(
                    "serial link: {}: {e}; reconnect = true: starting, and trying again with \
                     backoff (the car gets no command until it opens)",
                    s.path.display()
                );
            }
            Box::new(link)
        }
        (LinkKind::DryRun, None) => Box::new(DryRunLink::default()),
    };
    let mut ctl = Controller::new(tracker, setup.reference.clone(), &setup.car);
    if let Some(a) = setup.avoidance()? {
        ctl = ctl.with_avoidance(a);
    }
    let mut svc = Service::new(ServiceParts {
        outputs,
        stats_every_s: stats_every,
        socket,
        challenger: Encoder::with_random_sender(key.clone()),
        rx: Receiver::new(key, cfg.net.max_senders),
        link: LinkGuard::new(inner, setup.car.limits),
        ctl,
        track: setup.track.clone(),
        car: setup.car.clone(),
        filter: crate::estimator::StateFilter::new(&setup.car, setup.estimator),
        car_id: cfg.car_id,
        stale_after: cfg.stale_after_s,
        laps: cfg.laps,
        preset: setup.preset.name.clone(),
        loop_mode: match cfg.loop_mode {
            LoopMode::Clock => "clock",
            LoopMode::Estimates => "estimates",
        },
    });
    let ts = Duration::from_secs_f64(svc.ts());
    let mut sigint = signal(SignalKind::interrupt()).context("SIGINT handler")?;
    let mut sigterm = signal(SignalKind::terminate()).context("SIGTERM handler")?;
    let deadline = cfg
        .duration_s
        .map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let mut tick = tokio::time::interval(ts);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let why = loop {
        let until_end = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        let wake = async {
            match cfg.loop_mode {
                LoopMode::Clock => {
                    tick.tick().await;
                }
                LoopMode::Estimates => {
                    // Until an estimate of this car arrives (another car's does not make a
                    // step), or the newest turns stale.
                    let until = tokio::time::Instant::now() + svc.idle_timeout();
                    while let Ok(Ok(())) =
                        tokio::time::timeout_at(until, racecars_transport::readable(svc.socket()))
                            .await
                    {
                        if svc.prefetch().unwrap_or(true) {
                            break;
                        }
                    }
                }
            }
        };
        tokio::select! {
            biased;
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
            _ = until_end => break "duration",
            _ = wake => {}
        }
        match svc.step().context("receiving estimates")? {
            StepEnd::Continue => {}
            StepEnd::LapsDone => break "laps",
        }
    };
    svc.stop();
    tracing::info!("{why}: D = 0 sent, exiting");
    // The report first: it reads the web view's counters from the outputs.
    let report = svc.report();
    Ok((report, svc.take_outputs()))
}

fn print_table(r: &ServiceReport, out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "vcu run: preset {}, N = {}, loop {}, link {}",
        r.preset, r.horizon, r.loop_mode, r.link
    )?;
    super::simulate::write_lap_table(&r.run.laps, out)?;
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
