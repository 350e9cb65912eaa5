//! `vcu bench`: the benchmarks, one file each: `nmpc` (the NMPC's step in closed loop),
//! `loop` (the service over loopback, [`loopback`]), `avoid` and `step` (obstacle avoidance
//! and the whole control step, [`avoid`]), `soak`, `record`, `min-time`.

pub mod avoid;
pub mod loopback;
pub mod min_time;
pub mod nmpc;
pub mod record;
pub mod soak;

use std::io::Write;

/// Arguments of `vcu bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to benchmark.
    #[command(subcommand)]
    pub what: What,
}

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// NMPC step time in closed loop, both models, N = 20 ... 50.
    Nmpc(nmpc::NmpcArgs),
    /// The service over loopback: `vcu run` + `racecars-sim` as processes, datagram in ->
    /// command out latency, overruns at 100 Hz, over N laps.
    Loop(loopback::Args),
    /// The obstacle avoidance's step (threats, grid, DP, borders) for grid sizes 30 x 8 to
    /// 50 x 14 with 1-3 obstacles on the grid.
    Avoid(avoid::AvoidArgs),
    /// The whole control step with parked obstacles (avoidance + horizon QPs + NMPC) in
    /// closed loop.
    Step(avoid::StepArgs),
    /// The service left running with faults on loopback: RSS, step p99 and counters sampled
    /// every minute.
    Soak(soak::SoakArgs),
    /// What `--record` costs: the service over loopback for N minutes without recording,
    /// then N minutes with it; step p99 ratio, dropped records, file size.
    Record(record::RecordArgs),
    /// The minimum-time planner's solve time on a track, each car cold and warm.
    MinTime(min_time::MinTimeArgs),
}

/// Runs `vcu bench`.
pub fn run(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    match &args.what {
        What::Nmpc(a) => nmpc::run(a, out),
        What::Loop(a) => loopback::run(a, out),
        What::Avoid(a) => avoid::bench_avoid(a, out),
        What::Step(a) => avoid::bench_step(a, out),
        What::Soak(a) => soak::run(a, out),
        What::Record(a) => record::run(a, out),
        What::MinTime(a) => min_time::run(a, out),
    }
}
