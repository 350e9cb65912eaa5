//! `vpu` as a separate process: Truth from `racecars-sim` in, StateEstimates out over
//! loopback; `vpu calibrate` on a rendered marker image; `vpu eval` and `vpu bench` reports;
//! clear errors for unreadable sources and bad files.

use racecars_integration::{Service, repo_file};
use racecars_protocol::{
    Command, Encoder, Message, Receiver, StateEstimate, Timestamp, TrackingStatus,
};
use std::net::UdpSocket;
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> std::path::PathBuf {
    racecars_integration::temp_dir("vpu", name)
}

/// configs/vpu/default.toml's text with its paths (relative to configs/vpu/) made absolute,
/// for a copy written elsewhere.
fn default_config_text() -> String {
    let text = std::fs::read_to_string(repo_file("configs/vpu/default.toml")).expect("config");
    text.replace("\"../", &format!("\"{}/", repo_file("configs").display()))
}

/// `racecars-sim` in real time publishing Truth to `truth_addr` for `duration` s.
fn truth_sim(truth_addr: &str, duration: &str, extra: &[&str]) -> Service {
    let mut args = vec![
        "--mode",
        "truth",
        "--clock",
        "realtime",
        "--listen",
        "127.0.0.1:0",
        "--send-to",
        truth_addr,
        "--duration",
        duration,
    ];
    args.extend_from_slice(extra);
    Service::start("racecars-sim", &args)
}

fn stderr_text(s: &Service) -> String {
    s.stderr.lock().expect("stderr").join("\n")
}

/// Waits for a process to end and returns (success, stdout, stderr).
fn outcome(mut s: Service, timeout: Duration) -> (bool, String, String) {
    let until = Instant::now() + timeout;
    loop {
        if let Some(status) = s.child.try_wait().expect("wait") {
            std::thread::sleep(Duration::from_millis(50)); // stderr reader catches up
            let mut out = String::new();
            if let Some(mut o) = s.child.stdout.take() {
                use std::io::Read;
                let _ = o.read_to_string(&mut out);
            }
            return (status.success(), out, stderr_text(&s));
        }
        assert!(
            Instant::now() < until,
            "did not finish: {}",
            stderr_text(&s)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `vpu calibrate --synthetic default --out CAL`: the default scene's calibration file.
fn synthetic_calibration(cal: &std::path::Path) {
    let out = cal.display().to_string();
    let args = ["calibrate", "--synthetic", "default", "--out", &out];
    let (ok, _, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
}

/// `vpu run --config CONFIG --frames 1`: (success, stderr).
fn run_one_frame(config: &str) -> (bool, String) {
    let args = [
        "run",
        "--config",
        config,
        "--frames",
        "1",
        "--send-to",
        "127.0.0.1:9",
    ];
    let (ok, _, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    (ok, err)
}

/// The three-process chain without the VCU: the test drives the simulated car with a
/// constant command, the simulator sends Truth to the VPU, the VPU's estimates come to the
/// test and are compared with the simulator's own log of the true pose.
#[test]
fn truth_in_estimates_out_match_the_simulated_car() {
    let dir = temp_dir("loop");
    let log = dir.join("sim.csv");
    let me = UdpSocket::bind("127.0.0.1:0").expect("bind");
    me.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let me_addr = me.local_addr().expect("addr").to_string();
    let vpu = Service::start(
        "vpu",
        &[
            "run",
            "--config",
            "configs/vpu/default.toml",
            "--listen",
            "127.0.0.1:0",
            "--send-to",
            &me_addr,
        ],
    );
    let truth_addr = vpu.wait_for_stderr("vpu: truth on ", Duration::from_secs(60));
    let log_s = log.display().to_string();
    let sim = truth_sim(&truth_addr, "2.5", &["--log", &log_s]);
    let sim_addr = sim.listening_addr();
    let mut enc = Encoder::with_random_sender(None);
    let mut rx = Receiver::new(None, 4);
    let mut buf = vec![0u8; racecars_protocol::MAX_DATAGRAM_LEN];
    let mut out = vec![0u8; racecars_protocol::MAX_DATAGRAM_LEN];
    let mut estimates: Vec<StateEstimate> = Vec::new();
    let start = Instant::now();
    let mut next_cmd = Instant::now();
    while start.elapsed() < Duration::from_secs(4) {
        if Instant::now() >= next_cmd {
            // Slowly along the start straight (the failsafe stops the car without commands).
            let cmd = Command {
                seq: enc.next_seq(),
                steering: 0.0,
                duty_cycle: 0.12,
                estimate_seq: 0,
                issue_time: Timestamp(0),
            };
            let n = enc
                .encode(&Message::Command(cmd), &mut out)
                .expect("encode");
            me.send_to(&out[..n], sim_addr).expect("send");
            next_cmd += Duration::from_millis(20);
        }
        if let Ok(n) = me.recv(&mut buf)
            && let Some((_, Message::StateEstimate(e))) = rx.receive(&buf[..n])
        {
            estimates.push(e);
        }
    }
    drop(sim);
    drop(vpu);
    assert!(estimates.len() > 100, "only {} estimates", estimates.len());
    let text = std::fs::read_to_string(&log).expect("sim log");
    let truth: Vec<[f64; 4]> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .take(4)
                .filter_map(|x| x.parse().ok())
                .collect();
            (v.len() == 4).then(|| [v[0], v[1], v[2], v[3]])
        })
        .collect();
    assert!(truth.len() > 100);
    let mut compared = 0;
    let mut last_capture = 0u64;
    for e in &estimates {
        assert!(
            e.capture_time.0 > last_capture || last_capture == 0,
            "capture times increase"
        );
        last_capture = e.capture_time.0;
        if e.status != TrackingStatus::Tracking || e.frame_seq < 10 {
            continue;
        }
        let t = e.capture_time.as_secs_f64();
        let Some(tr) = truth
            .iter()
            .min_by(|a, b| (a[0] - t).abs().total_cmp(&(b[0] - t).abs()))
        else {
            continue;
        };
        if (tr[0] - t).abs() > 1e-3 {
            continue; // the log has no line for this instant
        }
        let dp = (e.pose.x - tr[1]).hypot(e.pose.y - tr[2]);
        // The issue's 3 mm goal, on the controlled car seen through the synthetic camera.
        assert!(
            dp < 3e-3,
            "t {t}: estimate {:?} vs truth {:?}: {dp} m",
            e.pose,
            tr
        );
        // Wrapped to (-pi, pi]: a flipped heading is 180 degrees off, not 0.
        let d = e.pose.yaw - tr[3];
        let dh = d.sin().atan2(d.cos()).abs();
        assert!(
            dh.to_degrees() < 3.0,
            "t {t}: heading off by {} deg",
            dh.to_degrees()
        );
        compared += 1;
    }
    assert!(
        compared > 50,
        "only {compared} estimates compared with the log"
    );
    // The car moved: the estimate followed it along the straight.
    let xs: Vec<f64> = estimates
        .iter()
        .filter(|e| e.status == TrackingStatus::Tracking)
        .map(|e| e.pose.x)
        .collect();
    let moved = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max) - xs[0];
    assert!(
        moved > 0.05,
        "the car did not move in the estimates ({moved} m)"
    );
}

#[test]
fn calibrate_finds_markers_in_an_image_and_names_bad_ones() {
    use racecars_vision::markers::synthetic_marker_grid;
    use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
    let dir = temp_dir("cal");
    let text = std::fs::read_to_string(repo_file("configs/tracks/default.csv")).expect("track");
    let track = racecars_track::Track::from_tum_csv(&text, "default.csv")
        .expect("track")
        .track;
    let camera = SyntheticCamera::new(&SceneConfig::default(), &track).expect("scene");
    let markers: Vec<[f64; 2]> = synthetic_marker_grid(&camera, &track, 0.4);
    let mut img = opencv::core::Mat::default();
    camera.render_markers(&markers, &mut img).expect("render");
    let img_path = dir.join("markers.png");
    opencv::imgcodecs::imwrite(img_path.as_os_str(), &img, &opencv::core::Vector::new())
        .expect("png");
    let cam = camera.camera();
    let mut file = format!(
        "focal_px = {}\nprincipal = [{}, {}]\ncamera_position_m = [{}, {}, {}]\n",
        cam.focal_px(),
        cam.principal()[0],
        cam.principal()[1],
        cam.position()[0],
        cam.position()[1],
        cam.position()[2]
    );
    for (k, m) in markers.iter().enumerate() {
        let p = cam.project([m[0], m[1], 0.0]).expect("in view");
        // Hints as a hand would click them: 4 px off, in turning directions.
        let a = k as f64;
        file.push_str(&format!(
            "[[markers]]\ntrack = [{}, {}]\npixel = [{}, {}]\n",
            m[0],
            m[1],
            p[0] + 4.0 * a.cos(),
            p[1] + 4.0 * a.sin()
        ));
    }
    let mfile = dir.join("markers.toml");
    std::fs::write(&mfile, &file).expect("write");
    let out = dir.join("cal.toml");
    let args = [
        "calibrate",
        "--markers",
        &mfile.display().to_string(),
        "--image",
        &img_path.display().to_string(),
        "--out",
        &out.display().to_string(),
        "--json",
    ]
    .map(String::from);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, stdout, err) = outcome(Service::start("vpu", &refs), Duration::from_secs(60));
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    assert_eq!(
        report["used"].as_u64(),
        Some(markers.len() as u64),
        "{stdout}"
    );
    // Sub-pixel disc centroids: ~0.5 mm RMS here (see the vision tests); 1.5 mm is the
    // allowance for a 4 px hint error.
    assert!(report["rms_m"].as_f64().expect("rms") < 1.5e-3, "{stdout}");
    let k1 = report["k1"].as_f64().expect("k1");
    assert!(
        (k1 - SceneConfig::default().camera.k1).abs() < 0.01,
        "k1 {k1}"
    );
    let cal =
        racecars_vision::calibration::Calibration::from_file(&out).expect("written file loads");
    assert!(cal.camera_position.is_some() && cal.distortion.is_some());

    // Four markers, three on a line: refused, naming them.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "[[markers]]\ntrack = [0, 0]\npixel = [0, 0]\n[[markers]]\ntrack = [1, 0]\npixel = [10, 0]\n\
         [[markers]]\ntrack = [0, 1]\npixel = [0, 10]\n[[markers]]\ntrack = [2, 0]\npixel = [20, 0]\n",
    )
    .expect("write");
    let args = [
        "calibrate",
        "--markers",
        &bad.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .map(String::from);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, _, err) = outcome(Service::start("vpu", &refs), Duration::from_secs(30));
    assert!(!ok);
    assert!(
        err.contains("markers[0], markers[1] and markers[3]"),
        "{err}"
    );
}

#[test]
fn unreadable_sources_and_bad_files_give_clear_errors() {
    let dir = temp_dir("errors");
    let base = default_config_text();
    let cal = dir.join("cal.toml");
    synthetic_calibration(&cal);
    let top = format!("calibration = \"{}\"", cal.display());
    let with_source = |source: &str| replace_source(&base, &top, source);
    let cases = [
        (
            with_source("kind = \"dir\"\npath = \"/nonexistent/frames\""),
            "source.path",
        ),
        (
            with_source("kind = \"file\"\npath = \"/nonexistent/run.avi\""),
            "source.path",
        ),
        (
            with_source("kind = \"camera\"\ndevice = \"/dev/racecars-no-such-camera\""),
            "could not be opened",
        ),
        (
            with_source("kind = \"camera\"\ndevice = 0\nbackend = \"xiapi\""),
            "XIAPI",
        ),
        (
            base.replace(
                "size_tolerance = 0.45",
                "size_tolerance = 0.45\nsize_tolerence = 1",
            ),
            "size_tolerence",
        ),
        (
            base.replace("length_m = 0.06", "length_m = -0.06"),
            "targets[0].length_m",
        ),
    ];
    for (k, (text, expect)) in cases.iter().enumerate() {
        let path = dir.join(format!("case{k}.toml"));
        std::fs::write(&path, text).expect("write");
        let p = path.display().to_string();
        let (ok, err) = run_one_frame(&p);
        assert!(!ok, "case {k} should fail");
        assert!(err.contains(expect), "case {k}: {err}");
        assert!(!err.contains("panicked"), "case {k}: {err}");
    }
    // A bad calibration file names its key.
    let badcal = dir.join("badcal.toml");
    std::fs::write(
        &badcal,
        "matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\ncamera_position_m = [0, 0, -1]\n",
    )
    .expect("write");
    let text = format!("calibration = \"{}\"\n{base}", badcal.display());
    let path = dir.join("badcal_config.toml");
    std::fs::write(&path, text).expect("write");
    let p = path.display().to_string();
    let (ok, err) = run_one_frame(&p);
    assert!(!ok);
    assert!(
        err.contains("camera_position_m") && err.contains("badcal.toml"),
        "{err}"
    );
}

/// `n` frames of the synthetic camera's default scene on the default track, `dt` s apart,
/// the cars of frame `k` given by `cars(k, track)`.
fn render_mats(
    n: usize,
    dt: f64,
    cars: impl Fn(usize, &racecars_track::Track) -> Vec<racecars_protocol::CarTruth>,
) -> Vec<opencv::core::Mat> {
    use racecars_protocol::{CarList, Truth};
    use racecars_vision::synthetic::{SceneConfig, SyntheticCamera};
    let text = std::fs::read_to_string(repo_file("configs/tracks/default.csv")).expect("track");
    let track = racecars_track::Track::from_tum_csv(&text, "default.csv")
        .expect("track")
        .track;
    let mut camera = SyntheticCamera::new(&SceneConfig::default(), &track).expect("scene");
    (0..n)
        .map(|k| {
            let truth = Truth {
                sim_time: Timestamp::from_secs_f64(dt * k as f64),
                cars: CarList::try_from_slice(&cars(k, &track)).expect("room"),
            };
            let mut img = opencv::core::Mat::default();
            camera.render(&truth, &mut img).expect("render");
            img
        })
        .collect()
}

/// `n` synthetic frames of the car moving along the default track's start, 10 ms apart.
fn rendered_frames(n: usize) -> Vec<opencv::core::Mat> {
    render_mats(n, 0.01, |k, track| {
        let car = racecars_vision::synthetic::car_on_centre_line(
            track,
            0.5 + 0.02 * k as f64,
            2.0,
            [0.06, 0.03],
        );
        vec![racecars_protocol::CarTruth {
            yaw_rate: 0.0,
            ..car
        }]
    })
}

/// The same as PNGs into `dir` (frame000.png, ...).
fn render_frames(
    dir: &std::path::Path,
    n: usize,
    dt: f64,
    cars: impl Fn(usize, &racecars_track::Track) -> Vec<racecars_protocol::CarTruth>,
) {
    std::fs::create_dir_all(dir).expect("dir");
    for (k, img) in render_mats(n, dt, cars).iter().enumerate() {
        let f = dir.join(format!("frame{k:03}.png"));
        opencv::imgcodecs::imwrite(f.as_os_str(), img, &opencv::core::Vector::new()).expect("png");
    }
}

/// A VPU config reading the directory `frames` (the default config, its paths made absolute,
/// with a dir source and the synthetic camera's calibration), edited by `edit`, written to
/// `dir/name`.
fn dir_source_config(
    dir: &std::path::Path,
    frames: &std::path::Path,
    name: &str,
    edit: impl Fn(String) -> String,
) -> std::path::PathBuf {
    let cal = dir.join("cal.toml");
    if !cal.exists() {
        synthetic_calibration(&cal);
    }
    let text = replace_source(
        &default_config_text(),
        &format!("calibration = \"{}\"", cal.display()),
        &format!("kind = \"dir\"\npath = \"{}\"", frames.display()),
    );
    let path = dir.join(name);
    std::fs::write(&path, edit(text)).expect("write");
    path
}

/// configs/vpu/default.toml with `source` for its `[source]` and `top` before it; the paths
/// of the rest as they are.
fn with_source(top: &str, source: &str) -> String {
    let base = std::fs::read_to_string(repo_file("configs/vpu/default.toml")).expect("config");
    replace_source(&base, top, source)
}

/// A config's text with `source` for its `[source]` table and `top` before it all.
fn replace_source(base: &str, top: &str, source: &str) -> String {
    let mut text = format!("{top}\n");
    let mut in_source = false;
    for line in base.lines() {
        if line.starts_with("[source]") {
            in_source = true;
            text.push_str("[source]\n");
            text.push_str(source);
            text.push('\n');
            continue;
        }
        if in_source && line.starts_with('[') {
            in_source = false;
        }
        if !in_source {
            text.push_str(line);
            text.push('\n');
        }
    }
    text
}

/// (fps, frame count) of a video file as OpenCV reads it.
fn video_rate_and_frames(path: &std::path::Path) -> (f64, f64) {
    use opencv::prelude::*;
    use opencv::videoio;
    let cap = videoio::VideoCapture::from_file(path.as_os_str(), videoio::CAP_ANY).expect("open");
    (
        cap.get(videoio::CAP_PROP_FPS).expect("fps"),
        cap.get(videoio::CAP_PROP_FRAME_COUNT).expect("count"),
    )
}

/// Frames from a directory of images: the car is found in each, the summary counts them.
/// The config lives in its own directory and names every file relative to it, while the
/// VPU runs in the repository root: relative paths are the config file's.
#[test]
fn a_directory_of_frames_is_processed() {
    let dir = temp_dir("dir");
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).expect("dir");
    for (k, img) in rendered_frames(4).iter().enumerate() {
        let f = frames.join(format!("frame{k:03}.png"));
        opencv::imgcodecs::imwrite(f.as_os_str(), img, &opencv::core::Vector::new()).expect("png");
    }
    let cal = dir.join("cal.toml");
    synthetic_calibration(&cal);
    std::fs::copy(
        repo_file("configs/tracks/default.csv"),
        dir.join("track.csv"),
    )
    .expect("copy");
    let cfg_dir = dir.join("cfg");
    std::fs::create_dir_all(&cfg_dir).expect("dir");
    // 25 frames/s: the annotated video's rate.
    let text = with_source(
        "calibration = \"../cal.toml\"",
        "kind = \"dir\"\npath = \"../frames\"\nframe_interval_s = 0.04",
    )
    .replace(
        "track = \"../tracks/default.csv\"",
        "track = \"../track.csv\"",
    );
    assert!(text.contains("track = \"../track.csv\""), "{text}");
    let path = cfg_dir.join("dir.toml");
    std::fs::write(&path, text).expect("write");
    let p = path.display().to_string();
    let video = dir.join("annotated.avi");
    let csv = dir.join("frames.csv");
    let mcap = dir.join("frames.mcap");
    let (v_s, c_s) = (video.display().to_string(), csv.display().to_string());
    let m_s = mcap.display().to_string();
    let args = [
        "run",
        "--config",
        &p,
        "--send-to",
        "127.0.0.1:9",
        "--json",
        "--record-video",
        &v_s,
        "--log",
        &c_s,
        "--record",
        &m_s,
    ];
    let (ok, stdout, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    assert_eq!(v["frames"].as_u64(), Some(4), "{stdout}");
    assert_eq!(v["car_found"].as_u64(), Some(4), "{stdout}");
    assert_eq!(v["bad_frames"].as_u64(), Some(0), "{stdout}");
    assert!(
        v["phases"]["processing"]["median"].as_f64().is_some(),
        "{stdout}"
    );
    // The annotated video has the four frames (MJPEG: tens of kB each, not an empty file), at
    // the source's 25 frames/s.
    let size = std::fs::metadata(&video).expect("video written").len();
    assert!(size > 4 * 10_000, "video of {size} bytes");
    let (fps, n) = video_rate_and_frames(&video);
    assert!(
        (fps - 25.0).abs() < 1e-6 && n == 4.0,
        "{fps} frames/s, {n} frames"
    );
    // The telemetry: one /vpu/frame per frame, the car measured and tracked in each, with its
    // phase times.
    let rec = racecars_telemetry::Recording::read(&mcap).expect("recording");
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    let frames: Vec<racecars_telemetry::VpuFrame> = rec
        .parse(racecars_telemetry::TOPIC_VPU_FRAME)
        .expect("frames");
    assert_eq!(frames.len(), 4);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.frame, k as u64 + 1);
        let car = &f.targets[0];
        assert!(car.measured.is_some(), "frame {k}: {f:?}");
        assert!(f.phases_ms.processing > 0.0, "frame {k}: {f:?}");
    }
    assert_eq!(frames[3].targets[0].status, 0, "tracking by the last frame");
    // The per-frame log: a header and one line per frame, with every phase time; `frame` is
    // the image's 0-based index, `seq` the estimate's frame_seq (from 1), `capture_s` the
    // recording's clock (index * 0.04 s).
    let log = std::fs::read_to_string(&csv).expect("log written");
    let lines: Vec<&str> = log.lines().collect();
    assert_eq!(lines.len(), 5, "{log}");
    assert!(lines[0].starts_with("frame,seq,capture_s,status,"), "{log}");
    assert!(lines[0].ends_with("acquire_ms,convert_ms,threshold_ms,contours_ms,filter_ms,send_ms"));
    for (k, l) in lines[1..].iter().enumerate() {
        let cols: Vec<&str> = l.split(',').collect();
        assert_eq!(cols[0], k.to_string(), "{log}");
        assert_eq!(cols[1], (k + 1).to_string(), "{log}");
        let t: f64 = cols[2].parse().expect("capture_s");
        assert!((t - 0.04 * k as f64).abs() < 1e-6, "{log}");
        assert!(k == 0 || cols[3] == "tracking", "{log}");
    }
}

/// A recorded video played with `--realtime` to a host name: the frames come at the file's
/// 20 frames/s, stamped on the real-time clock (what a live VCU's watchdog takes), the log's
/// `frame` is the video's frame index, and the annotated video has the file's rate.
#[test]
fn a_video_file_played_in_real_time_to_a_host_name() {
    use opencv::prelude::*;
    use opencv::videoio;
    let dir = temp_dir("realtime");
    let avi = dir.join("run.avi");
    let frames = rendered_frames(6);
    {
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').expect("fourcc");
        let size = opencv::core::Size::new(frames[0].cols(), frames[0].rows());
        let mut w =
            videoio::VideoWriter::new(avi.as_os_str(), fourcc, 20.0, size, true).expect("writer");
        for f in &frames {
            w.write(f).expect("write");
        }
        w.release().expect("release");
    }
    let cal = dir.join("cal.toml");
    synthetic_calibration(&cal);
    let text = with_source(
        "calibration = \"cal.toml\"",
        "kind = \"file\"\npath = \"run.avi\"",
    )
    .replace("\"../", &format!("\"{}/", repo_file("configs").display()));
    let cfg = dir.join("file.toml");
    std::fs::write(&cfg, text).expect("write");
    let me = UdpSocket::bind("127.0.0.1:0").expect("bind");
    me.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let port = me.local_addr().expect("addr").port();
    let (cfg_s, csv, video) = (
        cfg.display().to_string(),
        dir.join("log.csv"),
        dir.join("annotated.avi"),
    );
    let (csv_s, video_s) = (csv.display().to_string(), video.display().to_string());
    let to = format!("localhost:{port}");
    let started = realtime_now();
    let args = [
        "run",
        "--config",
        &cfg_s,
        "--realtime",
        "--send-to",
        &to,
        "--log",
        &csv_s,
        "--record-video",
        &video_s,
        "--json",
    ];
    let vpu = Service::start("vpu", &args);
    let mut estimates = Vec::new();
    let mut rx = Receiver::new(None, 4);
    let mut buf = vec![0u8; racecars_protocol::MAX_DATAGRAM_LEN];
    let until = Instant::now() + Duration::from_secs(60);
    while estimates.len() < 6 && Instant::now() < until {
        if let Ok(n) = me.recv(&mut buf)
            && let Some((_, Message::StateEstimate(e))) = rx.receive(&buf[..n])
        {
            estimates.push((e, realtime_now()));
        }
    }
    let (ok, stdout, err) = outcome(vpu, Duration::from_secs(60));
    assert!(ok, "{err}");
    assert!(
        err.contains(&format!("({to})")),
        "the name beside its address: {err}"
    );
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    assert_eq!(v["frames"].as_u64(), Some(6), "{stdout}");
    assert_eq!(estimates.len(), 6, "{err}");
    // Real-time stamps, 50 ms apart as in the file, none in the future when received and
    // none before the start.
    for (k, (e, got)) in estimates.iter().enumerate() {
        assert_eq!(e.frame_seq, k as u64 + 1);
        assert!(
            e.capture_time.0 >= started.0,
            "frame {k}: {:?}",
            e.capture_time
        );
        assert!(e.capture_time.0 <= got.0, "frame {k}");
    }
    let span = estimates[5]
        .0
        .capture_time
        .seconds_since(estimates[0].0.capture_time);
    assert!((span - 0.25).abs() < 1e-3, "5 intervals of 50 ms: {span} s");
    let log = std::fs::read_to_string(&csv).expect("log");
    let frames_col: Vec<&str> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().expect("frame"))
        .collect();
    assert_eq!(frames_col, ["0", "1", "2", "3", "4", "5"], "{log}");
    let (fps, n) = video_rate_and_frames(&video);
    assert!(
        (fps - 20.0).abs() < 1e-6 && n == 6.0,
        "{fps} frames/s, {n} frames"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// CLOCK_REALTIME now.
fn realtime_now() -> Timestamp {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("after 1970");
    Timestamp(d.as_nanos() as u64)
}

/// A host name that does not resolve is an error naming the flag (and the key, from a file);
/// `--realtime` on a live source is refused.
#[test]
fn unresolvable_send_to_and_misplaced_realtime_are_named() {
    let args = [
        "run",
        "--config",
        "configs/vpu/default.toml",
        "--send-to",
        "no-such-host.invalid:7702",
        "--frames",
        "1",
    ];
    let (ok, _, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(!ok);
    assert!(
        err.contains("--send-to = no-such-host.invalid:7702"),
        "{err}"
    );
    let dir = temp_dir("names");
    let cfg = dir.join("v.toml");
    let text = default_config_text().replace(
        "send_to = \"127.0.0.1:7702\"",
        "send_to = \"no-such-host.invalid:7702\"",
    );
    std::fs::write(&cfg, text).expect("write");
    let p = cfg.display().to_string();
    let (ok, _, err) = outcome(
        Service::start("vpu", &["run", "--config", &p, "--frames", "1"]),
        Duration::from_secs(60),
    );
    assert!(!ok);
    assert!(
        err.contains("net.send_to = no-such-host.invalid:7702"),
        "{err}"
    );
    let args = [
        "run",
        "--config",
        "configs/vpu/default.toml",
        "--realtime",
        "--listen",
        "127.0.0.1:0",
        "--frames",
        "1",
    ];
    let (ok, _, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(!ok);
    assert!(err.contains("--realtime"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_and_bench_report_their_keys() {
    let (ok, stdout, err) = outcome(
        Service::start("vpu", &["eval", "--laps", "1", "--json"]),
        Duration::from_secs(240),
    );
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    // The issue's accuracy goals on the synthetic camera (one lap here; `vpu eval --laps 10`
    // is the README's figure).
    assert!(
        v["position_rms_m"].as_f64().expect("position") <= 3e-3,
        "{stdout}"
    );
    assert!(
        v["heading_rms_deg"].as_f64().expect("heading") <= 1.5,
        "{stdout}"
    );
    assert_eq!(v["flips"].as_u64(), Some(0), "{stdout}");
    assert_eq!(v["lost_frames"].as_u64(), Some(0), "{stdout}");
    assert!(v["frame_ms"]["median"].as_f64().is_some() && v["frame_ms"]["p99"].as_f64().is_some());

    let (ok, stdout, err) = outcome(
        Service::start("vpu", &["bench", "--frames", "20", "--json"]),
        Duration::from_secs(240),
    );
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    let rows = v["rows"].as_array().expect("rows");
    let modes: Vec<&str> = rows.iter().filter_map(|r| r["mode"].as_str()).collect();
    assert_eq!(
        modes,
        [
            "full",
            "roi",
            "full",
            "roi",
            "tracker",
            "tracker-no-recheck"
        ],
        "{stdout}"
    );
    for r in rows {
        assert!(r["mode"].is_string() && r["targets"].is_u64(), "{r}");
        assert!(
            r["median_ms"].as_f64().is_some() && r["p99_ms"].as_f64().is_some(),
            "{r}"
        );
        // Every frame's targets were found: the timed work is the real one.
        assert_eq!(r["found_all"], r["frames"], "{r}");
    }
}

/// `--duration` ends the run even when no frame ever comes (no simulator sending Truth), and
/// the summary is printed.
#[test]
fn duration_ends_a_run_that_gets_no_frames() {
    let started = Instant::now();
    let args = [
        "run",
        "--config",
        "configs/vpu/default.toml",
        "--listen",
        "127.0.0.1:0",
        "--send-to",
        "127.0.0.1:9",
        "--duration",
        "1",
        "--json",
    ];
    let (ok, stdout, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    assert_eq!(v["frames"].as_u64(), Some(0), "{stdout}");
    // Start-up (the synthetic calibration) plus 1 s plus one 100 ms wait; 30 s is far above.
    assert!(started.elapsed() < Duration::from_secs(30));
}

/// Issue 13, keyed: the VPU's estimates go to a keyed receiver (this test, as a VCU) that
/// refuses its first datagram and challenges it; the VPU takes the challenge on its estimate
/// socket, and from then on every estimate carries the receiver's session and is accepted.
#[test]
fn a_keyed_vpu_takes_the_vcu_challenge_and_is_accepted() {
    let dir = temp_dir("keyed");
    let key_hex = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff";
    let key_file = dir.join("key.hex");
    std::fs::write(&key_file, key_hex).expect("key file");
    let base = default_config_text();
    let cfg = dir.join("vpu.toml");
    std::fs::write(
        &cfg,
        base.replace(
            "[net]\n",
            &format!("[net]\nkey_file = {:?}\n", key_file.display().to_string()),
        ),
    )
    .expect("config");
    let me = UdpSocket::bind("127.0.0.1:0").expect("bind");
    me.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let me_addr = me.local_addr().expect("addr").to_string();
    let cfg_s = cfg.display().to_string();
    let vpu = Service::start(
        "vpu",
        &[
            "run",
            "--config",
            &cfg_s,
            "--listen",
            "127.0.0.1:0",
            "--send-to",
            &me_addr,
            "--json",
        ],
    );
    let truth_addr = vpu.wait_for_stderr("vpu: truth on ", Duration::from_secs(60));
    let sim = truth_sim(&truth_addr, "1.5", &[]);
    let _ = sim.listening_addr();
    let key = racecars_protocol::Key::from_hex(key_hex).expect("key");
    let mut rx = Receiver::new(Some(key.clone()), 4);
    let mut challenger = Encoder::with_random_sender(Some(key));
    let mut buf = vec![0u8; racecars_protocol::MAX_DATAGRAM_LEN];
    let mut reply = vec![0u8; racecars_protocol::MAX_DATAGRAM_LEN];
    let start = Instant::now();
    let mut accepted = 0;
    while start.elapsed() < Duration::from_secs(3) {
        let Ok((n, from)) = me.recv_from(&mut buf) else {
            continue;
        };
        match rx.try_receive(&buf[..n]) {
            Ok((_, Message::StateEstimate(_), _)) => accepted += 1,
            Ok(_) => {}
            Err(rej) => {
                let t = start.elapsed().as_secs_f64();
                if let Some(len) = rx.answer(&rej, t, &mut challenger, &mut reply) {
                    me.send_to(&reply[..len], from).expect("challenge");
                }
            }
        }
    }
    drop(sim);
    let c = *rx.counters();
    assert!(accepted > 50, "only {accepted} estimates accepted: {c:?}");
    // One refused datagram (or two, if a frame went out before the challenge arrived).
    assert!(
        (1..=2).contains(&c.unchallenged),
        "refused before the session: {c:?}"
    );
    assert_eq!(c.decode_errors() + c.wrong_session, 0, "{c:?}");
    let _ = std::fs::remove_dir_all(&dir);
    drop(vpu);
}

/// Issue 15's honest health through the service: 25 frames at 20 frames/s (1.2 s) of a still
/// body of the car's colour and size just beyond the border (in the track mask's margin).
/// With the car's colour: never taken (every estimate Lost), and the log and the summary name
/// the reason within 1 s; with a colour that matches nothing, that reason. The summary's
/// table names both too.
#[test]
fn a_target_never_found_is_named_in_the_log_and_the_summary() {
    use racecars_protocol::{CarTruth, Pose};
    let dir = temp_dir("never_found");
    let frames = dir.join("frames");
    // The bottom straight's right border is at y = -0.19: the body's centre 2.5 cm beyond.
    let body = CarTruth {
        id: 0,
        pose: Pose {
            x: 1.0,
            y: -0.215,
            yaw: 0.0,
        },
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
        length: 0.06,
        width: 0.03,
    };
    render_frames(&frames, 25, 0.05, |_, _| vec![body]);
    let interval = |c: String| {
        c.replacen(
            "kind = \"dir\"\n",
            "kind = \"dir\"\nframe_interval_s = 0.05\n",
            1,
        )
    };
    for (name, edit, code, text) in [
        (
            "margin.toml",
            Box::new(interval) as Box<dyn Fn(String) -> String>,
            "only_beyond_border",
            "beyond the track's border",
        ),
        (
            "green.toml",
            Box::new(move |c: String| {
                interval(c)
                    .replacen("hsv_min = [98, 120, 30]", "hsv_min = [50, 120, 30]", 1)
                    .replacen("hsv_max = [118, 255, 255]", "hsv_max = [70, 255, 255]", 1)
            }),
            "no_colour",
            "no pixel of its colour in the track mask",
        ),
    ] {
        let path = dir_source_config(&dir, &frames, name, edit);
        let p = path.display().to_string();
        let json = ["run", "--config", &p, "--send-to", "127.0.0.1:9", "--json"];
        let (ok, stdout, err) = outcome(Service::start("vpu", &json), Duration::from_secs(60));
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
        assert_eq!(v["frames"].as_u64(), Some(25), "{stdout}");
        assert_eq!(v["car_found"].as_u64(), Some(0), "{name}: {stdout}");
        assert_eq!(v["lost"].as_u64(), Some(25), "{name}: {stdout}");
        let car = &v["targets"][0];
        assert_eq!(
            car["not_found_code"].as_str(),
            Some(code),
            "{name}: {stdout}"
        );
        assert!(
            car["not_found"].as_str().is_some_and(|t| t.contains(text)),
            "{name}: {stdout}"
        );
        // In the log by the frame 1 s after the first (frame 21 of 25, numbered from 1).
        let line = err
            .lines()
            .find(|l| l.contains("WARN") && l.contains("not found for"))
            .unwrap_or_else(|| panic!("{name}: no warning in the log: {err}"));
        assert!(
            line.contains("frame 21:") && line.contains(text),
            "{name}: {line}"
        );
        // The readable summary names it.
        let table = ["run", "--config", &p, "--send-to", "127.0.0.1:9"];
        let (ok, stdout, err) = outcome(Service::start("vpu", &table), Duration::from_secs(60));
        assert!(ok, "{err}");
        assert!(
            stdout.contains("NOT FOUND at the end:") && stdout.contains(text),
            "{name}: {stdout}"
        );
    }
}

/// `vpu teach` (issue 15) on 30 frames of the synthetic car driving, from a config whose
/// colour (green) and size (0.12 x 0.08 m) are wrong: the taught range holds the scene's car
/// colour (HSV 108, 230, 200) and not the asphalt, the taught size is the car's apparent
/// size (what the pipeline measures with the right colour, within 5 %), the
/// file keeps its comments and a backup, and `vpu run` on the taught file finds the car in
/// every frame where the untaught one found it in none.
#[test]
fn teach_measures_colour_and_size_into_the_config() {
    let dir = temp_dir("teach");
    let frames = dir.join("frames");
    render_frames(&frames, 30, 0.01, |k, track| {
        vec![racecars_vision::synthetic::car_on_centre_line(
            track,
            0.5 + 0.02 * k as f64,
            2.0,
            [0.06, 0.03],
        )]
    });
    let path = dir_source_config(&dir, &frames, "teach.toml", |c| {
        c.replacen("hsv_min = [98, 120, 30]", "hsv_min = [50, 120, 30]", 1)
            .replacen("hsv_max = [118, 255, 255]", "hsv_max = [70, 255, 255]", 1)
            .replacen("length_m = 0.06", "length_m = 0.12", 1)
            .replacen("width_m = 0.03", "width_m = 0.08", 1)
    });
    let p = path.display().to_string();
    let found = |p: &str| -> u64 {
        let args = ["run", "--config", p, "--send-to", "127.0.0.1:9", "--json"];
        let (ok, stdout, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
        v["car_found"].as_u64().expect("car_found")
    };
    assert_eq!(found(&p), 0, "the untaught config finds nothing");
    let args = ["teach", "--config", &p, "--frames", "30", "--json"];
    let (ok, stdout, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&stdout).expect("json");
    let after = &v["after"];
    let lo: Vec<u64> = serde_json::from_value(after["hsv_min"].clone()).expect("hsv_min");
    let hi: Vec<u64> = serde_json::from_value(after["hsv_max"].clone()).expect("hsv_max");
    assert!(
        lo[0] <= 108 && 108 <= hi[0] && hi[0] - lo[0] <= 30,
        "{stdout}"
    );
    // The asphalt and the table are grey (saturation well under 60): outside the range.
    assert!(lo[1] >= 60 && lo[1] <= 230, "{stdout}");
    let (l, w) = (
        after["length_m"].as_f64().expect("length"),
        after["width_m"].as_f64().expect("width"),
    );
    // The apparent size: what the pipeline measures of this car with the right colour (the
    // shipped config), recorded frame by frame; blur and the closing make it larger than the
    // 0.06 x 0.03 m body box.
    let good = dir_source_config(&dir, &frames, "good.toml", |c| c);
    let mcap = dir.join("good.mcap");
    let (g, m) = (good.display().to_string(), mcap.display().to_string());
    let args = [
        "run",
        "--config",
        &g,
        "--send-to",
        "127.0.0.1:9",
        "--record",
        &m,
    ];
    let (ok, _, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
    let rec = racecars_telemetry::Recording::read(&mcap).expect("recording");
    let sizes: Vec<[f64; 2]> = rec
        .parse::<racecars_telemetry::VpuFrame>(racecars_telemetry::TOPIC_VPU_FRAME)
        .expect("frames")
        .iter()
        .filter_map(|f| f.targets[0].size_m)
        .collect();
    assert!(sizes.len() >= 25, "{} sizes", sizes.len());
    let mid = |k: usize| {
        let mut v: Vec<f64> = sizes.iter().map(|s| s[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (ml, mw) = (mid(0), mid(1));
    // Within 5 % (the same measurement on the same frames, rounded to a millimetre; the
    // recording's is the filter's input at full resolution).
    assert!(
        (l - ml).abs() <= 0.05 * ml && (w - mw).abs() <= 0.05 * mw,
        "taught {l} x {w}, measured {ml:.4} x {mw:.4}: {stdout}"
    );
    // The tolerance takes the half-resolution scan's larger blob too.
    let tol = after["size_tolerance"].as_f64().expect("tolerance");
    let scan = &v["scan_size_m"];
    for (k, x) in [(0, l), (1, w)] {
        let s = scan[k].as_f64().expect("scan size");
        assert!(
            (s - x).abs() / x < tol,
            "scan {s} vs {x}, tolerance {tol}: {stdout}"
        );
    }
    assert!(
        v["frames_with_target"].as_u64().expect("frames") >= 25,
        "{stdout}"
    );
    let text = std::fs::read_to_string(&path).expect("taught file");
    assert!(
        text.contains("# The controlled car"),
        "comments kept:\n{text}"
    );
    assert!(dir.join("teach.toml.bak").exists());
    assert_eq!(
        found(&p),
        30,
        "the taught config finds the car in every frame"
    );
    // The readable table, and --dry-run writes nothing.
    let before = std::fs::read_to_string(&path).expect("file");
    let args = ["teach", "--config", &p, "--frames", "30", "--dry-run"];
    let (ok, stdout, err) = outcome(Service::start("vpu", &args), Duration::from_secs(60));
    assert!(ok, "{err}");
    assert!(
        stdout.contains("hsv_min") && stdout.contains("--dry-run"),
        "{stdout}"
    );
    assert_eq!(std::fs::read_to_string(&path).expect("file"), before);
}
