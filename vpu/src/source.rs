//! Frame sources: a camera, a GStreamer pipeline, a video file, a directory of images
//! (OpenCV videoio and imgcodecs), or the synthetic camera fed by the simulator's Truth.
//!
//! **Capture times.** A camera frame is stamped with CLOCK_REALTIME right after `grab()`
//! returns (the exposure ended a transfer time earlier, which the VCU's latency
//! compensation cannot see; with the thesis's USB3 camera about 2 ms). A file or directory
//! frame is stamped `index * frame interval`. A synthetic frame carries the Truth's
//! simulation time, the same clock the simulator runs on.

use anyhow::{Context, Result, bail};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};
use racecars_protocol::{MAX_DATAGRAM_LEN, Message, Receiver, Timestamp, Truth};
use racecars_track::Track;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::config::{Backend, Device, SourceConfig};

/// What came with a frame.
#[derive(Debug, Clone)]
pub struct FrameMeta {
    /// Capture time on the source's clock (see the module docs), as sent.
    pub capture: Timestamp,
    /// The same instant on a clock that never steps back, s, for the filter's intervals: a
    /// live camera's monotonic clock (CLOCK_REALTIME may be stepped by NTP), the index
    /// times of a file or directory, the simulation time of a Truth.
    pub filter_time: f64,
    /// The source started over (the simulator was restarted): forget the tracks.
    pub restart: bool,
    /// Wall-clock instant the frame (synthetic: its Truth) was in hand, for the VPU's own
    /// latency.
    pub received: Instant,
    /// The truth the frame was rendered from (synthetic source only).
    pub truth: Option<Truth>,
}

/// A stream of BGR frames.
pub trait FrameSource {
    /// Fills `frame` with the next frame; `Ok(None)` at the end of a finite source or when
    /// `stop()` turned true while waiting (it is asked at least every 100 ms).
    fn next_frame(&mut self, frame: &mut Mat, stop: &dyn Fn() -> bool)
    -> Result<Option<FrameMeta>>;
    /// A line for the log.
    fn describe(&self) -> String;
    /// Inputs overtaken before they became a frame (synthetic: Truths).
    fn skipped(&self) -> u64 {
        0
    }
}

/// Nanoseconds since the Unix epoch.
pub fn realtime_now() -> Timestamp {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO);
    Timestamp(d.as_nanos().min(u64::MAX as u128) as u64)
}

/// Opens the configured source. The synthetic source needs the track (and renders with
/// the scene file's camera).
pub fn open(cfg: &SourceConfig, track: &Track) -> Result<Box<dyn FrameSource>> {
    Ok(match cfg {
        SourceConfig::Camera {
            device,
            backend,
            width,
            height,
            fps,
            exposure,
            gain,
            white_balance_k,
        } => {
            let api = match backend {
                Backend::Any => videoio::CAP_ANY,
                Backend::V4l2 => videoio::CAP_V4L2,
                Backend::Xiapi => {
                    let has =
                        videoio::has_backend(videoio::VideoCaptureAPIs::CAP_XIAPI).unwrap_or(false);
                    if !has {
                        bail!(
                            "source.backend = \"xiapi\": this OpenCV was built without the XIAPI backend (Debian's is); use backend = \"v4l2\" or an OpenCV built with XIMEA's SDK"
                        );
                    }
                    videoio::CAP_XIAPI
                }
            };
            let (cap, name) = match device {
                Device::Index(i) => (videoio::VideoCapture::new(*i, api)?, format!("camera {i}")),
                Device::Path(p) => (
                    videoio::VideoCapture::from_file(p, api)?,
                    format!("camera {p}"),
                ),
            };
            let mut s = CaptureSource::opened(cap, name, None)?;
            let props = [
                (videoio::CAP_PROP_FRAME_WIDTH, width.map(f64::from), "width"),
                (
                    videoio::CAP_PROP_FRAME_HEIGHT,
                    height.map(f64::from),
                    "height",
                ),
                (videoio::CAP_PROP_FPS, *fps, "fps"),
                (videoio::CAP_PROP_EXPOSURE, *exposure, "exposure"),
                (videoio::CAP_PROP_GAIN, *gain, "gain"),
            ];
            if white_balance_k.is_some() {
                s.set(videoio::CAP_PROP_AUTO_WB, Some(0.0), "white_balance_k")?;
            }
            for (prop, v, key) in props {
                s.set(prop, v, key)?;
            }
            s.set(
                videoio::CAP_PROP_WB_TEMPERATURE,
                *white_balance_k,
                "white_balance_k",
            )?;
            s.realtime = true;
            Box::new(s)
        }
        SourceConfig::Gstreamer { pipeline } => {
            let cap = videoio::VideoCapture::from_file(pipeline, videoio::CAP_GSTREAMER)?;
            let mut s = CaptureSource::opened(cap, format!("gstreamer `{pipeline}`"), None)?;
            s.realtime = true;
            Box::new(s)
        }
        SourceConfig::File {
            path,
            frame_interval_s,
        } => {
            if !path.is_file() {
                bail!("source.path: {} is not a readable file", path.display());
            }
            let cap = videoio::VideoCapture::from_file(path.as_os_str(), videoio::CAP_ANY)?;
            let mut s = CaptureSource::opened(cap, format!("file {}", path.display()), None)?;
            let fps = s.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
            s.interval = Some(frame_interval_s.unwrap_or(if fps.is_finite() && fps > 0.0 {
                1.0 / fps
            } else {
                0.01
            }));
            Box::new(s)
        }
        SourceConfig::Dir {
            path,
            frame_interval_s,
        } => Box::new(DirSource::open(path, *frame_interval_s)?),
        SourceConfig::Synthetic { scene, listen } => {
            let scene_cfg = match scene {
                Some(p) => SceneConfig::from_file(p)?,
                None => SceneConfig::default(),
            };
            let camera = SyntheticCamera::new(&scene_cfg, track)?;
            Box::new(SyntheticSource::bind(camera, *listen)?)
        }
    })
}

/// OpenCV's VideoCapture (camera, GStreamer, file).
pub struct CaptureSource {
    cap: videoio::VideoCapture,
    name: String,
    /// File sources: the capture interval.
    interval: Option<f64>,
    index: u64,
    realtime: bool,
    failures: u32,
    started: Instant,
}

impl CaptureSource {
    fn opened(cap: videoio::VideoCapture, name: String, interval: Option<f64>) -> Result<Self> {
        if !cap.is_opened()? {
            bail!(
                "{name}: could not be opened (no such device or file, no permission, or no backend for it)"
            );
        }
        Ok(Self {
            cap,
            name,
            interval,
            index: 0,
            realtime: false,
            failures: 0,
            started: Instant::now(),
        })
    }

    fn set(&mut self, prop: i32, value: Option<f64>, key: &str) -> Result<()> {
        if let Some(v) = value {
            let ok = self.cap.set(prop, v)?;
            if !ok {
                tracing::warn!("{}: the backend ignored source.{key} = {v}", self.name);
            }
        }
        Ok(())
    }
}

/// Consecutive failed reads after which a live source is given up.
const MAX_READ_FAILURES: u32 = 50;

impl FrameSource for CaptureSource {
    fn next_frame(
        &mut self,
        frame: &mut Mat,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<FrameMeta>> {
        loop {
            if stop() {
                return Ok(None);
            }
            let grabbed = self.cap.grab()?;
            let capture = realtime_now();
            let mono = self.started.elapsed().as_secs_f64();
            let ok = grabbed && self.cap.retrieve(frame, 0)? && !frame.empty();
            if ok {
                self.failures = 0;
                let (capture, filter_time) = match self.interval {
                    Some(dt) if !self.realtime => {
                        let t = self.index as f64 * dt;
                        (Timestamp::from_secs_f64(t), t)
                    }
                    _ => (capture, mono),
                };
                self.index += 1;
                return Ok(Some(FrameMeta {
                    capture,
                    filter_time,
                    restart: false,
                    received: Instant::now(),
                    truth: None,
                }));
            }
            if !self.realtime {
                return Ok(None); // end of the file
            }
            self.failures += 1;
            if self.failures >= MAX_READ_FAILURES {
                bail!(
                    "{}: {MAX_READ_FAILURES} reads in a row gave no frame",
                    self.name
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

/// Images of a directory, in name order.
pub struct DirSource {
    files: Vec<PathBuf>,
    next: usize,
    interval: f64,
    dir: PathBuf,
}

impl DirSource {
    /// Lists the images of `dir`.
    pub fn open(dir: &Path, interval: f64) -> Result<Self> {
        let rd = std::fs::read_dir(dir)
            .with_context(|| format!("source.path: reading directory {}", dir.display()))?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension()
                    .and_then(|e| e.to_str())
                    .map(|e| {
                        matches!(
                            e.to_ascii_lowercase().as_str(),
                            "png" | "jpg" | "jpeg" | "bmp" | "tif" | "tiff" | "ppm"
                        )
                    })
                    .unwrap_or(false)
            })
            .collect();
        files.sort();
        if files.is_empty() {
            bail!(
                "source.path: {} holds no images (png, jpg, bmp, tif, ppm)",
                dir.display()
            );
        }
        Ok(Self {
            files,
            next: 0,
            interval,
            dir: dir.to_owned(),
        })
    }
}

impl FrameSource for DirSource {
    fn next_frame(
        &mut self,
        frame: &mut Mat,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<FrameMeta>> {
        if stop() || self.next >= self.files.len() {
            return Ok(None);
        }
        let path = &self.files[self.next];
        let img = imgcodecs::imread(path.as_os_str(), imgcodecs::IMREAD_COLOR)?;
        if img.empty() {
            bail!("{}: not a readable image", path.display());
        }
        *frame = img;
        let t = self.next as f64 * self.interval;
        self.next += 1;
        Ok(Some(FrameMeta {
            capture: Timestamp::from_secs_f64(t),
            filter_time: t,
            restart: false,
            received: Instant::now(),
            truth: None,
        }))
    }

    fn describe(&self) -> String {
        format!(
            "directory {} ({} images)",
            self.dir.display(),
            self.files.len()
        )
    }
}

/// A Truth this far (s) behind the last one means the simulator restarted.
const RESTART_S: f64 = 0.5;

/// The synthetic camera, rendering the newest Truth that arrived.
pub struct SyntheticSource {
    camera: SyntheticCamera,
    socket: UdpSocket,
    receiver: Receiver,
    buf: Vec<u8>,
    addr: SocketAddr,
    last_sim_time: Option<Timestamp>,
    /// Truths that arrived but were overtaken by a newer one before a frame was rendered.
    pub skipped: u64,
}

impl SyntheticSource {
    /// Binds the Truth socket.
    pub fn bind(camera: SyntheticCamera, listen: SocketAddr) -> Result<Self> {
        let socket =
            UdpSocket::bind(listen).with_context(|| format!("source.listen: binding {listen}"))?;
        socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        let addr = socket.local_addr()?;
        Ok(Self {
            camera,
            socket,
            receiver: Receiver::new(None, 8),
            buf: vec![0; MAX_DATAGRAM_LEN],
            addr,
            last_sim_time: None,
            skipped: 0,
        })
    }

    /// Where Truth is received (the bound port when 0 was asked).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    fn take_truth(&mut self, blocking: bool) -> Result<Option<Truth>> {
        self.socket.set_nonblocking(!blocking)?;
        match self.socket.recv(&mut self.buf) {
            Ok(n) => Ok(match self.receiver.receive(&self.buf[..n]) {
                Some((_, Message::Truth(t))) => Some(t),
                _ => None,
            }),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e).context("receiving Truth"),
        }
    }
}

impl FrameSource for SyntheticSource {
    fn next_frame(
        &mut self,
        frame: &mut Mat,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<FrameMeta>> {
        // Wait for a truth newer than the last one rendered, then take the newest of those
        // queued (a camera drops the frames it has no time for, too).
        loop {
            let mut newest: Option<(Truth, Instant)> = None;
            while newest.is_none() {
                if stop() {
                    return Ok(None);
                }
                newest = self.take_truth(true)?.map(|t| (t, Instant::now()));
            }
            while let Some(t) = self.take_truth(false)? {
                self.skipped += 1;
                newest = Some((t, Instant::now()));
            }
            let Some((truth, arrived)) = newest else {
                continue;
            };
            // Out of order or repeated: skipped. Far back: the simulator started over.
            let mut restart = false;
            if let Some(last) = self.last_sim_time
                && truth.sim_time.0 <= last.0
            {
                if last.seconds_since(truth.sim_time) < RESTART_S {
                    continue;
                }
                tracing::warn!(
                    "Truth went back from {:.3} s to {:.3} s: the simulator restarted; tracks reset",
                    last.as_secs_f64(),
                    truth.sim_time.as_secs_f64()
                );
                restart = true;
            }
            self.last_sim_time = Some(truth.sim_time);
            self.camera.render(&truth, frame)?;
            return Ok(Some(FrameMeta {
                capture: truth.sim_time,
                filter_time: truth.sim_time.as_secs_f64(),
                restart,
                received: arrived,
                truth: Some(truth),
            }));
        }
    }

    fn skipped(&self) -> u64 {
        self.skipped
    }

    fn describe(&self) -> String {
        format!("synthetic camera, Truth on {}", self.addr)
    }
}
