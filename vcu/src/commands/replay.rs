//! `vcu replay FILE.mcap`: feed a recorded run's inputs through the VCU again, in lock-step,
//! and check that every command is bit-identical to the recorded one
//! ([`racecars_lab::replay`] says how).

use anyhow::{Result, bail};
use racecars_lab::replay::replay_file;
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (`vcu run --record` or `vcu simulate --record`).
    pub file: PathBuf,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `vcu replay`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    let r = replay_file(&args.file)?;
    if args.json {
        super::print_json(out, &r)?;
    } else {
        writeln!(out, "vcu replay {} (a `vcu {}` run)", r.file, r.command)?;
        if let Some(t) = &r.truncated {
            writeln!(out, "  note: {t}")?;
        }
        writeln!(out, "  {} of {} steps bit-identical", r.identical, r.steps)?;
        if let Some(d) = &r.first_difference {
            writeln!(
                out,
                "  FIRST DIFFERENCE at step {}: {} recorded {:e}, replayed {:e}",
                d.step, d.field, d.recorded, d.replayed
            )?;
        }
    }
    if let Some(d) = r.first_difference {
        bail!(
            "replay differs at step {} ({}: recorded {}, replayed {})",
            d.step,
            d.field,
            d.recorded,
            d.replayed
        );
    }
    Ok(())
}
