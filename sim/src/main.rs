//! `racecars-sim`: the simulated car as a UDP service.
//!
//! It receives [`Command`]s (the simulated car link) and publishes either [`StateEstimate`]s
//! straight to a VCU (`--mode fake-vpu`) or [`Truth`] for a VPU's synthetic camera
//! (`--mode truth`). Simulation time follows the wall clock (`--clock realtime`), or runs in
//! lock-step (`--clock lockstep`): after each publication the simulator waits for the next
//! command (at most `--lockstep-timeout-ms` of wall time) and then goes on, so a run takes as
//! long as the controller needs and no longer, and repeats exactly.
//!
//! [`Command`]: racecars_protocol::Command
//! [`StateEstimate`]: racecars_protocol::StateEstimate
//! [`Truth`]: racecars_protocol::Truth

mod service;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use std::net::SocketAddr;
use std::path::PathBuf;

/// What the simulator publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// StateEstimates straight to a VCU, as a VPU would send them (noise, latency, dropouts
    /// from the `[fake_vpu]` settings).
    FakeVpu,
    /// Truth (all cars' poses) for a VPU's synthetic camera.
    Truth,
}

/// How simulation time relates to the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockMode {
    /// Simulation time is the wall time since start.
    Realtime,
    /// Publish, wait for the controller's command, advance: as fast as the controller answers.
    Lockstep,
}

/// The simulated 1:43 car over UDP.
#[derive(Debug, Parser)]
#[command(name = "racecars-sim", version, about)]
pub struct Args {
    /// Car parameter file (configs/cars/*.toml). Give it once for every car, or once per car
    /// (`--cars N`), in grid order.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: Vec<PathBuf>,
    /// Controlled cars (ids 0 to N - 1, car 0 on pole; the grid is `[race]` of the settings).
    /// Car k's commands arrive on `--listen`'s port + k (each on a port of its own when the
    /// port is 0).
    #[arg(long, default_value_t = 1)]
    pub cars: usize,
    /// Run a race of this many laps: the race director holds the cars on the grid until every
    /// car has had a command, turns the lights out `race.lights_s` later, and ends the run
    /// when every car has finished; the summary has the race's table (`race` in `--json`).
    #[arg(long)]
    pub race_laps: Option<u32>,
    /// Track file (TUM CSV or ORCA JSON).
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Simulator settings (configs/sim/*.toml); defaults for every key when absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// What to publish.
    #[arg(long, value_enum, default_value = "fake-vpu")]
    pub mode: Mode,
    /// How simulation time follows the wall clock.
    #[arg(long, value_enum, default_value = "realtime")]
    pub clock: ClockMode,
    /// Where Commands arrive (port 0: any free port, printed on stderr); car k's on this
    /// port + k.
    #[arg(long, default_value = "127.0.0.1:7701")]
    pub listen: SocketAddr,
    /// Where StateEstimates (fake-vpu) or Truth (truth) go; repeat it to send every datagram
    /// to each address (a race's VCUs, each taking its own car's estimates).
    #[arg(long, default_value = "127.0.0.1:7702")]
    pub send_to: Vec<SocketAddr>,
    /// Fake VPU rate, Hz (overrides `fake_vpu.rate_hz`).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Truth publication rate, Hz (truth mode).
    #[arg(long, default_value_t = 100.0)]
    pub truth_rate: f64,
    /// Stop after this much simulation time, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Stop after this many completed laps.
    #[arg(long)]
    pub laps: Option<u32>,
    /// Lock-step: how long to wait for a command after a publication, ms of wall time.
    #[arg(long, default_value_t = 1000)]
    pub lockstep_timeout_ms: u64,
    /// Pre-shared key file (hex) for HMAC-SHA256 datagrams; CRC-32 without.
    #[arg(long)]
    pub key_file: Option<PathBuf>,
    /// Write the true state at every publication to this CSV file (t_s, pose, velocities,
    /// steering and duty cycle as applied, s, offset, off_track, wall_s: the Unix time, to
    /// line the log up with other processes, and car: its id; a row per car).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Obstacle scene (configs/obstacles/*.toml): its cars replace the settings' obstacles.
    #[arg(long)]
    pub obstacles: Option<PathBuf>,
    /// The racing line (a `vcu plan --out` CSV: x_m, y_m, vx_mps columns) that obstacles with
    /// `line = "racing"` drive.
    #[arg(long)]
    pub raceline: Option<PathBuf>,
    /// Print the summary as JSON on stdout (nothing else goes to stdout).
    #[arg(long)]
    pub json: bool,
    /// Also write the summary as JSON to this file (the table still goes to stdout).
    #[arg(long, value_name = "FILE")]
    pub summary_json: Option<PathBuf>,
    /// Without a key, listen on and send to addresses other than loopback anyway (anyone who
    /// can reach them can forge datagrams); warned once.
    #[arg(long)]
    pub insecure: bool,
    /// `--transport udp|zenoh`, `--zenoh-config`, `--zenoh-track`. With zenoh, car k's
    /// commands arrive on `<prefix>/<track>/car/<k>/command` and the estimates (fake-vpu) or
    /// the truth go out on `<prefix>/<track>/estimates` or `.../truth`; `--listen` and
    /// `--send-to` are then unused.
    #[command(flatten)]
    pub transport: racecars_transport::TransportArgs,
}

fn main() {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    if let Err(e) = run(args) {
        eprintln!("racecars-sim: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        (1..=racecars_protocol::MAX_CARS).contains(&args.cars),
        "--cars must be in [1, {}], got {}",
        racecars_protocol::MAX_CARS,
        args.cars
    );
    anyhow::ensure!(
        args.car.len() == 1 || args.car.len() == args.cars,
        "--car is given {} times: give it once (every car the same) or once per car (--cars {})",
        args.car.len(),
        args.cars
    );
    let mut cars = Vec::with_capacity(args.cars);
    for k in 0..args.cars {
        let path = &args.car[k.min(args.car.len() - 1)];
        cars.push(racecars_model::CarParams::from_file(path)?);
    }
    let racecars_track::LoadedTrack { track, warnings } = racecars_track::from_file(&args.track)?;
    for w in &warnings {
        tracing::warn!("{}: {w}", args.track.display());
    }
    let mut cfg = match &args.config {
        Some(p) => racecars_simulator::SimConfig::from_file(p)?,
        None => racecars_simulator::SimConfig::default(),
    };
    if let Some(r) = args.rate {
        cfg.fake_vpu.rate_hz = r;
        cfg.validate("--rate").context("--rate")?;
    }
    if !(args.truth_rate.is_finite() && args.truth_rate > 0.0 && args.truth_rate <= 1000.0) {
        anyhow::bail!(
            "--truth-rate must be in (0, 1000] Hz, got {}",
            args.truth_rate
        );
    }
    let key = match &args.key_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading key file {}", p.display()))?;
            Some(
                racecars_protocol::Key::from_hex(text.trim())
                    .with_context(|| format!("key file {}", p.display()))?,
            )
        }
        None => None,
    };
    let mut exposed = vec![("--listen", args.listen)];
    exposed.extend(args.send_to.iter().map(|a| ("--send-to", *a)));
    if racecars_protocol::check_all_exposures(&exposed, key.is_some(), args.insecure)? {
        tracing::warn!(
            "--insecure: no key, and --listen {} / --send-to {:?} not only on loopback: \
             anyone who can reach them can forge commands and estimates",
            args.listen,
            args.send_to
        );
    }
    anyhow::ensure!(!args.send_to.is_empty(), "--send-to needs an address");
    if args.race_laps == Some(0) {
        anyhow::bail!("--race-laps must be at least 1");
    }
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d} (leave it out to run \
             until stopped)"
        );
    }
    if args.laps == Some(0) {
        anyhow::bail!("--laps must be at least 1 (leave it out to run until stopped)");
    }
    if let Some(p) = &args.obstacles {
        cfg.obstacles = racecars_simulator::SceneConfig::from_file(p)?.obstacles;
    }
    let line = match &args.raceline {
        Some(p) => Some(read_raceline(p, &track)?),
        None => None,
    };
    let world = racecars_simulator::World::with_cars(&cars, track, &cfg, line)?;
    let summary = service::Service::new(&args, world, &cfg.race, key)?.run()?;
    summary.print(args.json)?;
    if let Some(p) = &args.summary_json {
        std::fs::write(p, serde_json::to_string_pretty(&summary)? + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// A raceline CSV (`vcu plan --out`: a `# s_m,x_m,y_m,psi_rad,kappa_radpm,vx_mps,ax_mps2`
/// header, comment lines with `#`) as the racing line of obstacle cars.
fn read_raceline(
    path: &std::path::Path,
    track: &racecars_track::Track,
) -> Result<racecars_simulator::RacingLine> {
    let file = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {file}"))?;
    let mut cols: Option<(usize, usize, usize)> = None;
    let mut points = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if line.starts_with('#') {
            let names: Vec<&str> = line
                .trim_start_matches('#')
                .split(',')
                .map(str::trim)
                .collect();
            let at = |n: &str| names.iter().position(|x| *x == n);
            if let (Some(x), Some(y), Some(v)) = (at("x_m"), at("y_m"), at("vx_mps")) {
                cols = Some((x, y, v));
            }
            continue;
        }
        let Some((cx, cy, cv)) = cols else {
            anyhow::bail!(
                "{file}: line {}: data before a header naming x_m, y_m and vx_mps",
                i + 1
            );
        };
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |c: usize| -> Result<f64> {
            let v = f
                .get(c)
                .with_context(|| format!("{file}: line {}: too few columns", i + 1))?;
            v.parse::<f64>()
                .with_context(|| format!("{file}: line {}: not a number: {v:?}", i + 1))
        };
        points.push((num(cx)?, num(cy)?, num(cv)?));
    }
    racecars_simulator::RacingLine::from_points(track, &points)
        .map_err(|e| anyhow::anyhow!("{file}: {e}"))
}
