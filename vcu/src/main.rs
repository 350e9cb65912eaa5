//! `vcu`: the vehicle control unit of the RaceCars testbed (planner, NMPC and
//! car link) and its tools, one subcommand each (see `cli.rs`).

mod cli;
mod commands;
mod estimator;
mod web;

use std::process::ExitCode;

// The unit tests' "allocates nothing" checks count the allocations of the thread that arms
// the counter (racecars_testkit); other threads are not disturbed.
#[cfg(test)]
#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
