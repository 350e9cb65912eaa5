//! Command-line interface: one subcommand per tool, and the dispatch. To add one (`plan`,
//! `simulate`, `run`, `bench`, ...): write `commands/<name>.rs` with an `Args` struct (clap
//! `Args` derive) and a `run(&Args, out) -> anyhow::Result<()>` that calls into the
//! libraries, then add a variant and a match arm here.

use clap::{Parser, Subcommand};

use crate::commands;

/// RaceCars vehicle control unit.
#[derive(Debug, Parser)]
#[command(name = "vcu", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Load a track file, check it and print its figures.
    TrackInfo(commands::track_info::Args),
    /// Plan the global (closed-lap) trajectory of a track for a car; print its figures.
    Plan(commands::plan::Args),
    /// A PNG of a run (driven vs planned path, speed) from `vcu simulate --trace`.
    Plot(commands::plot::Args),
    /// Simulator + planner + NMPC in one process, lock-step, as fast as possible: a lap table.
    Simulate(commands::simulate::Args),
    /// The VCU as a service: estimates in over UDP, NMPC per step, commands out to the car link.
    Run(commands::run::Args),
    /// The obstacle-avoidance goals: every scene, car and speed for N laps, a table of
    /// collisions, steps off the track and lap times (run in release).
    Scenes(commands::scenes::Args),
    /// A race of several cars in one process, lock-step (a controller per car, each avoiding
    /// the others): finishing order, lap table, contacts, overtakes (run in release).
    Race(commands::race::Args),
    /// Benchmarks (`bench nmpc`: NMPC step time in closed loop; `bench loop`: the service over
    /// loopback, latency and overruns); run in release.
    Bench(commands::bench::Args),
    /// Feed a recording's estimates through the VCU again and check every command is
    /// bit-identical (first difference reported with its step and field).
    Replay(commands::replay::Args),
    /// One CSV per channel of a recording (`--csv DIR`).
    Export(commands::export::Args),
    /// Parameter identification (thesis section 2.3): drive the experiments, fit the tyres
    /// and the drivetrain, validate the fitted car.
    Identify(commands::identify::Args),
    /// The recorded run's estimates (the VPU's, the EKF's) against a simulator's truth: RMS
    /// of position, heading, v_x, v_y and yaw rate.
    Estimates(commands::estimates::Args),
    /// The plots of a recorded run (PNG and SVG) into a folder.
    Report(commands::report::Args),
    /// The thesis's chapter-4 cases in lock-step simulation on the thesis track, beside the
    /// thesis's figures (run in release).
    Experiment(commands::experiment::Args),
}

impl Command {
    /// Runs the subcommand, its output on stdout.
    pub fn exec(self) -> anyhow::Result<()> {
        let out = &mut std::io::stdout().lock();
        match self {
            Command::TrackInfo(args) => commands::track_info::run(&args, out),
            Command::Plan(args) => commands::plan::run(&args, out),
            Command::Plot(args) => commands::plot::run(&args),
            Command::Simulate(args) => commands::simulate::run(&args, out),
            Command::Run(args) => commands::run::run(&args, out),
            Command::Scenes(args) => commands::scenes::run(&args, out),
            Command::Race(args) => commands::race::run(&args, out),
            Command::Bench(args) => commands::bench::run(&args, out),
            Command::Replay(args) => commands::replay::run(&args, out),
            Command::Export(args) => commands::export::run(&args, out),
            Command::Identify(args) => commands::identify::run(&args, out),
            Command::Estimates(args) => commands::estimates::run(&args, out),
            Command::Report(args) => commands::report::run(&args, out),
            Command::Experiment(args) => commands::experiment::run(&args, out),
        }
    }
}
