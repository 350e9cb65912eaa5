//! `vcu experiment --all [--json] [--out DIR]`: the thesis's chapter-4 evidence from one
//! command. Each case of SEED_NOTES' table (the presets `optimal_low` ... `best_lap`), the
//! no-slip (4-state) baseline at its best and `race`, in lock-step simulation on
//! `configs/tracks/thesis.csv` with the thesis car, printed beside the thesis's simulation
//! figures. Nothing is tuned per case: each preset is the thesis's weights as shipped.
//!
//! How each case is driven and measured (the choices a reader needs to compare):
//! - two laps from rest on the planned line at the start; the figures are those of the second
//!   (flying) lap, which the thesis's laps (started at speed) are closer to;
//! - `err_mean_m`: the thesis's E_rr, the mean distance between the planned and the driven
//!   position at each step, over the lap;
//! - `path_dev_mean_m` / `path_dev_max_m`: the distance of each driven (true) position from the
//!   planned *path* (the global plan's polyline, wherever along it), mean and max over the lap:
//!   unlike E_rr it does not count being early or late on the plan;
//! - `plan_lap_time_s`: the planner's own minimum-time estimate on its path (the speed profile
//!   at the car's limit), against which `lap_time_s` is the driven figure;
//! - `max_ay_mps2`: the largest |a_y| over the lap, a_y = dv_y/dt + v_x r from the true state;
//!   P = max |a_y| / g (eq 4.2);
//! - rows: `ideal` (the controller gets the true state), `vpu` (the fake VPU with the noise and
//!   latency that `vpu eval` measures, configs/sim/vpu_measured.toml) and `sim2real` (the true
//!   state; the simulated car's motor gain C_m1 15 % lower and its tyres' peak forces D 10 %
//!   lower, the controller unchanged: the battery and dust of section 4.5);
//! - the 4-state baseline "at its best": the highest constant speed (0.1 m/s steps from
//!   0.6 m/s, capped where the tyres cannot hold it) at which the no-slip NMPC (the
//!   `constant_mid` weights, N = 40) drives both laps with no step off the track; the same
//!   search with the lateral-slip NMPC is the row it is compared with.

use anyhow::Result;
use racecars_lab::experiment::{ExperimentReport, Settings, cm, experiment, sec};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu experiment`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Every case (the only mode today; required so that a bare `vcu experiment` says what
    /// it would do).
    #[arg(long, conflicts_with = "cases")]
    pub all: bool,
    /// Only these cases, comma-separated: the thesis's (`optimal_low`, ..., `best_lap`),
    /// `race`, `kinematic_best`, `slip_best`.
    #[arg(long, value_delimiter = ',')]
    pub cases: Vec<String>,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write each case's recording and plots into DIR/<case>/ and the solver-time-vs-N plot
    /// into DIR.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The track.
    #[arg(long, default_value = "configs/tracks/thesis.csv")]
    pub track: PathBuf,
    /// The car.
    #[arg(long, default_value = "configs/cars/thesis.toml")]
    pub car: PathBuf,
    /// The fake VPU's settings for the `vpu` rows.
    #[arg(long, default_value = "configs/sim/vpu_measured.toml")]
    pub vpu_sim_config: PathBuf,
    /// Font for the plots.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
}

/// Run `vcu experiment`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    let settings = Settings {
        track: args.track.clone(),
        car: args.car.clone(),
        vpu_sim_config: args.vpu_sim_config.clone(),
        out: args.out.clone(),
        font: args.font.clone(),
    };
    let report = experiment(&settings, args.all, &args.cases)?;
    if args.json {
        return super::print_json(out, &report);
    }
    print_table(&report, out)
}

fn print_table(r: &ExperimentReport, out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "vcu experiment: {} with {} (flying lap of 2, lock-step)",
        r.track, r.car
    )?;
    writeln!(
        out,
        "  {:<15} {:<8} {:>3} {:>8}  {:>8} {:>8}  {:>7} {:>7} {:>8}  {:>7} {:>5} {:>4}  | thesis sim: {:>7} {:>8} | exp: {:>7} {:>8}",
        "case",
        "rows",
        "N",
        "lap [s]",
        "plan [s]",
        "lap/plan",
        "E_rr cm",
        "dev cm",
        "dev max",
        "a_y",
        "P",
        "off",
        "E_rr cm",
        "lap [s]",
        "E_rr cm",
        "lap [s]"
    )?;
    for c in &r.cases {
        let name = match c.speed_mps {
            Some(v) => format!("{} {v:.1}", c.name),
            None => c.name.clone(),
        };
        writeln!(
            out,
            "  {:<15} {:<8} {:>3} {:>8}  {:>8.3} {:>8}  {:>7} {:>7} {:>8}  {:>7} {:>5} {:>4}  | {:>19} {:>8} | {:>12} {:>8}",
            name,
            c.variant,
            c.n,
            sec(c.lap_time_s),
            c.plan_lap_time_s,
            c.lap_time_s
                .map_or("-".into(), |l| format!("{:.3}", l / c.plan_lap_time_s)),
            cm(c.err_mean_m),
            cm(c.path_dev_mean_m),
            cm(c.path_dev_max_m),
            c.max_ay_mps2.map_or("-".into(), |a| format!("{a:.2}")),
            c.p.map_or("-".into(), |p| format!("{p:.2}")),
            c.off_track_steps,
            cm(c.thesis_err_m),
            sec(c.thesis_lap_time_s),
            cm(c.thesis_exp_err_m),
            sec(c.thesis_exp_lap_time_s),
        )?;
    }
    for f in &r.findings {
        writeln!(
            out,
            "  {} {}: {}",
            if f.holds { "HOLDS" } else { "DOES NOT HOLD" },
            f.claim,
            f.detail
        )?;
    }
    writeln!(out, "  wall time {:.1} s", r.wall_time_s)?;
    Ok(())
}
