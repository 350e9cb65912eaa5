//! Debug aid: one full-frame scan of an image, its tallies and candidates.
//! `cargo run --release -p racecars-vision --example scan -- IMAGE CALIBRATION TRACK H0 H1 S0 V0 LEN WID [ROOF]`
use opencv::prelude::*;
use racecars_vision::calibration::Calibration;
use racecars_vision::detect::{DetectPhases, Pipeline, PipelineConfig, Role, Search, TargetConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let img = opencv::imgcodecs::imread(&a[1], opencv::imgcodecs::IMREAD_COLOR)?;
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
        size_tolerance: std::env::var("TOL").map_or(0.45, |v| v.parse().unwrap()),
        roof_height_m: a.get(10).map_or(0.03, |s| s.parse().unwrap()),
    };
    let cfg = PipelineConfig {
        use_track_mask: std::env::var("NOMASK").is_err(),
        full_frame_scale: std::env::var("SCALE").map_or(0.5, |v| v.parse().unwrap()),
        ..PipelineConfig::default()
    };
    let mut p = Pipeline::new(
        cfg,
        vec![t],
        cal,
        &track,
        img.cols() as u32,
        img.rows() as u32,
    )?;
    let mut ph = DetectPhases::default();
    let r = p.detect(&img, &[Search::Everywhere], &mut ph)?[0];
    println!("scan {:?}", p.scan(0));
    for c in p.candidates(0) {
        println!(
            "cand at {:?} size {:?} q {:?}",
            c.track, c.size_m, c.quality
        );
    }
    println!("result {:?}", r.map(|d| (d.track, d.size_m, d.quality)));
    Ok(())
}
