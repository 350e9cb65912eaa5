//! One module per subcommand.

pub mod bench;
pub mod bench_avoid;
pub mod bench_loop;
pub mod bench_min_time;
pub mod bench_record;
pub mod bench_soak;
pub mod estimates;
pub mod experiment;
pub mod export;
pub mod identify;
pub mod plan;
pub mod plot;
pub mod race;
pub mod replay;
pub mod report;
pub mod run;
pub mod scenes;
pub mod simulate;
pub mod track_info;

use crate::cli::Command;

/// Runs a subcommand.
pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::TrackInfo(args) => track_info::run(&args, &mut std::io::stdout().lock()),
        Command::Plan(args) => plan::run(&args, &mut std::io::stdout().lock()),
        Command::Plot(args) => plot::run(&args),
        Command::Simulate(args) => simulate::run(&args, &mut std::io::stdout().lock()),
        Command::Run(args) => run::run(&args, &mut std::io::stdout().lock()),
        Command::Scenes(args) => scenes::run(&args, &mut std::io::stdout().lock()),
        Command::Race(args) => race::run(&args, &mut std::io::stdout().lock()),
        Command::Bench(args) => bench::run(&args, &mut std::io::stdout().lock()),
        Command::Replay(args) => replay::run(&args, &mut std::io::stdout().lock()),
        Command::Export(args) => export::run(&args, &mut std::io::stdout().lock()),
        Command::Identify(args) => identify::run(&args, &mut std::io::stdout().lock()),
        Command::Estimates(args) => estimates::run(&args, &mut std::io::stdout().lock()),
        Command::Report(args) => report::run(&args, &mut std::io::stdout().lock()),
        Command::Experiment(args) => experiment::run(&args, &mut std::io::stdout().lock()),
    }
}

pub use crate::output::{init_tracing, print_json};
