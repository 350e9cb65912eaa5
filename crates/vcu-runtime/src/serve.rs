//! `vcu run` without its command line: the VCU as a service (thesis Figure 3).
//! StateEstimates arrive over UDP (or Zenoh); each control step runs the planner's reference
//! and the NMPC ([`crate::step`]); the Commands go out through the car link.
//!
//! [`run`] loads the settings ([`RunConfig`], with a [`RunRequest`]'s overrides), plans the
//! lap ([`Setup`]), starts the recorder's and the web view's threads, opens the transport,
//! applies the opt-in real-time flags to the control thread ([`crate::realtime`]; one the
//! system refuses ends the run with an error naming it), and runs the loop on a
//! current-thread tokio runtime; the control step itself is synchronous. Loop modes: `clock`
//! (a step every Ts on the VCU's own clock) or `estimates` (a step per arriving estimate;
//! when none arrives before the newest turns stale, a step runs anyway so the watchdog stops
//! the car, and then one every Ts). The end of the lap count or of `duration_s`, SIGINT and
//! SIGTERM end the run: the car brakes to a standstill along its line (the controller's finish
//! mode, [`crate::service`]; a second signal cuts it short), then D = 0 (steering held) is sent
//! before the report. The watchdog's stop and the e-stop cut the drive at once, braking or not.
//!
//! On stderr: `vcu: listening on ADDR` once the estimate socket is bound (scripts and tests
//! read it to find an ephemeral port), then tracing logs (a line per lap).

use crate::config::{LinkKind, LoopMode, ModelChoice, RunConfig};
use crate::link::{CarLink, DryRunLink, LinkGuard, SerialLink, SimLink};
use crate::service::{Service, ServiceParts, ServiceReport, StepEnd};
use crate::setup::{Setup, SetupOptions};
use anyhow::{Context, Result};
use racecars_control::{NmpcTracker, Tracker};
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use racecars_protocol::{Encoder, Key, Receiver};
use racecars_transport::{Endpoint, UdpEndpoint, Wire};
use socket2::{Domain, Protocol, Socket, Type};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

/// What `vcu run` was asked: the settings file and what the command line overrides in it.
#[derive(Debug, Clone, Default)]
pub struct RunRequest {
    /// The service's settings (TOML). Relative paths in it are relative to its own directory.
    pub config: PathBuf,
    /// Stop after this many laps (overrides `laps`).
    pub laps: Option<u32>,
    /// Stop after this much wall time, s (overrides `duration_s`).
    pub duration_s: Option<f64>,
    /// Drive car K of a race (overrides `car_id`).
    pub car_id: Option<u32>,
    /// Drive at this fraction of the car's speed limit, in (0, 1] (overrides `pace`).
    pub pace: Option<f64>,
    /// Where the estimates arrive (overrides `net.listen`).
    pub listen: Option<SocketAddr>,
    /// Where the commands go with the simulator's link (overrides `link.sim.send_to`).
    pub link_to: Option<SocketAddr>,
    /// Without a key, bind to and send to addresses other than loopback anyway.
    pub insecure: bool,
    /// A `vcu stats:` line on stderr every this many seconds.
    pub stats_every_s: Option<f64>,
    /// Record every step to this MCAP file.
    pub record: Option<PathBuf>,
    /// Serve the live view (and its e-stop) on this address.
    pub web: Option<SocketAddr>,
    /// SCHED_FIFO priority of the control thread (overrides `realtime.sched_fifo_priority`).
    pub sched_fifo: Option<i32>,
    /// Pin the control thread to this CPU (overrides `realtime.cpu`).
    pub cpu: Option<usize>,
    /// Lock all memory (sets `realtime.mlockall`).
    pub mlockall: bool,
    /// Drive an identification experiment instead of the preset's plan (`vcu identify run`).
    pub identify: Option<racecars_ident::experiment::Kind>,
    /// The config's track replaced (`vcu identify run --reverse`).
    pub track_override: Option<PathBuf>,
}

/// What a run of the service leaves: its report, and the recording's summary with `record`.
pub struct RunOutcome {
    /// The service's report.
    pub report: ServiceReport,
    /// What the recorder wrote (with `record`).
    pub recorded: Option<racecars_telemetry::RecordSummary>,
}

/// Run the service until its laps, its duration or a signal: see the module docs. Records the
/// recorder dropped are not an error here (the caller decides; `vcu run` fails on them).
pub fn run(req: &RunRequest, transport: &racecars_transport::TransportArgs) -> Result<RunOutcome> {
    let mut cfg = RunConfig::from_file(&req.config)?;
    if let Some(t) = &req.track_override {
        cfg.track = t.clone();
    }
    if let Some(l) = req.laps {
        anyhow::ensure!(l > 0, "--laps must be at least 1");
        cfg.laps = Some(l);
    }
    if let Some(d) = req.duration_s {
        anyhow::ensure!(d.is_finite() && d > 0.0, "--duration must be positive");
        cfg.duration_s = Some(d);
    }
    if let Some(k) = req.car_id {
        cfg.car_id = k;
    }
    if let Some(p) = req.pace {
        anyhow::ensure!(
            p.is_finite() && p > 0.0 && p <= 1.0,
            "--pace must be in (0, 1], got {p}"
        );
        cfg.pace = Some(p);
    }
    if let Some(a) = req.listen {
        cfg.net.listen = a;
    }
    if let Some(a) = req.link_to {
        cfg.link.sim.send_to = a;
    }
    if let Some(s) = req.stats_every_s {
        anyhow::ensure!(
            s.is_finite() && s > 0.0,
            "--stats-every must be a positive number of seconds"
        );
    }
    if let Some(p) = req.sched_fifo {
        anyhow::ensure!(
            p > 0,
            "--sched-fifo must be a positive priority (1..=99 on Linux)"
        );
        cfg.realtime.sched_fifo_priority = Some(p);
    }
    if let Some(c) = req.cpu {
        cfg.realtime.cpu = Some(c);
    }
    cfg.realtime.mlockall |= req.mlockall;
    let mut setup = Setup::load(
        &cfg.track,
        &cfg.car,
        &cfg.preset,
        cfg.planner.as_deref(),
        &SetupOptions {
            avoid_config: cfg.avoidance.config.clone(),
            avoid: cfg.avoidance.enabled,
            exact_files: false,
            constant_speed: None,
            pace: cfg.pace,
        },
    )?;
    setup.estimator = cfg.estimator.ekf();
    // An identification run drives the experiment's schedule and ends with it (the car then
    // coasts to rest).
    let driver = req.identify.map(|kind| {
        racecars_ident::experiment::ExperimentDriver::new(
            kind,
            &setup.car,
            &setup.track,
            setup.preset.sample_time_s,
            setup.preset.horizon,
            racecars_ident::experiment::SPEED_LEVELS,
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
    let insecure = racecars_protocol::check_all_exposures(&exposed, key.is_some(), req.insecure)
        .with_context(|| format!("{}", req.config.display()))?;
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
    let outputs = outputs(req, &cfg, &setup)?;
    let wire = transport.open("racecars-vcu")?;
    // The control loop runs on this thread (current-thread runtime): the flags go here, after
    // the planning at start and before the first step.
    if cfg.realtime.any() {
        for applied in crate::realtime::apply(&cfg.realtime)? {
            tracing::info!("real time: {applied}");
        }
    }
    // Ahead of ordinary work on a busy machine: `realtime.nice` strictly, else the services'
    // nice best effort (see racecars_transport::priority).
    match cfg.realtime.nice {
        Some(n) => {
            racecars_transport::priority::set_this_thread_nice(n).map_err(|e| {
                anyhow::anyhow!(
                    "{}: realtime.nice = {n}: refused: {e} (raising a priority needs root, \
                     CAP_SYS_NICE or an RLIMIT_NICE that allows it)",
                    req.config.display()
                )
            })?;
            tracing::info!("real time: control thread at nice {n}");
        }
        None => match racecars_transport::priority::prefer_this_thread("vcu") {
            Ok(done) => tracing::info!("{done}"),
            Err(why) => tracing::warn!("{why}"),
        },
    }
    let opts = ServeOptions {
        stats_every: req.stats_every_s,
        outputs,
        wire,
        brake_at_end: req.identify.is_none(),
    };
    let (report, outputs) = rt.block_on(async {
        if let Some(t) = driver {
            return serve(&req.config, &cfg, &setup, key, t, opts).await;
        }
        match cfg.model {
            ModelChoice::Slip => {
                let t = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
                serve(&req.config, &cfg, &setup, key, t, opts).await
            }
            ModelChoice::Kinematic => {
                let t = NmpcTracker::new(KinematicNmpc::new(&setup.car, &setup.preset)?);
                serve(&req.config, &cfg, &setup, key, t, opts).await
            }
        }
    })?;
    let recorded = match (outputs.and_then(|o| o.recorder), &req.record) {
        (Some(r), Some(p)) => Some(crate::record::finish(r, p)?),
        _ => None,
    };
    Ok(RunOutcome { report, recorded })
}

fn udp_socket(addr: SocketAddr, net: &crate::config::NetConfig, bind: bool) -> Result<Socket> {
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

/// What `serve` takes beyond the settings.
struct ServeOptions {
    stats_every: Option<f64>,
    outputs: Option<crate::service::Outputs>,
    /// The transport `--transport` opened (a Zenoh session is opened before the real-time
    /// flags, so that zenoh's threads do not inherit them).
    wire: Wire,
    /// Brake to a standstill along the line at the end (not for an identification run, whose
    /// schedule is not the plan's: it ends with it and the car coasts).
    brake_at_end: bool,
}

/// `--record` and `--web`, started.
fn outputs(
    req: &RunRequest,
    cfg: &RunConfig,
    setup: &Setup,
) -> Result<Option<crate::service::Outputs>> {
    if req.record.is_none() && req.web.is_none() {
        return Ok(None);
    }
    let recorder = match &req.record {
        Some(p) => {
            let how = crate::record::SpecArgs {
                command: "run",
                // An identification run is not the preset's controller: `vcu replay` refuses it.
                model: match (req.identify, cfg.model) {
                    (Some(_), _) => "identify",
                    (None, ModelChoice::Slip) => "slip",
                    (None, ModelChoice::Kinematic) => "kinematic",
                },
                replan: false,
                constant_speed: None,
            };
            Some(crate::record::start(
                p,
                setup,
                &how,
                crate::service::realtime_now().0,
            )?)
        }
        None => None,
    };
    let web = req
        .web
        .map(|addr| crate::record::start_web(setup, addr, req.insecure, ""))
        .transpose()?;
    Ok(Some(crate::service::Outputs {
        recorder,
        web,
        geometry: crate::record::BorderGeometry::of(setup),
        scratch: Box::new(crate::record::new_record(setup, setup.preset.horizon)),
    }))
}

/// Until the next step is due: the next tick (`clock`), or an estimate of this car (another
/// car's does not make a step) or the newest turning stale (`estimates`).
async fn wake<T: Tracker>(svc: &mut Service<T>, mode: LoopMode, tick: &mut tokio::time::Interval) {
    match mode {
        LoopMode::Clock => {
            tick.tick().await;
        }
        LoopMode::Estimates => {
            let until = tokio::time::Instant::now() + svc.idle_timeout();
            while let Ok(Ok(())) =
                tokio::time::timeout_at(until, racecars_transport::readable(svc.socket())).await
            {
                if svc.prefetch().unwrap_or(true) {
                    break;
                }
            }
        }
    }
}

async fn serve<T: Tracker>(
    cfg_path: &std::path::Path,
    cfg: &RunConfig,
    setup: &Setup,
    key: Option<Key>,
    tracker: T,
    opts: ServeOptions,
) -> Result<(ServiceReport, Option<crate::service::Outputs>)> {
    let ServeOptions {
        stats_every,
        outputs,
        wire,
        brake_at_end,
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
                    Some(Box::new(crate::link::TransportLink::new(
                        e.into(),
                        key.clone(),
                        "sim-zenoh",
                    )) as Box<dyn CarLink>)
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
    let ctl = setup.controller(tracker, false)?;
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
        tokio::select! {
            biased;
            _ = sigint.recv() => break "SIGINT",
            _ = sigterm.recv() => break "SIGTERM",
            _ = until_end => break "duration",
            _ = wake(&mut svc, cfg.loop_mode, &mut tick) => {}
        }
        match svc.step().context("receiving estimates")? {
            StepEnd::Continue => {}
            StepEnd::LapsDone => break "laps",
            // Only after begin_finish.
            StepEnd::Finished(_) => break "braking",
        }
    };
    // The end of the run is not a cut: brake to a standstill along the line first (the
    // controller's time bound ends it, the watchdog and the e-stop still cut it at once; a
    // second signal cuts it).
    if brake_at_end && svc.begin_finish() {
        tracing::info!("{why}: braking to a standstill");
        loop {
            tokio::select! {
                biased;
                _ = sigint.recv() => {
                    svc.cut_finish("SIGINT");
                    break;
                }
                _ = sigterm.recv() => {
                    svc.cut_finish("SIGTERM");
                    break;
                }
                _ = wake(&mut svc, cfg.loop_mode, &mut tick) => {}
            }
            if let StepEnd::Finished(_) = svc.step().context("receiving estimates")? {
                break;
            }
        }
    }
    svc.stop();
    tracing::info!("{why}: D = 0 sent, exiting");
    // The report first: it reads the web view's counters from the outputs.
    let report = svc.report();
    Ok((report, svc.take_outputs()))
}
