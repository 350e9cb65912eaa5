//! The rig shared by the pipeline's tests: the default track, the synthetic camera
//! calibrated from its marker image, a tracker of the scene's car colour.
#![allow(dead_code)]

use racecars_protocol::{CarList, Timestamp, Truth};
use racecars_track::Track;
use racecars_vision::detect::{PipelineConfig, Role, TargetConfig};
use racecars_vision::kalman::KalmanConfig;
use racecars_vision::markers::calibrate_synthetic;
use racecars_vision::synthetic::{SceneConfig, SyntheticCamera, car_on_centre_line};
use racecars_vision::tracker::Tracker;

pub const LENGTH: f64 = 0.10;
pub const WIDTH: f64 = 0.05;

pub fn track() -> Track {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/tracks/default.csv"
    );
    let text = std::fs::read_to_string(path).expect("default track");
    Track::from_tum_csv(&text, "default.csv")
        .expect("valid track")
        .track
}

pub fn car_target(roof: f64) -> TargetConfig {
    TargetConfig {
        name: "car".into(),
        role: Role::Car,
        id: 0,
        // The scene's default car colour BGR (200, 90, 20) is H 108, S 230 in OpenCV's scale.
        hsv_min: [98, 120, 30],
        hsv_max: [118, 255, 255],
        length_m: LENGTH,
        width_m: WIDTH,
        size_tolerance: 0.4,
        roof_height_m: roof,
    }
}

pub struct Rig {
    pub track: Track,
    pub camera: SyntheticCamera,
    pub tracker: Tracker,
}

pub fn rig(scene: SceneConfig) -> Rig {
    let track = track();
    let camera = SyntheticCamera::new(&scene, &track).expect("scene");
    let cal = calibrate_synthetic(&camera, &track, 3.0).expect("calibration");
    let (w, h) = (camera.camera().width(), camera.camera().height());
    let tracker = Tracker::new(
        PipelineConfig::default(),
        KalmanConfig::default(),
        vec![car_target(scene.roof_height_m)],
        cal.calibration,
        track.clone(),
        w,
        h,
    )
    .expect("tracker");
    Rig {
        track,
        camera,
        tracker,
    }
}

/// The car on the centre line at `v` m/s, `t` s after passing s = 0.
pub fn truth_at(track: &Track, t: f64, v: f64) -> Truth {
    let mut cars = CarList::new();
    cars.push(car_on_centre_line(track, v * t, v, [LENGTH, WIDTH]))
        .expect("room for one car");
    Truth {
        sim_time: Timestamp::from_secs_f64(t),
        cars,
    }
}
