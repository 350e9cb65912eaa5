//! What the commands print, written once: JSON for machines (`--json`: JSON alone on
//! stdout), the lap table for people, the log set-up.

use anyhow::Result;
use std::io::Write;

/// Log lines (tracing) on stderr, at `RUST_LOG` or `info`; a second call does nothing.
pub fn init_tracing() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .try_init();
}

/// `value` as pretty JSON and a newline: what `--json` prints.
pub fn print_json(out: &mut dyn Write, value: &impl serde::Serialize) -> Result<()> {
    serde_json::to_writer_pretty(&mut *out, value)?;
    writeln!(out)?;
    Ok(())
}

/// The lap table of `vcu simulate` and `vcu run`: time and E_rr per lap.
pub fn write_lap_table(laps: &[racecars_control::LapRecord], out: &mut dyn Write) -> Result<()> {
    writeln!(out, "  lap   time [s]   E_rr mean [cm]   E_rr max [cm]")?;
    for (i, l) in laps.iter().enumerate() {
        writeln!(
            out,
            "  {:>3}   {:>8.3}   {:>14.2}   {:>13.2}",
            i + 1,
            l.time_s,
            l.err_mean_m * 100.0,
            l.err_max_m * 100.0
        )?;
    }
    Ok(())
}

/// The braking to a standstill at the end of a run, for the tables: from what speed, how it
/// ended, its time, distance and off-track steps.
pub fn braking_line(b: &racecars_control::BrakingReport) -> String {
    use racecars_control::BrakingEnd;
    format!(
        "{:.2} m/s to {}: {:.2} s, {:.3} m, {} steps off track",
        b.start_speed_mps,
        match b.end {
            Some(BrakingEnd::Stopped) => "a standstill",
            Some(BrakingEnd::Overdue) => "its time bound, NOT STOPPED (D = 0)",
            Some(BrakingEnd::Cut) => "a cut, NOT STOPPED (D = 0)",
            None => "(still braking)",
        },
        b.time_s,
        b.distance_m,
        b.off_track_steps
    )
}

pub use racecars_lab::bench::percentile;
