//! todo
use anyhow::Result;
/// Args.
#[derive(Debug, clap::Parser)]
pub struct Args {}
/// Run.
pub fn run(_a: &Args) -> Result<()> {
    Ok(())
}
