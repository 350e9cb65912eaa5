//! Helpers of the simulator's tests: the default track and a bare command.

use racecars_protocol::{Command, Timestamp};

/// The default track (configs/tracks/default.csv).
pub fn track() -> racecars_track::Track {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/tracks/default.csv"
    );
    racecars_track::from_file(path)
        .expect("default track")
        .track
}

/// A command with this steering and duty cycle.
pub fn cmd(steering: f64, duty_cycle: f64) -> Command {
    Command {
        seq: 0,
        steering,
        duty_cycle,
        estimate_seq: 0,
        issue_time: Timestamp(0),
    }
}
