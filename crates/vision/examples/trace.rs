//! Debug aid: the tracker over a directory of frames (10 ms apart), one line per frame.
//! `cargo run --release -p racecars-vision --example trace -- DIR CALIBRATION TRACK H0 H1 S0 V0 LEN WID TOL [N]`
use opencv::prelude::*;
use racecars_vision::calibration::Calibration;
use racecars_vision::detect::{PipelineConfig, Role, TargetConfig};
use racecars_vision::tracker::{Tracker, TrackerPhases};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let cal = Calibration::from_file(std::path::Path::new(&a[2]))?;
    let track = racecars_track::from_file(std::path::Path::new(&a[3]))?.track;
    let n = |k: usize| a[k].parse::<f64>().unwrap();
    let t = TargetConfig {
        name: "car".into(),
        role: Role::Car,
        id: 0,
        hsv_min: [n(4) as u8, n(6) as u8, n(7) as u8],
        hsv_max: [n(5) as u8, 255, 255],
        length_m: n(8),
        width_m: n(9),
        size_tolerance: n(10),
        roof_height_m: 0.03,
    };
    let mut files: Vec<_> = std::fs::read_dir(&a[1])?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let limit = a.get(11).map_or(files.len(), |s| s.parse().unwrap());
    let mut tr: Option<Tracker> = None;
    let mut ph = TrackerPhases::default();
    for (k, f) in files.iter().take(limit).enumerate() {
        let img =
            opencv::imgcodecs::imread(&*f.display().to_string(), opencv::imgcodecs::IMREAD_COLOR)?;
        let tr = tr.get_or_insert_with(|| {
            Tracker::new(
                PipelineConfig::default(),
                Default::default(),
                vec![t.clone()],
                cal.clone(),
                track.clone(),
                img.cols() as u32,
                img.rows() as u32,
            )
            .unwrap()
        });
        let r = tr.process(&img, k as f64 * 0.01, &mut ph)?[0];
        let h = tr.health(0);
        println!(
            "{k} {:?} est ({:.3},{:.3}) det {:?} pend {:?} search {:?} conf {:.2} rivals {} sw {} nf {:?}",
            r.estimate.status,
            r.estimate.x,
            r.estimate.y,
            r.detection.map(|d| (d.track, d.size_m)),
            r.pending.map(|d| d.track),
            r.search,
            h.confidence,
            h.rivals,
            h.switches,
            h.not_found.map(|n| n.code())
        );
    }
    Ok(())
}
