//! `vcu export FILE.mcap --csv DIR`: one CSV per channel (see `racecars_telemetry::csv` for
//! the columns), for spreadsheets and pandas.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
    /// Folder for the CSV files (created).
    #[arg(long, value_name = "DIR")]
    pub csv: PathBuf,
    /// Also the Foxglove scene channels (`/vcu/scene`, `/track`), which only redraw what
    /// `/vcu/step` holds.
    #[arg(long)]
    pub all: bool,
    /// Print what was written as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `vcu export`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    let all = args.all;
    let rec = racecars_telemetry::Recording::read_topics(&args.file, |t| {
        all || (t != racecars_telemetry::TOPIC_SCENE && t != racecars_telemetry::TOPIC_TRACK)
    })?;
    if let Some(t) = &rec.truncated {
        eprintln!("vcu export: {}: {t}", args.file.display());
    }
    let files = racecars_telemetry::csv::export(&rec, &args.csv, args.all)
        .with_context(|| format!("exporting {}", args.file.display()))?;
    if args.json {
        let v: Vec<_> = files
            .iter()
            .map(|(p, n)| serde_json::json!({ "file": p.display().to_string(), "rows": n }))
            .collect();
        crate::output::print_json(
            out,
            &serde_json::json!({ "files": v, "truncated": rec.truncated }),
        )?;
    } else {
        for (p, n) in files {
            writeln!(out, "  {:<40} {n} rows", p.display())?;
        }
    }
    Ok(())
}
