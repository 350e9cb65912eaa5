//! Prints the figures of track files: length, radius, widths, smoothing,
//! arc-length accuracy, warnings. `cargo run -p racecars-track --example
//! track_figures -- FILE...`
use racecars_track::{SmoothingMode, Track, TrackOptions, read_track_data};

fn main() {
    for path in std::env::args().skip(1) {
        let data = match read_track_data(&path) {
            Ok(d) => d,
            Err(e) => {
                println!("{e}");
                continue;
            }
        };
        let polyline: f64 = (0..data.len())
            .map(|i| (data.points[(i + 1) % data.len()] - data.points[i]).norm())
            .sum();
        for (label, smoothing) in [("auto", SmoothingMode::Auto), ("off", SmoothingMode::Off)] {
            let options = TrackOptions {
                smoothing,
                ..TrackOptions::default()
            };
            match Track::build(data.clone(), &options) {
                Ok(loaded) => {
                    let t = &loaded.track;
                    let s = t.summary();
                    let m = t.smoothing();
                    let a = t.arc_length_accuracy();
                    println!(
                        "{path} [{label}]: points {} length {:.4} m (polyline {:.4}, {:+.4} %) \
                         {} min radius {:.4} m at s {:.3} width {:.4}..{:.4} worst |k|w {:.4}",
                        s.points,
                        s.length,
                        polyline,
                        100.0 * (s.length - polyline) / polyline,
                        s.direction.short(),
                        s.min_radius,
                        s.s_min_radius,
                        s.width_min,
                        s.width_max,
                        s.worst_fold_ratio
                    );
                    println!(
                        "    smoothing l {:.5} m on {} points in {} rounds, moved max {:.3} mm mean {:.4} mm, ratio interp {:.4} -> {:.4}; \
                         arc-length max error {:.2e} m, speed dev {:.2e}, {} iterations",
                        m.smoothing_length,
                        m.smoothed_points,
                        m.rounds,
                        m.max_displacement * 1e3,
                        m.mean_displacement * 1e3,
                        m.ratio_interpolating,
                        m.ratio_final,
                        a.max_error,
                        a.max_speed_deviation,
                        a.iterations
                    );
                    for w in &loaded.warnings {
                        println!("    warning: {w}");
                    }
                }
                Err(e) => println!("{path} [{label}]: error: {e}"),
            }
        }
    }
}
