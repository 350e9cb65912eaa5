//! Frame sources: a camera, a GStreamer pipeline, a video file, a directory of images
//! (OpenCV videoio and imgcodecs), or the synthetic camera fed by the simulator's Truth.
//!
//! **Capture times.** A camera frame is stamped with CLOCK_REALTIME right after `grab()`
//! returns (the exposure ended a transfer time earlier, which the VCU's latency
//! compensation cannot see; with the thesis's USB3 camera about 2 ms). A video file's frame
//! is stamped with the file's own timestamp (OpenCV's `CAP_PROP_POS_MSEC`, from 0 at the
//! first frame) when the backend gives one, else `index * frame interval` (the file's frame
//! rate, or the config's `frame_interval_s`, which when set overrides the file's stamps); a
//! directory's image `index * frame_interval_s`. Those are times on the recording's clock,
//! starting at zero. [`Paced`] (`vpu run --realtime`) plays a file or directory at that
//! clock and restamps its frames on CLOCK_REALTIME, as a camera's, so that a live VCU takes
//! them. A synthetic frame carries the Truth's simulation time, the same clock the
//! simulator runs on.
//!
//! **Frame numbers.** [`FrameMeta::frame`] is the source's own 0-based frame index: for a
//! file the frame's position in the video (what a video tool shows, counting from 0), for a
//! directory the image's position in name order; for a camera or a GStreamer pipeline the
//! frames this run received, from 0 (frames the driver dropped are not counted); for the
//! synthetic source the frames rendered, from 0.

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
    /// The source's 0-based frame index (see the module docs).
    pub frame: u64,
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
    /// The source's frame rate, frames/s, where it states one (a camera's or a file's
    /// `CAP_PROP_FPS`, a configured frame interval); `None`: unknown (synthetic: the
    /// simulator's rate), to be measured from the frames' times.
    fn fps(&self) -> Option<f64> {
        None
    }
}

/// A frame rate that means something: finite and positive.
fn valid_fps(fps: f64) -> Option<f64> {
    (fps.is_finite() && fps > 0.0).then_some(fps)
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
            let fps = valid_fps(s.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0));
            s.nominal_fps = frame_interval_s.map(|dt| 1.0 / dt).or(fps);
            s.interval = Some(frame_interval_s.unwrap_or(fps.map_or(0.01, |f| 1.0 / f)));
            s.own_stamps = frame_interval_s.is_none();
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
    /// File sources: the capture interval (the fallback where the file has no timestamps).
    interval: Option<f64>,
    /// File sources: stamp with the file's own timestamps (`CAP_PROP_POS_MSEC`) when given.
    own_stamps: bool,
    /// File sources: the previous frame's time, s.
    last_t: Option<f64>,
    /// File sources: the stated frame rate (config or file).
    nominal_fps: Option<f64>,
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
            own_stamps: false,
            last_t: None,
            nominal_fps: None,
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
                        let t = self.file_time(dt);
                        (Timestamp::from_secs_f64(t), t)
                    }
                    _ => (capture, mono),
                };
                let index = self.index;
                self.index += 1;
                return Ok(Some(FrameMeta {
                    frame: index,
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

    fn fps(&self) -> Option<f64> {
        if self.realtime {
            valid_fps(self.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0))
        } else {
            self.nominal_fps
        }
    }
}

impl CaptureSource {
    /// A file frame's time on the recording's clock, s: the file's own stamp where it has
    /// one that moves forward, else the previous frame's plus the interval (index times
    /// with a configured interval).
    fn file_time(&mut self, dt: f64) -> f64 {
        let t = if self.own_stamps {
            let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN);
            let own = (ms.is_finite() && ms >= 0.0).then_some(ms / 1e3);
            stamp_or_interval(own, self.last_t, dt)
        } else {
            self.index as f64 * dt
        };
        self.last_t = Some(t);
        t
    }
}

/// The file's stamp `own` when it is later than the previous frame's `last` (or it is the
/// first frame), else `last + dt` (0 for a first frame without one).
fn stamp_or_interval(own: Option<f64>, last: Option<f64>, dt: f64) -> f64 {
    match (own, last) {
        (Some(t), None) => t,
        (Some(t), Some(l)) if t > l => t,
        (_, Some(l)) => l + dt,
        (None, None) => 0.0,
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
        let index = self.next as u64;
        self.next += 1;
        Ok(Some(FrameMeta {
            frame: index,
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

    fn fps(&self) -> Option<f64> {
        valid_fps(1.0 / self.interval)
    }
}

/// A Truth this far (s) behind the last one means the simulator restarted.
const RESTART_S: f64 = 0.5;

/// Where a [`SyntheticSource`]'s Truth arrives.
enum TruthIn {
    /// A UDP socket (`source.listen`), with a read timeout.
    Udp(UdpSocket),
    /// A transport endpoint (Zenoh: subscribed to the truth key).
    #[cfg(feature = "zenoh")]
    Endpoint(Box<racecars_transport::Endpoint>),
}

/// The synthetic camera, rendering the newest Truth that arrived.
pub struct SyntheticSource {
    camera: SyntheticCamera,
    input: TruthIn,
    receiver: Receiver,
    buf: Vec<u8>,
    addr: Option<SocketAddr>,
    /// Where the Truth comes from, for `describe`.
    from: String,
    last_sim_time: Option<Timestamp>,
    /// Frames rendered.
    rendered: u64,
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
        Ok(Self::new(
            camera,
            TruthIn::Udp(socket),
            Some(addr),
            addr.to_string(),
        ))
    }

    /// The Truth from a transport endpoint (`--transport zenoh`: subscribed to the truth
    /// key); `from` names it in `describe`.
    #[cfg(feature = "zenoh")]
    pub fn with_endpoint(
        camera: SyntheticCamera,
        endpoint: racecars_transport::Endpoint,
        from: String,
    ) -> Self {
        Self::new(camera, TruthIn::Endpoint(Box::new(endpoint)), None, from)
    }

    fn new(
        camera: SyntheticCamera,
        input: TruthIn,
        addr: Option<SocketAddr>,
        from: String,
    ) -> Self {
        Self {
            camera,
            input,
            receiver: Receiver::new(None, 8),
            buf: vec![0; MAX_DATAGRAM_LEN],
            addr,
            from,
            last_sim_time: None,
            rendered: 0,
            skipped: 0,
        }
    }

    /// Where Truth is received (the bound port when 0 was asked); `None` for an endpoint
    /// of another transport.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.addr
    }

    // Without the `zenoh` feature the match has one arm.
    #[cfg_attr(not(feature = "zenoh"), allow(clippy::infallible_destructuring_match))]
    fn take_truth(&mut self, blocking: bool) -> Result<Option<Truth>> {
        let socket = match &self.input {
            TruthIn::Udp(s) => s,
            #[cfg(feature = "zenoh")]
            TruthIn::Endpoint(e) => {
                use racecars_transport::Transport;
                let got = if blocking {
                    e.recv_timeout(&mut self.buf, Duration::from_millis(100))
                } else {
                    e.try_recv(&mut self.buf)
                }
                .context("receiving Truth")?;
                return Ok(match got {
                    Some((n, _)) => match self.receiver.receive(&self.buf[..n]) {
                        Some((_, Message::Truth(t))) => Some(t),
                        _ => None,
                    },
                    None => None,
                });
            }
        };
        socket.set_nonblocking(!blocking)?;
        match socket.recv(&mut self.buf) {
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
            let index = self.rendered;
            self.rendered += 1;
            return Ok(Some(FrameMeta {
                frame: index,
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
        format!("synthetic camera, Truth on {}", self.from)
    }
}

/// `vpu run --realtime`: a file or directory source played at its own clock. Frame k is
/// handed on when the time since the first frame reaches its recording time since the
/// first (a source slower than that is not waited for), and is restamped on CLOCK_REALTIME
/// at that instant (the first frame's real time plus its recording offset), as a camera's
/// frame would be, so that a live VCU's staleness watchdog takes it. The filter keeps the
/// recording's times (`filter_time`), whose intervals are the recorded ones.
pub struct Paced {
    inner: Box<dyn FrameSource>,
    /// The first frame: when it was handed on, its real time, its recording time.
    anchor: Option<(Instant, Timestamp, f64)>,
}

impl Paced {
    /// Paces `inner` (whose `filter_time`s are the recording's clock).
    pub fn new(inner: Box<dyn FrameSource>) -> Self {
        Self {
            inner,
            anchor: None,
        }
    }
}

/// Nanoseconds `offset_s` after `t0`.
fn after(t0: Timestamp, offset_s: f64) -> Timestamp {
    Timestamp(t0.0.saturating_add((offset_s.max(0.0) * 1e9).round() as u64))
}

impl FrameSource for Paced {
    fn next_frame(
        &mut self,
        frame: &mut Mat,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<FrameMeta>> {
        let Some(mut meta) = self.inner.next_frame(frame, stop)? else {
            return Ok(None);
        };
        let (i0, r0, s0) = *self
            .anchor
            .get_or_insert_with(|| (Instant::now(), realtime_now(), meta.filter_time));
        let offset = (meta.filter_time - s0).max(0.0);
        let due = Duration::try_from_secs_f64(offset)
            .ok()
            .and_then(|d| i0.checked_add(d))
            .unwrap_or(i0);
        loop {
            if stop() {
                return Ok(None);
            }
            let now = Instant::now();
            if now >= due {
                break;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(100)));
        }
        meta.capture = after(r0, offset);
        meta.received = Instant::now();
        Ok(Some(meta))
    }

    fn describe(&self) -> String {
        format!("{}, played in real time", self.inner.describe())
    }

    fn skipped(&self) -> u64 {
        self.inner.skipped()
    }

    fn fps(&self) -> Option<f64> {
        self.inner.fps()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, Size, Vector};

    fn temp_dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("racecars-vpu-src-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// An MJPEG AVI of `n` 64x48 frames at `fps`.
    fn write_video(path: &Path, n: usize, fps: f64) {
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
        let mut w =
            videoio::VideoWriter::new(path.as_os_str(), fourcc, fps, Size::new(64, 48), true)
                .expect("writer");
        assert!(
            w.is_opened().expect("opened"),
            "cannot write {}",
            path.display()
        );
        for k in 0..n {
            let img = Mat::new_rows_cols_with_default(
                48,
                64,
                opencv::core::CV_8UC3,
                Scalar::all(20.0 * k as f64),
            )
            .expect("mat");
            w.write(&img).expect("write");
        }
        w.release().expect("release");
    }

    fn frames(src: &mut dyn FrameSource) -> Vec<FrameMeta> {
        let mut m = Mat::default();
        let mut out = Vec::new();
        while let Some(meta) = src.next_frame(&mut m, &|| false).expect("frame") {
            out.push(meta);
        }
        out
    }

    fn file(path: &Path, frame_interval_s: Option<f64>) -> Box<dyn FrameSource> {
        let track = racecars_track::Track::from_tum_csv(
            &std::fs::read_to_string(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/tracks/default.csv"),
            )
            .expect("track"),
            "default.csv",
        )
        .expect("track")
        .track;
        let cfg = SourceConfig::File {
            path: path.to_owned(),
            frame_interval_s,
        };
        open(&cfg, &track).expect("open")
    }

    #[test]
    fn a_video_file_is_stamped_with_its_own_times_and_indexed_from_zero() {
        let dir = temp_dir("video");
        let path = dir.join("v.avi");
        write_video(&path, 5, 20.0);
        let mut src = file(&path, None);
        assert!((src.fps().expect("the file's rate") - 20.0).abs() < 1e-6);
        let f = frames(src.as_mut());
        assert_eq!(f.len(), 5);
        for (k, m) in f.iter().enumerate() {
            assert_eq!(m.frame, k as u64);
            let t = 0.05 * k as f64;
            assert!(
                (m.filter_time - t).abs() < 1e-3,
                "frame {k}: {}",
                m.filter_time
            );
            assert!((m.capture.as_secs_f64() - t).abs() < 1e-3, "frame {k}");
        }
        // A configured interval overrides the file's stamps and rate.
        let mut src = file(&path, Some(0.01));
        assert!((src.fps().expect("configured") - 100.0).abs() < 1e-9);
        let f = frames(src.as_mut());
        assert!((f[4].filter_time - 0.04).abs() < 1e-12);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_or_stuck_file_stamps_fall_back_to_the_interval() {
        assert_eq!(stamp_or_interval(Some(0.0), None, 0.01), 0.0);
        assert_eq!(stamp_or_interval(Some(0.04), Some(0.0), 0.01), 0.04);
        // A stamp that does not move forward (a backend that reports 0): the interval.
        assert!((stamp_or_interval(Some(0.0), Some(0.04), 0.01) - 0.05).abs() < 1e-12);
        assert!((stamp_or_interval(None, Some(0.05), 0.01) - 0.06).abs() < 1e-12);
        assert_eq!(stamp_or_interval(None, None, 0.01), 0.0);
    }

    #[test]
    fn a_paced_directory_plays_at_its_rate_on_the_real_time_clock() {
        let dir = temp_dir("paced");
        for k in 0..4 {
            let img =
                Mat::new_rows_cols_with_default(16, 16, opencv::core::CV_8UC3, Scalar::all(10.0))
                    .expect("mat");
            let f = dir.join(format!("f{k}.png"));
            imgcodecs::imwrite(f.as_os_str(), &img, &Vector::new()).expect("png");
        }
        assert_eq!(DirSource::open(&dir, 0.05).expect("dir").fps(), Some(20.0));
        // Unpaced, 1 s apart: as fast as it goes (paced, this would take 3 s).
        let mut fast = DirSource::open(&dir, 1.0).expect("dir");
        let t0 = Instant::now();
        let f = frames(&mut fast);
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "unpaced: as fast as it goes"
        );
        assert_eq!(f.iter().map(|m| m.frame).collect::<Vec<_>>(), [0, 1, 2, 3]);
        assert_eq!(f[0].capture, Timestamp(0), "the recording's clock");

        let before = realtime_now();
        let mut paced = Paced::new(Box::new(DirSource::open(&dir, 0.05).expect("dir")));
        let t0 = Instant::now();
        let f = frames(&mut paced);
        let took = t0.elapsed().as_secs_f64();
        assert!(
            (0.15..2.0).contains(&took),
            "3 intervals of 50 ms took {took} s"
        );
        assert_eq!(f.len(), 4);
        // Real-time stamps, 50 ms apart, no later than the frame was handed on.
        assert!(f[0].capture.0 >= before.0, "on CLOCK_REALTIME");
        for w in f.windows(2) {
            let dt = w[1].capture.seconds_since(w[0].capture);
            assert!((dt - 0.05).abs() < 1e-6, "{dt}");
            assert!((w[1].filter_time - w[0].filter_time - 0.05).abs() < 1e-12);
        }
        assert!(f[3].capture.0 <= realtime_now().0);
        // Stopping while waiting ends it.
        let mut paced = Paced::new(Box::new(DirSource::open(&dir, 10.0).expect("dir")));
        let mut m = Mat::default();
        assert!(
            paced
                .next_frame(&mut m, &|| false)
                .expect("first")
                .is_some()
        );
        let t0 = Instant::now();
        let stop = || t0.elapsed() > Duration::from_millis(200);
        assert!(paced.next_frame(&mut m, &stop).expect("stopped").is_none());
        assert!(t0.elapsed() < Duration::from_secs(2));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
