//! `vpu run --config FILE`: the VPU as a service.
//!
//! Each frame: acquire, detect (convert, threshold and morphology, contours), filter, send one
//! StateEstimate stamped with the frame's capture time. Per-frame phase times go to the
//! `--log` CSV and into the summary (a table, or `--json`), printed when the source ends,
//! after `--frames`/`--duration`, or on SIGINT/SIGTERM.
//!
//! A frame the pipeline refuses (wrong size or type from a misbehaving source) is counted
//! and answered with a Lost estimate (the VCU stops the car), never with a panic. Until the
//! car is found, every estimate says Lost too: the VCU never drives on a guess.
//!
//! After the first frames the per-frame path makes no Rust heap allocation (tracker, encoding,
//! sending, the log line: crates/vision/tests/alloc.rs counts the tracker's part); OpenCV's
//! C++ side keeps its own small allocations (a `Mat` header per region, contour vectors), and
//! a warning's text is made when a target's health changes (`crate::health`).
//!
//! `--show` opens a window with the overlays of Figures 1.6/1.7 (box, heading, state text)
//! when a display exists (DISPLAY or WAYLAND_DISPLAY), and is ignored with a warning
//! otherwise; `--record-video FILE.avi` writes the annotated frames as an MJPEG AVI at the
//! source's frame rate (`crate::video`) and `--record FILE.mcap` every frame's detections,
//! states and phase times (telemetry).
//!
//! `--realtime` plays a file or directory source at its own frame rate, stamped on the real
//! time clock (`crate::source::Paced`), so that a recording drives a live VCU; without it a
//! file runs as fast as it decodes, stamped on the recording's clock from zero.

use anyhow::{Context, Result, bail};
use clap::Parser;
use opencv::core::{Mat, Point, Scalar};
use opencv::prelude::*;
use opencv::{highgui, imgproc};
use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Message, Timestamp, TrackingStatus};
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use racecars_vision::tracker::{TargetResult, Tracker, TrackerPhases};
use serde::Serialize;
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::config::{SourceConfig, VpuConfig};
use crate::setup;
use crate::source::{self, FrameSource, SyntheticSource};
use crate::stats::{FramePhases, PhaseReport, PhaseStats};
use crate::video::AnnotatedVideo;
use racecars_transport::Wire;

/// `vpu run` options.
#[derive(Debug, Parser)]
pub struct Args {
    /// Configuration file (configs/vpu/*.toml).
    #[arg(long, default_value = "configs/vpu/default.toml")]
    pub config: PathBuf,
    /// Where the estimates go, IP:PORT or HOST:PORT (overrides `net.send_to`); a host name
    /// is resolved once at start-up.
    #[arg(long, value_name = "HOST:PORT")]
    pub send_to: Option<String>,
    /// Also send every estimate here (repeat it: a race's VCUs, one per car, each taking its
    /// own car's estimates); added to `net.also_send_to`.
    #[arg(long, value_name = "HOST:PORT")]
    pub also_send_to: Vec<String>,
    /// Synthetic source: where Truth arrives (overrides `source.listen`; port 0: any).
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// Stop after this many frames.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Stop after this many seconds of wall time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Without a key, send to (and, synthetic source, listen on) addresses other than
    /// loopback anyway (anyone who can reach them can forge datagrams); warned once.
    #[arg(long)]
    pub insecure: bool,
    /// Per-frame CSV: estimate, search mode and phase times. `frame` is the source's 0-based
    /// frame index (file: the frame's position in the video; directory: the image's in name
    /// order; camera, GStreamer and synthetic: frames received by this run, from 0), `seq`
    /// the estimate's `frame_seq` on the wire (1, 2, ... per frame processed).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// A window with the overlays (where a display exists).
    #[arg(long)]
    pub show: bool,
    /// Write the annotated frames to this video file (MJPEG AVI), at the source's frame rate
    /// (the camera's or file's, the configured interval's, else the measured interval).
    #[arg(long, value_name = "FILE.avi")]
    pub record_video: Option<PathBuf>,
    /// File and directory sources: play the frames at their own rate (the file's
    /// timestamps, or the frame interval) and stamp them on the real-time clock, as a
    /// camera's, so that a live VCU takes them. Without it they run as fast as possible,
    /// stamped from 0 on the recording's clock.
    #[arg(long)]
    pub realtime: bool,
    /// Record every frame's detections, filtered states and phase times to this MCAP file
    /// (`/vpu/frame`; `vcu report` plots it, `vcu export` writes its CSV).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// `--transport udp|zenoh`, `--zenoh-config`, `--zenoh-track`. With zenoh the estimates
    /// go out on `<prefix>/<track>/estimates` (one put per estimate, to every VCU) and the
    /// synthetic source takes the Truth from `<prefix>/<track>/truth`; `--send-to`,
    /// `--also-send-to` and `--listen` are then unused.
    #[command(flatten)]
    pub transport: racecars_transport::TransportArgs,
}

/// Where the estimates go: UDP (one socket, a datagram per destination address) or one
/// transport endpoint (a Zenoh put reaches every subscribed VCU).
enum EstimateOut {
    Udp {
        socket: UdpSocket,
        destinations: Vec<SocketAddr>,
    },
    #[cfg(feature = "zenoh")]
    Endpoint(Box<racecars_transport::Endpoint>),
}

impl EstimateOut {
    /// How many destinations (an encoder each: a keyed VCU has a session of its own).
    fn len(&self) -> usize {
        match self {
            EstimateOut::Udp { destinations, .. } => destinations.len(),
            #[cfg(feature = "zenoh")]
            EstimateOut::Endpoint(_) => 1,
        }
    }

    /// The next datagram that came back (a keyed VCU's challenge), without waiting.
    fn try_recv(&self, buf: &mut [u8]) -> Option<usize> {
        match self {
            EstimateOut::Udp { socket, .. } => socket.recv(buf).ok(),
            #[cfg(feature = "zenoh")]
            EstimateOut::Endpoint(e) => {
                use racecars_transport::Transport;
                e.try_recv(buf).ok().flatten().map(|(n, _)| n)
            }
        }
    }

    /// Send `datagram` to destination `i`.
    fn send(&self, i: usize, datagram: &[u8]) -> std::io::Result<()> {
        match self {
            EstimateOut::Udp {
                socket,
                destinations,
            } => socket.send_to(datagram, destinations[i]).map(|_| ()),
            #[cfg(feature = "zenoh")]
            EstimateOut::Endpoint(e) => {
                use racecars_transport::Transport;
                e.send(datagram)
            }
        }
    }

    /// Destination `i`, for messages.
    fn describe(&self, i: usize) -> String {
        match self {
            EstimateOut::Udp { destinations, .. } => destinations[i].to_string(),
            #[cfg(feature = "zenoh")]
            EstimateOut::Endpoint(e) => format!("{e:?}"),
        }
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// SIGINT and SIGTERM raise the stop flag (the summary is still printed).
pub fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// Counts of the run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunSummary {
    /// Frames processed.
    pub frames: u64,
    /// Estimates sent.
    pub sent: u64,
    /// Sends that failed (e.g. nobody listening yet).
    pub send_errors: u64,
    /// Frames the pipeline refused (wrong size or type).
    pub bad_frames: u64,
    /// Frames where the controlled car was measured.
    pub car_found: u64,
    /// Frames sent as Coasting.
    pub coasting: u64,
    /// Frames sent as Lost (including before the first find).
    pub lost: u64,
    /// Frames sent as Suspect (tracked, but doubted: the VCU does not drive on them).
    pub suspect: u64,
    /// Frames that needed a full-frame search.
    pub full_frame: u64,
    /// Synthetic source: Truths overtaken before they were rendered.
    pub truths_skipped: u64,
    /// Challenges taken from the VCU (keyed runs: one per VCU session, see the protocol).
    pub challenges_taken: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Frames per second of wall time.
    pub fps: f64,
    /// Phase times, ms.
    pub phases: Option<PhaseReport>,
    /// `--record`: frames written to the MCAP file.
    pub recorded_frames: Option<u64>,
    /// `--record`: frames the writer could not take (none when all were written).
    pub dropped_records: Option<u64>,
    /// Per target: frames found, confidence, suspect frames, switches, why it is not found,
    /// and the warnings logged (`crate::health`).
    pub targets: Vec<crate::health::TargetSummary>,
}

/// One frame into its pooled record (nothing allocated: the targets' vector has its room).
fn fill_frame(
    r: &mut racecars_telemetry::VpuFrame,
    tr: &Tracker,
    est: &racecars_protocol::StateEstimate,
    fp: &FramePhases,
    full_frame: bool,
) {
    use racecars_vision::kalman::TrackStatus;
    r.frame = est.frame_seq;
    r.full_frame = full_frame;
    r.sent_status = match est.status {
        TrackingStatus::Tracking => 0,
        TrackingStatus::Coasting(_) => 1,
        TrackingStatus::Lost => 2,
        TrackingStatus::Suspect => 3,
    };
    r.targets.clear();
    let room = r.targets.capacity();
    for (i, t) in tr.results().iter().enumerate().take(room) {
        let e = &t.estimate;
        let health = tr.health(i);
        let (status, coasting_frames) = match e.status {
            TrackStatus::Tracking => (0, 0),
            TrackStatus::Coasting(n) => (1, n),
            TrackStatus::Lost => (2, 0),
            TrackStatus::Uninitialised => (3, 0),
        };
        r.targets.push(racecars_telemetry::records::TargetRecord {
            index: i as u32,
            status,
            coasting_frames,
            measured: t.detection.as_ref().map(|d| d.track),
            measured_yaw: t.measured_heading,
            size_m: t.detection.as_ref().map(|d| d.size_m),
            filtered: [e.x, e.y, e.theta, e.v_x_body, e.v_y_body, e.yaw_rate],
            confidence: health.confidence,
            suspect: health.suspect,
        });
    }
    r.phases_ms = racecars_telemetry::records::VpuPhases {
        acquire: fp.acquire_s * 1e3,
        convert: fp.convert_s * 1e3,
        threshold: fp.threshold_s * 1e3,
        contours: fp.contours_s * 1e3,
        filter: fp.filter_s * 1e3,
        send: fp.send_s * 1e3,
        processing: fp.processing_s() * 1e3,
    };
}

/// Runs the service.
pub fn run(args: &Args) -> Result<()> {
    install_signal_handlers();
    let mut cfg = VpuConfig::from_file(&args.config)?;
    let send_key = if args.send_to.is_some() {
        "--send-to"
    } else {
        "net.send_to"
    };
    if let Some(a) = &args.send_to {
        cfg.net.send_to = a.clone();
    }
    // Resolved once: a host name that moves later is not followed.
    let send_to = crate::config::resolve_addr(&cfg.net.send_to, send_key)
        .with_context(|| format!("{}", args.config.display()))?;
    cfg.net
        .also_send_to
        .extend(args.also_send_to.iter().cloned());
    let mut also = Vec::with_capacity(cfg.net.also_send_to.len());
    for (i, a) in cfg.net.also_send_to.iter().enumerate() {
        also.push(
            crate::config::resolve_addr(a, &format!("net.also_send_to[{i}]"))
                .with_context(|| format!("{}", args.config.display()))?,
        );
    }
    let track = setup::load_track(&cfg.track)?;
    let key = match &cfg.net.key_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("net.key_file: reading {}", p.display()))?;
            Some(
                Key::from_hex(text.trim())
                    .with_context(|| format!("net.key_file {}", p.display()))?,
            )
        }
        None => None,
    };
    anyhow::ensure!(
        args.frames != Some(0),
        "--frames must be at least 1 (leave it out to run until stopped)"
    );
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d} (leave it out to run \
             until stopped)"
        );
    }
    anyhow::ensure!(
        !args.realtime
            || matches!(
                cfg.source,
                SourceConfig::File { .. } | SourceConfig::Dir { .. }
            ),
        "--realtime paces a file or directory source; a camera, GStreamer or synthetic source \
         is live already"
    );
    let mut exposed = vec![(send_key, send_to)];
    exposed.extend(also.iter().map(|a| ("net.also_send_to", *a)));
    if let SourceConfig::Synthetic { listen, .. } = &cfg.source {
        let key = if args.listen.is_some() {
            "--listen"
        } else {
            "source.listen"
        };
        exposed.push((key, args.listen.unwrap_or(*listen)));
    }
    if racecars_protocol::check_all_exposures(&exposed, key.is_some(), args.insecure)
        .with_context(|| format!("{}", args.config.display()))?
    {
        tracing::warn!(
            "--insecure: no key, and estimates leave loopback ({}): anyone who can reach \
             the VCU can forge them",
            exposed
                .iter()
                .map(|(w, a)| format!("{w} = {a}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let wire = args.transport.open("racecars-vpu")?;
    let (mut src, calibration): (Box<dyn FrameSource>, _) = match &cfg.source {
        SourceConfig::Synthetic { scene, listen } => {
            let scene_cfg = match scene {
                Some(p) => SceneConfig::from_file(p)?,
                None => SceneConfig::default(),
            };
            let camera = SyntheticCamera::new(&scene_cfg, &track)?;
            let cal = setup::calibration(&cfg, Some(&camera), &track)?;
            let s = match &wire {
                Wire::Udp => {
                    let s = SyntheticSource::bind(camera, args.listen.unwrap_or(*listen))?;
                    if let Some(a) = s.local_addr() {
                        eprintln!("vpu: truth on {a}");
                    }
                    s
                }
                #[cfg(feature = "zenoh")]
                Wire::Zenoh(session, keys) => {
                    let truth = keys.truth();
                    let e = session
                        .endpoint(keys, None, Some(&truth))
                        .context("the Zenoh truth endpoint")?;
                    eprintln!("vpu: truth on zenoh {truth}");
                    SyntheticSource::with_endpoint(camera, e.into(), format!("zenoh {truth}"))
                }
            };
            (Box::new(s), cal)
        }
        other => {
            let cal = setup::calibration(&cfg, None, &track)?;
            (source::open(other, &track)?, cal)
        }
    };
    if args.realtime {
        src = Box::new(source::Paced::new(src));
    }
    tracing::info!("source: {}", src.describe());
    let out = match &wire {
        Wire::Udp => {
            let socket = UdpSocket::bind(if send_to.is_ipv4() {
                "0.0.0.0:0"
            } else {
                "[::]:0"
            })
            .context("binding the estimate socket")?;
            // Non-blocking: the VCU's challenges are read from it between frames.
            socket
                .set_nonblocking(true)
                .context("the estimate socket")?;
            if cfg.net.send_to == send_to.to_string() {
                eprintln!("vpu: sending to {send_to}");
            } else {
                eprintln!("vpu: sending to {send_to} ({})", cfg.net.send_to);
            }
            for a in &also {
                eprintln!("vpu: also sending to {a}");
            }
            EstimateOut::Udp {
                socket,
                destinations: std::iter::once(send_to).chain(also).collect(),
            }
        }
        #[cfg(feature = "zenoh")]
        Wire::Zenoh(session, keys) => {
            let estimates = keys.estimates();
            let e = session
                .endpoint(keys, Some(&estimates), None)
                .context("the Zenoh estimate endpoint")?;
            eprintln!("vpu: sending to zenoh {estimates}");
            EstimateOut::Endpoint(Box::new(e.into()))
        }
    };
    // One encoder per destination: a keyed VCU has a session of its own.
    let mut encoders: Vec<Encoder> = (0..out.len())
        .map(|_| Encoder::with_random_sender(key.clone()))
        .collect();
    let cars: Vec<usize> = cfg
        .targets
        .iter()
        .enumerate()
        .filter_map(|(i, t)| (t.role == racecars_vision::detect::Role::Car).then_some(i))
        .collect();
    let mut buf = vec![0u8; MAX_DATAGRAM_LEN];
    let mut log = match &args.log {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("--log {}", p.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(
                w,
                "frame,seq,capture_s,status,x,y,yaw,vx,vy,yaw_rate,found,full_frame,acquire_ms,convert_ms,threshold_ms,contours_ms,filter_ms,send_ms"
            )?;
            Some(w)
        }
        None => None,
    };
    let show = args.show && display_available();
    if args.show && !show {
        tracing::warn!("--show: no display (DISPLAY/WAYLAND_DISPLAY unset); running headless");
    }
    let mut frame = Mat::default();
    let mut tracker: Option<Tracker> = None;
    let mut calibration = Some(calibration);
    let mut video = args
        .record_video
        .as_ref()
        .map(|p| AnnotatedVideo::new(p.clone(), src.fps()));
    let mut overlay = Mat::default();
    let mut stats = PhaseStats::default();
    let mut summary = RunSummary::default();
    let mut health = crate::health::HealthWatch::new(&cfg.targets);
    let mut phases = TrackerPhases::default();
    let mut recorder = match &args.record {
        Some(p) => {
            anyhow::ensure!(
                p.extension().is_some_and(|e| e == "mcap"),
                "--record {}: an MCAP file (FILE.mcap); the annotated video is --record-video FILE.avi",
                p.display()
            );
            let t0 = source::realtime_now().0;
            Some(
                racecars_telemetry::vcu::start_vpu(
                    p,
                    t0,
                    cfg.targets.len().max(1),
                    &format!(
                        "vpu run --config {}, {} target(s)",
                        args.config.display(),
                        cfg.targets.len()
                    ),
                )
                .with_context(|| format!("--record {}", p.display()))?,
            )
        }
        None => None,
    };
    // The frame loop ahead of ordinary work (the recorder's thread is started already and
    // keeps its own priority).
    match racecars_transport::priority::prefer_this_thread("vpu") {
        Ok(done) => tracing::info!("{done}"),
        Err(why) => tracing::warn!("{why}"),
    }
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut seq: u64 = 0;
    loop {
        if args.frames.is_some_and(|n| summary.frames >= n)
            || args
                .duration
                .is_some_and(|d| start.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        let t0 = Instant::now();
        // An infinite --duration has no deadline (try_: from_secs_f64 would panic on it).
        let deadline = args
            .duration
            .and_then(|d| std::time::Duration::try_from_secs_f64(d.max(0.0)).ok())
            .map(|d| start + d);
        let stop = || STOP.load(Ordering::Relaxed) || deadline.is_some_and(|d| Instant::now() >= d);
        let Some(meta) = src.next_frame(&mut frame, &stop)? else {
            break;
        };
        let acquire_s = t0.elapsed().as_secs_f64();
        if tracker.is_none() {
            let (w, h) = (frame.cols() as u32, frame.rows() as u32);
            let cal = calibration.take().context("calibration already used")?;
            tracker = Some(setup::tracker(&cfg, cal, track.clone(), w, h)?);
            tracing::info!("frames are {w}x{h}");
        }
        let Some(tr) = tracker.as_mut() else {
            bail!("no tracker");
        };
        summary.frames += 1;
        seq += 1;
        if meta.restart {
            tr.reset();
        }
        let ok = match tr.process(&frame, meta.filter_time, &mut phases) {
            Ok(_) => true,
            Err(e) => {
                summary.bad_frames += 1;
                tracing::warn!("frame {seq}: {e}");
                false
            }
        };
        let t_send = Instant::now();
        let send_time = if meta.truth.is_some() {
            // Simulation clock: the capture plus what this frame has taken here.
            Timestamp::from_secs_f64(
                meta.capture.as_secs_f64() + meta.received.elapsed().as_secs_f64(),
            )
        } else {
            source::realtime_now()
        };
        // A keyed VCU answers a sender that is not on its session with a challenge.
        while let Some(n) = out.try_recv(&mut buf) {
            for encoder in &mut encoders {
                if let Ok(true) = encoder.take_challenge_datagram(&buf[..n]) {
                    summary.challenges_taken += 1;
                }
            }
        }
        // One estimate per controlled car (one, or a race's), each to every destination.
        let mut first = None;
        for &car in &cars {
            let mut est = tr.state_estimate_of(car, seq, meta.capture, send_time);
            if !ok {
                est = lost_estimate(est);
            }
            for (i, encoder) in encoders.iter_mut().enumerate() {
                let encoded = match encoder.encode(&Message::StateEstimate(est.clone()), &mut buf) {
                    Ok(n) => Ok(n),
                    Err(e) => {
                        // Never silence the car: what cannot be encoded is sent as Lost.
                        tracing::warn!("frame {seq}: encoding: {e}; sending Lost");
                        est = lost_estimate(est);
                        encoder.encode(&Message::StateEstimate(est.clone()), &mut buf)
                    }
                };
                match encoded {
                    Ok(n) => match out.send(i, &buf[..n]) {
                        Ok(()) => summary.sent += 1,
                        Err(e) => {
                            summary.send_errors += 1;
                            if summary.send_errors == 1 {
                                tracing::warn!("sending to {}: {e}", out.describe(i));
                            }
                        }
                    },
                    Err(e) => {
                        summary.send_errors += 1;
                        tracing::warn!("frame {seq}: encoding: {e}");
                    }
                }
            }
            first.get_or_insert(est);
        }
        // The summary and the log are about the first car (the one car of a single-car run).
        let Some(est) = first else {
            anyhow::bail!("no target has role = \"car\"");
        };
        let send_s = t_send.elapsed().as_secs_f64();
        let fp = FramePhases::new(acquire_s, &phases, send_s);
        stats.record(&fp);
        health.on_frame(tr, seq);
        let car = tr.results()[tr.car_index()];
        if car.detection.is_some() {
            summary.car_found += 1;
        }
        match est.status {
            TrackingStatus::Coasting(_) => summary.coasting += 1,
            TrackingStatus::Lost => summary.lost += 1,
            TrackingStatus::Suspect => summary.suspect += 1,
            TrackingStatus::Tracking => {}
        }
        if phases.detect.full_frame {
            summary.full_frame += 1;
        }
        if let Some(w) = log.as_mut() {
            writeln!(
                w,
                "{},{seq},{:.6},{},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                meta.frame,
                meta.capture.as_secs_f64(),
                status_name(est.status),
                est.pose.x,
                est.pose.y,
                est.pose.yaw,
                est.vx,
                est.vy,
                est.yaw_rate,
                car.detection.is_some() as u8,
                phases.detect.full_frame as u8,
                fp.acquire_s * 1e3,
                fp.convert_s * 1e3,
                fp.threshold_s * 1e3,
                fp.contours_s * 1e3,
                fp.filter_s * 1e3,
                fp.send_s * 1e3,
            )?;
        }
        if let Some(r) = recorder.as_mut()
            && let Some(mut slot) = r.slot()
        {
            fill_frame(&mut slot, tr, &est, &fp, phases.detect.full_frame);
            slot.t_s = start.elapsed().as_secs_f64();
            r.commit(slot);
        }
        if show || args.record_video.is_some() {
            draw_overlay(&frame, tr, &mut overlay, &est)?;
            if show {
                highgui::imshow("vpu", &overlay)?;
                if highgui::wait_key(1)? == 27 {
                    break; // Esc
                }
            }
            if let Some(v) = video.as_mut() {
                v.write(&overlay, meta.filter_time)?;
            }
        }
        if last_report.elapsed().as_secs_f64() >= 5.0 {
            last_report = Instant::now();
            let r = stats.report();
            tracing::info!(
                "{} frames, car {:?}, processing median {:.3} ms p99 {:.3} ms",
                summary.frames,
                est.status,
                r.processing.median,
                r.processing.p99
            );
        }
    }
    if let Some(mut w) = log {
        w.flush()?;
    }
    if let Some(v) = video {
        v.finish()?;
    }
    if let (Some(r), Some(p)) = (recorder, &args.record) {
        let failure = r.failure();
        let s = r
            .finish()
            .with_context(|| format!("--record {}", p.display()))?;
        eprintln!(
            "recorded {} frames ({:.1} MB) to {}; {} dropped",
            s.records,
            s.bytes as f64 / 1e6,
            p.display(),
            s.dropped
        );
        if let Some(f) = failure {
            bail!("--record {}: the writer failed: {f}", p.display());
        }
        summary.recorded_frames = Some(s.records);
        summary.dropped_records = Some(s.dropped);
    }
    summary.truths_skipped = src.skipped();
    summary.wall_s = start.elapsed().as_secs_f64();
    summary.fps = summary.frames as f64 / summary.wall_s.max(1e-9);
    summary.phases = Some(stats.report());
    summary.targets = health.summary();
    print_summary(&summary, args.json)?;
    if let Some(d) = summary.dropped_records.filter(|&d| d > 0) {
        bail!(
            "--record: {d} of {} frames were not recorded (the writer fell behind)",
            summary.frames
        );
    }
    Ok(())
}

/// The estimate as Lost: status, zero pose, velocities and variances, no obstacles.
fn lost_estimate(e: racecars_protocol::StateEstimate) -> racecars_protocol::StateEstimate {
    racecars_protocol::StateEstimate {
        status: TrackingStatus::Lost,
        pose: racecars_protocol::Pose::default(),
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        variances: [0.0; 6],
        obstacles: racecars_protocol::ObstacleList::new(),
        ..e
    }
}

fn status_name(s: TrackingStatus) -> &'static str {
    match s {
        TrackingStatus::Tracking => "tracking",
        TrackingStatus::Coasting(_) => "coasting",
        TrackingStatus::Lost => "lost",
        TrackingStatus::Suspect => "suspect",
    }
}

fn display_available() -> bool {
    std::env::var_os("DISPLAY").is_some_and(|v| !v.is_empty())
        || std::env::var_os("WAYLAND_DISPLAY").is_some_and(|v| !v.is_empty())
}

fn print_summary(s: &RunSummary, json: bool) -> Result<()> {
    let mut out = std::io::stdout().lock();
    if json {
        super::print_json(s)?;
        return Ok(());
    }
    writeln!(
        out,
        "vpu run: {} frames in {:.1} s ({:.1} fps)",
        s.frames, s.wall_s, s.fps
    )?;
    writeln!(
        out,
        "  sent {} (errors {}), car found in {} frames, coasting {}, lost {}, suspect {}, full-frame searches {}, bad frames {}, truths skipped {}, challenges taken {}",
        s.sent,
        s.send_errors,
        s.car_found,
        s.coasting,
        s.lost,
        s.suspect,
        s.full_frame,
        s.bad_frames,
        s.truths_skipped,
        s.challenges_taken
    )?;
    for t in &s.targets {
        writeln!(
            out,
            "  target `{}` ({}): found in {} frames, confidence median {}, suspect {} frames, switches {}",
            t.name,
            t.role,
            t.found_frames,
            t.confidence_median
                .map_or("-".to_string(), |c| format!("{c:.2}")),
            t.suspect_frames,
            t.switches
        )?;
        for w in &t.warnings {
            writeln!(out, "    WARNING {w}")?;
        }
        if let Some(n) = &t.not_found {
            writeln!(out, "    NOT FOUND at the end: {n}")?;
        }
    }
    if let Some(p) = &s.phases {
        write!(out, "{}", p.table())?;
    }
    Ok(())
}

/// The overlays of Figures 1.6/1.7: each found target's box, the filtered heading as an
/// arrow, and the car's state as text.
pub fn draw_overlay(
    frame: &Mat,
    tracker: &Tracker,
    out: &mut Mat,
    est: &racecars_protocol::StateEstimate,
) -> Result<()> {
    frame.copy_to(out)?;
    let cal = tracker.pipeline().calibration();
    let green = Scalar::new(0.0, 255.0, 0.0, 0.0);
    let red = Scalar::new(0.0, 0.0, 255.0, 0.0);
    for (i, r) in tracker.results().iter().enumerate() {
        let t = &tracker.pipeline().targets()[i];
        draw_target(out, r, t.roof_height_m, cal, green, red)?;
        if let Some(d) = r.detection {
            imgproc::put_text(
                out,
                &t.name,
                Point::new(d.pixel[0] as i32 + 12, d.pixel[1] as i32 - 12),
                imgproc::FONT_HERSHEY_SIMPLEX,
                0.5,
                green,
                1,
                imgproc::LINE_AA,
                false,
            )?;
        }
    }
    let text = format!(
        "{:?}  x {:+.3} m  y {:+.3} m  yaw {:+.1} deg  vx {:+.2} m/s  vy {:+.2} m/s  r {:+.2} rad/s",
        est.status,
        est.pose.x,
        est.pose.y,
        est.pose.yaw.to_degrees(),
        est.vx,
        est.vy,
        est.yaw_rate
    );
    imgproc::put_text(
        out,
        &text,
        Point::new(10, 24),
        imgproc::FONT_HERSHEY_SIMPLEX,
        0.6,
        Scalar::new(255.0, 255.0, 255.0, 0.0),
        1,
        imgproc::LINE_AA,
        false,
    )?;
    Ok(())
}

fn draw_target(
    out: &mut Mat,
    r: &TargetResult,
    height: f64,
    cal: &racecars_vision::calibration::Calibration,
    box_colour: Scalar,
    arrow_colour: Scalar,
) -> Result<()> {
    if let Some(d) = r.detection {
        let mut pts = [opencv::core::Point2f::default(); 4];
        d.rect.points(&mut pts)?;
        for k in 0..4 {
            let (a, b) = (pts[k], pts[(k + 1) % 4]);
            imgproc::line(
                out,
                Point::new(a.x.round() as i32, a.y.round() as i32),
                Point::new(b.x.round() as i32, b.y.round() as i32),
                box_colour,
                1,
                imgproc::LINE_AA,
                0,
            )?;
        }
    }
    let e = &r.estimate;
    if matches!(
        e.status,
        racecars_vision::kalman::TrackStatus::Tracking
            | racecars_vision::kalman::TrackStatus::Coasting(_)
    ) {
        let tip = [e.x + 0.08 * e.theta.cos(), e.y + 0.08 * e.theta.sin()];
        if let (Some(a), Some(b)) = (
            cal.track_to_pixel([e.x, e.y], height),
            cal.track_to_pixel(tip, height),
        ) {
            imgproc::arrowed_line(
                out,
                Point::new(a[0].round() as i32, a[1].round() as i32),
                Point::new(b[0].round() as i32, b[1].round() as i32),
                arrow_colour,
                2,
                imgproc::LINE_AA,
                0,
                0.3,
            )?;
        }
    }
    Ok(())
}
