//! `vcu bench nmpc [--json]`: the NMPC's step time in closed loop
//! ([`racecars_lab::bench`] says how it is measured). Run it in release:
//! `cargo run --release -p racecars-vcu -- bench nmpc`.

use racecars_lab::bench::{NmpcBench, nmpc};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu bench nmpc`.
#[derive(Debug, clap::Args)]
pub struct NmpcArgs {
    /// Track file.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/tracks/default.csv"
    )]
    pub track: PathBuf,
    /// Car parameter file.
    #[arg(long, value_name = "FILE", default_value = "configs/cars/thesis.toml")]
    pub car: PathBuf,
    /// Controller preset (its N is replaced by each of the benchmark's).
    #[arg(
        long,
        value_name = "FILE",
        default_value = "configs/controllers/constant_mid.toml"
    )]
    pub preset: PathBuf,
    /// Reference speed along the centre line [m/s].
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Control steps per row (1000 steps = 10 s, a lap of the default track at 1 m/s).
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Horizons to run (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "20,25,30,35,40,50")]
    pub horizons: Vec<usize>,
    /// Pin the benchmark thread to this CPU (Linux).
    #[arg(long, value_name = "CPU")]
    pub cpu: Option<usize>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn pin_to(cpu: usize) -> anyhow::Result<()> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET and sched_setaffinity only
    // touch the set we own, for the calling thread (pid 0).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            anyhow::bail!(
                "cannot pin to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    Ok(())
}

/// Run `vcu bench nmpc`.
pub fn run(args: &NmpcArgs, out: &mut impl Write) -> anyhow::Result<()> {
    if let Some(cpu) = args.cpu {
        pin_to(cpu)?;
    }
    let report = nmpc(&NmpcBench {
        track: args.track.clone(),
        car: args.car.clone(),
        preset: args.preset.clone(),
        speed: args.speed,
        steps: args.steps,
        horizons: args.horizons.clone(),
        cpu: args.cpu,
    })?;
    if args.json {
        crate::output::print_json(out, &report)?;
        return Ok(());
    }
    writeln!(
        out,
        "NMPC step (prepare + feedback), closed loop on {} ({}), car {}, preset {} with N varied, Ts {} s, {} steps per row{}",
        report.track,
        report.reference,
        report.car,
        report.preset,
        report.ts_s,
        args.steps,
        args.cpu
            .map(|c| format!(", pinned to CPU {c}"))
            .unwrap_or_default()
    )?;
    writeln!(
        out,
        "{:<10} {:>3} {:>7} | {:>7} {:>7} {:>7} | {:>7} {:>7} | {:>6} | {:>6} {:>6} | {:>5} {:>4} | {:>6} {:>7} {:>5} {:>6}",
        "model",
        "N",
        "borders",
        "median",
        "p99",
        "max",
        "cpu med",
        "cpu p99",
        ">5ms",
        "prep",
        "fb",
        "QP it",
        "max",
        "failed",
        "E_rr mm",
        "off",
        "slack"
    )?;
    writeln!(
        out,
        "{:<10} {:>3} {:>7} | {:>7} {:>7} {:>7} | {:>7} {:>7} | {:>6} | {:>6} {:>6} | {:>5} {:>4} | {:>6} {:>7} {:>5} {:>6}",
        "",
        "",
        "",
        "ms",
        "ms",
        "ms",
        "ms",
        "ms",
        "%",
        "ms",
        "ms",
        "med",
        "",
        "steps",
        "",
        "steps",
        "steps"
    )?;
    for r in &report.rows {
        writeln!(
            out,
            "{:<10} {:>3} {:>7} | {:>7.3} {:>7.3} {:>7.3} | {:>7.3} {:>7.3} | {:>6.2} | {:>6.3} {:>6.3} | {:>5.0} {:>4} | {:>6} {:>7.2} {:>5} {:>6}",
            r.model,
            r.n,
            if r.borders { "on" } else { "off" },
            r.median_ms,
            r.p99_ms,
            r.max_ms,
            r.cpu_median_ms,
            r.cpu_p99_ms,
            r.over_5ms_pct,
            r.preparation_median_ms,
            r.feedback_median_ms,
            r.qp_iterations_median,
            r.qp_iterations_max,
            r.not_solved,
            1e3 * r.err_mean_m,
            r.off_track_steps,
            r.border_slack_steps
        )?;
    }
    Ok(())
}
