//! Issue 12's telemetry end to end, through the binaries: `--record`, `vcu replay` (bit for
//! bit, and a tampered file caught at its step and field), `vcu export --csv`, `vcu report`,
//! a killed service's file, and `vcu experiment` on a subset of its cases.

use racecars_integration::{Service, write_vcu_config};
use racecars_telemetry::{McapSink, Recording, TOPIC_STEP, VcuStep};
use std::path::Path;
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> std::path::PathBuf {
    racecars_integration::temp_dir("telemetry", name)
}

fn run_ok(args: &[&str], timeout: Duration) -> String {
    let (status, stdout, err) = Service::start("vcu", args).outcome(timeout);
    assert!(
        status.success(),
        "vcu {args:?} failed: {status}\n{}",
        err.join("\n")
    );
    stdout
}

fn json(out: &str) -> serde_json::Value {
    serde_json::from_str(out).unwrap_or_else(|e| panic!("JSON: {e}: {out}"))
}

fn steps(path: &Path) -> Vec<VcuStep> {
    Recording::read(path)
        .expect("recording")
        .parse(TOPIC_STEP)
        .expect("steps")
}

#[test]
fn a_simulated_run_is_recorded_replayed_exported_and_plotted() {
    let dir = temp_dir("sim");
    let rec = dir.join("run.mcap");
    let r = rec.display().to_string();
    // One lap with the parked and moving obstacles of Figure 5.2: avoidance, its grid and the
    // horizon plan are in the recording too.
    let report = json(&run_ok(
        &[
            "simulate",
            "--laps",
            "1",
            "--preset",
            "constant_mid",
            "--obstacles",
            "configs/obstacles/figure_5_2.toml",
            "--record",
            &r,
            "--json",
        ],
        Duration::from_secs(120),
    ));
    let n = report["steps"].as_u64().expect("steps") as usize;
    let st = steps(&rec);
    assert_eq!(st.len(), n, "one /vcu/step per control step");
    assert!(st.iter().any(|s| s.avoid_active), "the avoidance acted");
    assert!(
        st.iter()
            .all(|s| s.reference.len() == 41 && s.predicted.len() == 41)
    );
    // Replay: every command bit for bit.
    let rp = json(&run_ok(&["replay", &r, "--json"], Duration::from_secs(120)));
    assert_eq!(rp["steps"].as_u64(), Some(n as u64), "{rp}");
    assert_eq!(rp["identical"].as_u64(), Some(n as u64), "{rp}");
    assert!(rp["first_difference"].is_null(), "{rp}");
    // CSV: a row per step, the named columns.
    let csv = dir.join("csv");
    let c = csv.display().to_string();
    run_ok(&["export", &r, "--csv", &c], Duration::from_secs(60));
    let text = std::fs::read_to_string(csv.join("vcu_step.csv")).expect("vcu_step.csv");
    let header = text.lines().next().expect("header");
    for col in [
        "log_time_s",
        "t_s",
        "command.steering",
        "command.duty_cycle",
        "phases_ms.step",
        "e_rr_m",
        "reference.40.3",
    ] {
        assert!(
            header.split(',').any(|h| h == col),
            "no column {col} in {header}"
        );
    }
    assert_eq!(text.lines().count(), n + 1);
    assert!(csv.join("vcu_avoid.csv").exists());
    layout_names_what_the_recording_has(&rec);
    // Plots: PNG and SVG of each figure.
    let plots = dir.join("plots");
    let p = plots.display().to_string();
    run_ok(&["report", &r, "--out", &p], Duration::from_secs(60));
    for name in [
        "path",
        "speed",
        "steering",
        "duty_cycle",
        "phases",
        "solver_time",
        "lateral_acceleration",
        "avoid_first",
        "avoid_busiest",
    ] {
        let png = std::fs::metadata(plots.join(format!("{name}.png"))).map(|m| m.len());
        assert!(
            png.as_ref().is_ok_and(|&l| l > 10_000),
            "{name}.png: {png:?}"
        );
        let svg = std::fs::read_to_string(plots.join(format!("{name}.svg"))).unwrap_or_default();
        let labelled = ["t [s]", "x [m]", "time [ms]"]
            .iter()
            .any(|l| svg.contains(l));
        assert!(
            svg.contains("<svg") && labelled,
            "{name}.svg: no SVG with axis labels"
        );
    }
}

/// Every topic and message path the shipped Foxglove layout shows exists in a recording, in
/// Foxglove's path syntax (`/topic.field.sub[index]`).
fn layout_names_what_the_recording_has(rec: &Path) {
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(racecars_integration::repo_file(
            "configs/foxglove/racecars.json",
        ))
        .expect("layout"),
    )
    .expect("layout JSON");
    let r = Recording::read(rec).expect("recording");
    let topics: Vec<&str> = r.channels.iter().map(|c| c.topic.as_str()).collect();
    let first = |topic: &str| -> serde_json::Value {
        serde_json::from_slice(&r.topic(topic).next().expect("a message").data).expect("json")
    };
    let mut checked = 0;
    for (id, panel) in layout["configById"].as_object().expect("panels") {
        if let Some(ts) = panel["topics"].as_object() {
            for t in ts.keys() {
                assert!(
                    topics.contains(&t.as_str()),
                    "{id}: topic {t} not recorded ({topics:?})"
                );
                checked += 1;
            }
        }
        for p in panel["paths"].as_array().into_iter().flatten() {
            let path = p["value"].as_str().expect("path");
            let (topic, fields) = path.split_once('.').expect("topic.field");
            assert!(topics.contains(&topic), "{id}: {path}: topic not recorded");
            let mut v = first(topic);
            for part in fields.split('.') {
                let (name, index) = match part.split_once('[') {
                    Some((n, i)) => (
                        n,
                        Some(i.trim_end_matches(']').parse::<usize>().expect("index")),
                    ),
                    None => (part, None),
                };
                v = v
                    .get(name)
                    .unwrap_or_else(|| panic!("{id}: {path}: no field {name}"))
                    .clone();
                if let Some(i) = index {
                    v = v
                        .get(i)
                        .unwrap_or_else(|| panic!("{id}: {path}: no index {i}"))
                        .clone();
                }
            }
            assert!(v.is_number(), "{id}: {path} is not a number: {v}");
            checked += 1;
        }
    }
    assert!(checked >= 10, "the layout shows {checked} things");
}

/// A copy of `from` with step `at`'s recorded steering moved by one ulp.
fn tamper(from: &Path, to: &Path, at: u64) {
    let rec = Recording::read(from).expect("recording");
    let mut sink = McapSink::create(to).expect("create");
    for (name, data) in &rec.attachments {
        sink.attach(name, "application/octet-stream", data)
            .expect("attach");
    }
    for (name, m) in &rec.metadata {
        sink.metadata(name, m.clone()).expect("metadata");
    }
    let schema = racecars_telemetry::foxglove::record_schema("racecars.VcuStep", "");
    let ch = sink
        .channel(TOPIC_STEP, "racecars.VcuStep", &schema)
        .expect("channel");
    let mut buf = Vec::new();
    for m in rec.topic(TOPIC_STEP) {
        let mut s: VcuStep = serde_json::from_slice(&m.data).expect("step");
        if s.step == at {
            s.command.steering = f64::from_bits(s.command.steering.to_bits() + 1);
        }
        sink.write_json(ch, m.log_time, &s, &mut buf)
            .expect("write");
    }
    sink.finish().expect("finish");
}

#[test]
fn replay_names_the_first_step_and_field_that_differ() {
    let dir = temp_dir("tamper");
    let rec = dir.join("run.mcap");
    let r = rec.display().to_string();
    run_ok(
        &[
            "simulate",
            "--laps",
            "1",
            "--max-time",
            "3",
            "--preset",
            "constant_low",
            "--record",
            &r,
        ],
        Duration::from_secs(120),
    );
    let bad = dir.join("tampered.mcap");
    tamper(&rec, &bad, 150);
    let b = bad.display().to_string();
    let (status, stdout, err) =
        Service::start("vcu", &["replay", &b, "--json"]).outcome(Duration::from_secs(120));
    assert!(
        !status.success(),
        "a changed command must fail the replay: {stdout}"
    );
    let v = json(&stdout);
    assert_eq!(v["identical"].as_u64(), Some(150), "{v}");
    assert_eq!(v["first_difference"]["step"].as_u64(), Some(150), "{v}");
    assert_eq!(v["first_difference"]["field"], "command.steering", "{v}");
    assert!(err.join("\n").contains("step 150"), "{err:?}");
}

/// `vcu run` with the fake VPU, recording; returns the service and the simulator.
fn recorded_service(dir: &Path, extra: &str, rec: &Path) -> (Service, Service) {
    let cfg = write_vcu_config(
        dir,
        extra,
        "127.0.0.1:0",
        "\n[link.sim]\nreply_to_sender = true\n",
    );
    let r = rec.display().to_string();
    let vcu = Service::start("vcu", &["run", "--config", &cfg, "--json", "--record", &r]);
    let addr = vcu.listening_addr().to_string();
    let sim = racecars_integration::start_fake_vpu(&addr, &["--duration", "120"]);
    let _ = sim.listening_addr();
    (vcu, sim)
}

#[test]
fn a_service_run_is_recorded_and_replays_bit_identical() {
    let dir = temp_dir("service");
    let rec = dir.join("run.mcap");
    let (vcu, sim) = recorded_service(&dir, "laps = 1", &rec);
    let report = json(&vcu.finish(Duration::from_secs(90)));
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    assert_eq!(report["completed_laps"], 1, "{report}");
    let recording = &report["recording"];
    assert_eq!(recording["dropped"].as_u64(), Some(0), "{report}");
    let st = steps(&rec);
    assert_eq!(recording["records"].as_u64(), Some(st.len() as u64));
    // Every step of the service is there: driving ones and the stop steps before the first
    // estimate.
    let driving = st.iter().filter(|s| s.driving).count() as u64;
    assert_eq!(
        driving,
        report["steps"].as_u64().expect("steps"),
        "{report}"
    );
    assert!(
        st.iter()
            .filter(|s| s.driving)
            .all(|s| s.latency_s.is_some())
    );
    for (k, s) in st.iter().enumerate() {
        assert_eq!(s.step, k as u64, "steps numbered without a gap");
    }
    let r = rec.display().to_string();
    let rp = json(&run_ok(&["replay", &r, "--json"], Duration::from_secs(120)));
    assert_eq!(rp["identical"].as_u64(), Some(st.len() as u64), "{rp}");
    assert_eq!(rp["command"], "run", "{rp}");
}

#[test]
fn a_killed_service_leaves_a_file_readable_up_to_its_last_chunk() {
    let dir = temp_dir("killed");
    let rec = dir.join("run.mcap");
    let (mut vcu, sim) = recorded_service(&dir, "", &rec);
    // Drive for a while, then SIGKILL: no summary, no footer.
    let started = Instant::now();
    vcu.wait_for_stderr("estimates fresh: driving", Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(4));
    vcu.kill();
    let killed_after = started.elapsed().as_secs_f64();
    sim.terminate();
    let _ = sim.finish(Duration::from_secs(10));
    let r = Recording::read(&rec).expect("a killed run's file still reads");
    assert!(r.truncated.is_some(), "the cut is reported");
    let st: Vec<VcuStep> = r.parse(TOPIC_STEP).expect("steps");
    // Chunks are flushed every 0.5 s: at least 4 s - 0.5 s of driving at 100 Hz survive.
    let driving = st.iter().filter(|s| s.driving).count();
    assert!(
        driving >= 350,
        "{driving} driving steps of {killed_after:.1} s survived"
    );
    for (k, s) in st.iter().enumerate() {
        assert_eq!(s.step, k as u64);
    }
    // What survived replays bit for bit and exports.
    let p = rec.display().to_string();
    let rp = json(&run_ok(&["replay", &p, "--json"], Duration::from_secs(120)));
    assert_eq!(rp["identical"].as_u64(), Some(st.len() as u64), "{rp}");
    assert!(rp["truncated"].is_string(), "{rp}");
    let csv = dir.join("csv").display().to_string();
    run_ok(&["export", &p, "--csv", &csv], Duration::from_secs(60));
}

#[test]
fn the_experiment_shows_the_thesis_horizon_finding_beside_its_figures() {
    let out = run_ok(
        &[
            "experiment",
            "--cases",
            "constant_short,constant_mid",
            "--json",
        ],
        Duration::from_secs(600),
    );
    let v = json(&out);
    let cases = v["cases"].as_array().expect("cases");
    // Two cases, three rows each (ideal, from the VPU's noise, sim-to-real).
    assert_eq!(cases.len(), 6, "{v}");
    for c in cases {
        for k in [
            "name",
            "n",
            "lap_time_s",
            "err_mean_m",
            "path_dev_mean_m",
            "path_dev_max_m",
            "plan_lap_time_s",
            "max_ay_mps2",
            "off_track_steps",
            "thesis_err_m",
            "thesis_lap_time_s",
        ] {
            assert!(c.get(k).is_some(), "no {k} in {c}");
        }
        assert!(c["thesis_lap_time_s"].as_f64().is_some(), "{c}");
        assert_eq!(c["off_track_steps"], 0, "{c}");
        // A lap of the 7.9 m thesis track at 1.0 m/s on its racing line: 7-8 s.
        let lap = c["lap_time_s"].as_f64().expect("lap");
        assert!((6.5..8.5).contains(&lap), "{c}");
    }
    let f = v["findings"].as_array().expect("findings");
    let horizon = f
        .iter()
        .find(|f| f["claim"].as_str().unwrap_or("").starts_with("N = 40"))
        .expect("the N finding");
    assert_eq!(horizon["holds"], true, "{horizon}");
}

#[test]
fn an_estop_from_the_web_view_is_recorded_and_the_run_still_replays_bit_identical() {
    let dir = temp_dir("estop");
    let rec = dir.join("run.mcap");
    let r = rec.display().to_string();
    let vcu = Service::start(
        "vcu",
        &[
            "simulate",
            "--preset",
            "race",
            "--laps",
            "2",
            "--web",
            "127.0.0.1:0",
            "--record",
            &r,
            "--json",
        ],
    );
    let (addr, token) = racecars_integration::browser::web_of(&vcu);
    let http = racecars_integration::http::request;
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(
        http(&addr, "POST", "/estop", Some(r#"{"token":"no"}"#))
            .unwrap()
            .0,
        403
    );
    let body = format!(r#"{{"token":"{token}"}}"#);
    assert_eq!(http(&addr, "POST", "/estop", Some(&body)).unwrap().0, 200);
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(http(&addr, "POST", "/release", Some(&body)).unwrap().0, 200);
    let report = json(&vcu.finish(Duration::from_secs(120)));
    assert_eq!(report["completed_laps"], 2, "{report}");
    let st = steps(&rec);
    let stopped: Vec<&VcuStep> = st.iter().filter(|s| !s.driving).collect();
    // About 0.5 s latched at 100 Hz, every one D = 0 with the steering held.
    assert!(
        (30..=70).contains(&stopped.len()),
        "{} stop steps",
        stopped.len()
    );
    assert!(stopped.iter().all(|s| s.command.duty_cycle == 0.0));
    let p = rec.display().to_string();
    let rp = json(&run_ok(&["replay", &p, "--json"], Duration::from_secs(120)));
    assert_eq!(rp["identical"].as_u64(), Some(st.len() as u64), "{rp}");
}
