//! A recording written through the recorder reads back bit for bit; a file cut short (a killed
//! writer) reads up to its last chunk; the control thread's side allocates nothing.

use racecars_telemetry::vcu::{TrackScene, VcuRecord, start_vcu};
use racecars_telemetry::{Recording, RunSpec, TOPIC_SCENE, TOPIC_STEP, TOPIC_TRACK, VcuStep};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("racecars-telemetry-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn scene() -> TrackScene {
    let circle = |r: f64| -> Vec<[f64; 2]> {
        (0..100)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 100.0;
                [r * a.cos(), r * a.sin()]
            })
            .collect()
    };
    TrackScene {
        left: circle(0.8),
        right: circle(1.2),
        centre: circle(1.0),
        plan: circle(0.95),
    }
}

/// Awkward floats on purpose: shortest-round-trip printing must give them back exactly.
fn fill(r: &mut VcuRecord, k: u64) {
    let t = k as f64 * 0.01;
    let s = &mut r.step;
    s.step = k;
    s.t_s = t;
    s.driving = k % 7 != 3;
    s.state = [
        t.sin(),
        t.cos() / 3.0,
        0.1 + t,
        1.0 / 7.0,
        -1e-7,
        2.5e-300,
        0.3,
        -0.7,
    ];
    s.measured = s.state;
    s.latency_s = Some(0.0123456789);
    s.command.seq = k + 1;
    s.command.steering = (t * 1.7).sin() * 0.35;
    s.command.duty_cycle = 0.1 + t / 3.0;
    s.phases_ms.step = 0.2 + (k % 5) as f64 / 9.0;
    s.reference.clear();
    s.predicted.clear();
    for i in 0..41 {
        let u = t + i as f64 * 0.01;
        s.reference.push([u.cos(), u.sin(), u, 1.0]);
        s.predicted.push([u.cos() * 0.99, u.sin() * 1.01, u, 1.1]);
    }
    r.has_grid = false;
}

fn spec() -> RunSpec {
    RunSpec {
        command: "simulate".into(),
        model: "slip".into(),
        preset: "test".into(),
        ..RunSpec::default()
    }
}

fn record(path: &std::path::Path, steps: u64) -> racecars_telemetry::RecordSummary {
    let mut rec = start_vcu(path, &spec(), scene(), [0.1, 0.05], 0, || {
        VcuRecord::with_capacity(41, 4, 0, 0)
    })
    .unwrap();
    for k in 0..steps {
        // Wait for a free buffer: this test checks the file, not the drop counter.
        let mut slot = loop {
            if let Some(s) = rec.slot() {
                break s;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        fill(&mut slot, k);
        rec.commit(slot);
    }
    rec.finish().unwrap()
}

#[test]
fn a_recording_reads_back_bit_for_bit() {
    let path = tmp("roundtrip.mcap");
    let summary = record(&path, 500);
    assert_eq!(summary.records, 500);
    let rec = Recording::read(&path).unwrap();
    assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
    let steps: Vec<VcuStep> = rec.parse(TOPIC_STEP).unwrap();
    assert_eq!(steps.len(), 500);
    let mut want = VcuRecord::with_capacity(41, 4, 0, 0);
    for (k, got) in steps.iter().enumerate() {
        fill(&mut want, k as u64);
        // The drawn lines are written to 1e-6, every other field exactly.
        let micro = racecars_telemetry::records::micro;
        for p in want
            .step
            .reference
            .iter_mut()
            .chain(want.step.predicted.iter_mut())
        {
            *p = p.map(micro);
        }
        assert_eq!(got, &want.step, "step {k}");
        assert_eq!(
            got.command.steering.to_bits(),
            want.step.command.steering.to_bits()
        );
    }
    assert_eq!(rec.topic(TOPIC_SCENE).count(), 500);
    // /track at start and every 5 s of log time: steps span 5 s.
    assert_eq!(rec.topic(TOPIC_TRACK).count(), 1);
    let scene: serde_json::Value =
        serde_json::from_slice(&rec.topic(TOPIC_SCENE).next().unwrap().data).unwrap();
    assert_eq!(scene["entities"][0]["id"], "car");
    assert_eq!(scene["entities"][0]["frame_id"], "track");
    let schemas: Vec<&str> = rec.channels.iter().map(|c| c.schema.as_str()).collect();
    assert!(schemas.contains(&"foxglove.SceneUpdate"), "{schemas:?}");
    let meta = rec.metadata(racecars_telemetry::RUN_METADATA).unwrap();
    let back: RunSpec = serde_json::from_str(&meta["json"]).unwrap();
    assert_eq!(back, spec());
}

#[test]
fn a_file_cut_short_reads_up_to_its_last_complete_chunk() {
    let path = tmp("cut.mcap");
    record(&path, 3000);
    let bytes = std::fs::read(&path).unwrap();
    let full = Recording::from_bytes(&bytes).unwrap();
    let n = full.topic(TOPIC_STEP).count();
    assert_eq!(n, 3000);
    // Cut at several places in the data: every cut reads without error, flags the cut, and
    // its steps are a prefix of the full file's.
    let mut seen_partial = false;
    for frac in [0.3, 0.55, 0.8, 0.97] {
        let cut = &bytes[..(bytes.len() as f64 * frac) as usize];
        let r = Recording::from_bytes(cut).unwrap();
        assert!(r.truncated.is_some(), "a cut at {frac} must say so");
        let steps: Vec<VcuStep> = r.parse(TOPIC_STEP).unwrap();
        for (k, s) in steps.iter().enumerate() {
            assert_eq!(s.step, k as u64);
        }
        seen_partial |= !steps.is_empty() && steps.len() < n;
    }
    assert!(
        seen_partial,
        "the chunks are small enough that a cut keeps some steps"
    );
}

#[test]
fn the_control_side_allocates_nothing_and_counts_what_it_drops() {
    let path = tmp("alloc.mcap");
    let mut rec = start_vcu(&path, &spec(), scene(), [0.1, 0.05], 0, || {
        VcuRecord::with_capacity(41, 4, 0, 0)
    })
    .unwrap();
    let mut taken = 0u64;
    let (allocs, ()) = racecars_testkit::allocations(|| {
        for k in 0..2000 {
            if let Some(mut slot) = rec.slot() {
                fill(&mut slot, k);
                rec.commit(slot);
                taken += 1;
            }
        }
    });
    assert_eq!(allocs, 0, "slot/fill/commit allocated");
    assert_eq!(rec.records() + rec.dropped(), 2000);
    assert_eq!(rec.records(), taken);
    let s = rec.finish().unwrap();
    let r = Recording::read(&path).unwrap();
    assert_eq!(
        r.topic(TOPIC_STEP).count() as u64,
        s.records,
        "every record handed over is in the file"
    );
}
