//! `vcu identify`: parameter identification (thesis section 2.3).
//!
//! - `vcu identify run --sim --car TRUE.toml --out DIR`: every experiment (steady-state
//!   cornering and longitudinal steps, each on the track in both directions) in lock-step
//!   simulation against the car TRUE.toml, the estimates from the fake VPU with the noise the
//!   VPU measures (`--sim-config`, default configs/sim/vpu_measured.toml). Each run writes
//!   `DIR/<kind>_<direction>.mcap` (the VCU's recording) and `.csv` (what the fit needs).
//! - `vcu identify run --config VCU.toml --kind K --out DIR [--reverse]`: the same experiment
//!   on the real car: `vcu run` with the experiment's driver in place of the NMPC (VPU over
//!   UDP, the car link of the config), recorded to `DIR/<kind>_<direction>.mcap` and `.csv`.
//!   The driver knows the car file of the config (its speeds come from it) and the track;
//!   `--reverse` drives the track the other way (both turning directions need both runs).
//! - `vcu identify fit LOG... --car NOMINAL.toml --out FITTED.toml [--json] [--plot DIR]`: the
//!   fits of [`racecars_ident`] on the logs (CSV or MCAP), FITTED.toml = NOMINAL.toml with the
//!   tyres and the drivetrain replaced (in newtons). `--compare TRUE.toml` adds the relative
//!   error of each value (for the simulator, where the truth is known).
//! - `vcu identify validate --car FITTED.toml --log HELDOUT.csv [--true-car TRUE.toml]`: the
//!   fitted model against a held-out run (open loop over 1 s windows from the logged state
//!   with the logged commands: position and speed errors, the thesis's comparison of
//!   simulation and experiment), and with `--true-car` the lap at `race` of the controller
//!   knowing FITTED.toml while the simulated car is TRUE.toml, beside the lap with TRUE.toml
//!   known.
//!
//! The CSV: header `t_s,x_m,y_m,yaw_rad,steering_cmd_rad,duty_cmd`, one row per pose the car
//! was seen in (capture time, on the clock of the commands), with the last command sent
//! before it.

use super::print_json;
use anyhow::{Context, Result, bail};
use clap::{Subcommand, ValueEnum};
use racecars_ident::experiment::Kind;
use racecars_lab::charts::register_font;
use racecars_lab::identify::*;
use racecars_model::CarParams;
use std::io::Write;
use std::path::PathBuf;

/// `vcu identify`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

/// The experiment kinds on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    /// Constant speeds on the bends (eq 2.46-2.47).
    SteadyState,
    /// Duty steps and coast-downs (C_m1, C_m2, C_r0, C_r2).
    Longitudinal,
    /// Both.
    All,
}

impl KindArg {
    fn kinds(self) -> Vec<Kind> {
        match self {
            KindArg::SteadyState => vec![Kind::SteadyState],
            KindArg::Longitudinal => vec![Kind::Longitudinal],
            KindArg::All => vec![Kind::SteadyState, Kind::Longitudinal],
        }
    }
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum What {
    /// Drive the experiments (simulated with --sim, else the real car of --config).
    Run(RunArgs),
    /// Fit the car's tyres and drivetrain to experiment logs.
    Fit(FitArgs),
    /// The fitted model against a held-out run (and a lap of the simulated true car).
    Validate(ValidateArgs),
}

/// `vcu identify run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Which experiment.
    #[arg(long, value_enum, default_value = "all")]
    pub kind: KindArg,
    /// Simulate (lock-step) instead of driving the real car.
    #[arg(long)]
    pub sim: bool,
    /// --sim: the simulated car (its mechanical parameters and limits are the driver's too).
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// --sim: the track.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// --sim: simulator settings (the fake VPU's noise).
    #[arg(long, default_value = "configs/sim/vpu_measured.toml")]
    pub sim_config: PathBuf,
    /// The real car: the `vcu run` settings (track, car, link, estimates).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The real car: drive the track the other way round.
    #[arg(long)]
    pub reverse: bool,
    /// Folder for the logs (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Print what was run as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `vcu identify fit`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// Experiment logs (`.csv` or `.mcap`).
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// The car file whose mechanical parameters (Table 2.2), limits and body are kept.
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// The fitted car file to write.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The true car (simulator runs): report each value's error against it.
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Half width of the smoothing window, s (0.05 for 100 frames/s; 0.1 for 30).
    #[arg(long, default_value_t = 0.05)]
    pub window_s: f64,
    /// The link's delay from command to actuator, s.
    #[arg(long, default_value_t = 0.0)]
    pub input_delay_s: f64,
    /// Folder for the force-vs-slip plot (Figure 2.5), PNG and SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Font for the plot.
    #[arg(
        long,
        default_value = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"
    )]
    pub font: PathBuf,
    /// Write every sample's derived quantities (velocities, accelerations, servo angle, slip
    /// angles, axle forces, steady flag) to this CSV.
    #[arg(long, value_name = "FILE.csv")]
    pub samples: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `vcu identify validate`.
#[derive(Debug, clap::Args)]
pub struct ValidateArgs {
    /// The fitted car file.
    #[arg(long)]
    pub car: PathBuf,
    /// Held-out experiment logs (`.csv` or `.mcap`).
    #[arg(long, required = true)]
    pub log: Vec<PathBuf>,
    /// The true car: also lap the default track at `race` with the controller knowing the
    /// fitted car while the simulated car is this one.
    #[arg(long)]
    pub true_car: Option<PathBuf>,
    /// The track of that lap.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Laps of it.
    #[arg(long, default_value_t = 3)]
    pub laps: u32,
    /// Smoothing window (as `fit`), s.
    #[arg(long, default_value_t = 0.05)]
    pub window_s: f64,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `vcu identify`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    match &args.what {
        What::Run(a) => run_experiments(a, out),
        What::Fit(a) => run_fit(a, out),
        What::Validate(a) => run_validate(a, out),
    }
}

fn run_experiments(a: &RunArgs, out: &mut dyn Write) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut records = Vec::new();
    if !a.sim {
        let cfg_path = a
            .config
            .as_ref()
            .context("the real car needs --config VCU.toml (or --sim for the simulator)")?;
        for kind in a.kind.kinds() {
            let dir = if a.reverse { "reverse" } else { "forward" };
            let base = a.out.join(format!("{}_{dir}", kind_name(kind)));
            let mcap = base.with_extension("mcap");
            let mut track_override = None;
            if a.reverse {
                let cfg = racecars_vcu_runtime::config::RunConfig::from_file(cfg_path)?;
                std::fs::create_dir_all(a.out.join("track"))?;
                let t = a.out.join("track").join("reversed.csv");
                reversed_track(&cfg.track, &t)?;
                track_override = Some(t);
            }
            let rargs = super::run::Args {
                config: cfg_path.clone(),
                json: false,
                laps: None,
                duration: None,
                car_id: None,
                pace: None,
                listen: None,
                link_to: None,
                insecure: false,
                stats_every: None,
                record: Some(mcap.clone()),
                web: None,
                realtime: Default::default(),
                transport: Default::default(),
                identify: Some(kind),
                track_override,
            };
            super::run::run(&rargs, &mut std::io::stderr())?;
            let log = log_from_recording(&mcap)?;
            let csv = base.with_extension("csv");
            write_csv(&csv, &log)?;
            records.push(RunRecord {
                kind: kind_name(kind),
                direction: dir,
                mcap: mcap.display().to_string(),
                csv: csv.display().to_string(),
                samples: log.len(),
                levels: Vec::new(),
                off_track_steps: 0,
            });
        }
    } else {
        // In a folder of its own, so that DIR/*.csv are the logs alone.
        std::fs::create_dir_all(a.out.join("track"))?;
        let reversed = a.out.join("track").join("reversed.csv");
        reversed_track(&a.track, &reversed)?;
        for kind in a.kind.kinds() {
            for (dir, track) in [("forward", a.track.clone()), ("reverse", reversed.clone())] {
                let base = a.out.join(format!("{}_{dir}", kind_name(kind)));
                let rec = simulate_experiment(&a.car, &a.sim_config, kind, &track, &base)?;
                records.push(RunRecord {
                    direction: dir,
                    ..rec
                });
            }
        }
    }
    if a.json {
        print_json(out, &serde_json::json!({ "runs": records }))?;
    } else {
        for r in &records {
            let abandoned = r.levels.iter().filter(|l| l.abandoned).count();
            writeln!(
                out,
                "  {:<13} {:<8} {:>6} samples, {} levels ({} abandoned near a border), {} steps off -> {}",
                r.kind,
                r.direction,
                r.samples,
                r.levels.len(),
                abandoned,
                r.off_track_steps,
                r.csv
            )?;
        }
    }
    Ok(())
}

fn run_fit(a: &FitArgs, out: &mut dyn Write) -> Result<()> {
    if !(a.window_s.is_finite() && a.window_s > 0.0 && a.window_s <= 1.0) {
        bail!("--window-s must be in (0, 1] s");
    }
    let nominal = CarParams::from_file(&a.car)?;
    let m = mechanics(&nominal, a.input_delay_s);
    let samples = all_forces(&a.logs, &m, a.window_s)?;
    if let Some(p) = &a.samples {
        let mut t = String::from(
            "t_s,vx_mps,vy_mps,omega_radps,ax_mps2,ay_mps2,domega_radps2,steering_rad,duty,alpha_f_rad,alpha_r_rad,f_fy_n,f_ry_n,f_rx_n,steady\n",
        );
        for s in &samples {
            t.push_str(&format!(
                "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}\n",
                s.t, s.vx, s.vy, s.omega, s.ax, s.ay, s.domega, s.steering, s.duty, s.alpha_f,
                s.alpha_r, s.f_fy, s.f_ry, s.f_rx, u8::from(s.steady)
            ));
        }
        std::fs::write(p, t).with_context(|| format!("writing {}", p.display()))?;
    }
    let report = fit_samples(
        &samples,
        &nominal,
        &FitOptions {
            window_s: a.window_s,
            compare: a.compare.as_deref(),
            out: a.out.as_deref(),
            logs: &a.logs,
        },
    )?;
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir)?;
        register_font(&a.font)?;
        plot_forces(dir, &samples, &report)?;
    }
    if a.json {
        print_json(out, &report)?;
    } else {
        writeln!(
            out,
            "  {:<16} {:>12} {:>12} {:>12} {:>9}",
            "key", "value", "+-95%", "true", "error"
        )?;
        for v in &report.values {
            writeln!(
                out,
                "  {:<16} {:>12.6} {:>12.6} {:>12} {:>9}",
                v.key,
                v.value,
                v.ci95,
                v.truth.map_or("-".into(), |t| format!("{t:.6}")),
                v.rel_error
                    .map_or("-".into(), |e| format!("{:+.1} %", e * 100.0))
            )?;
        }
        writeln!(
            out,
            "  {} quasi-steady samples (lateral), {} (drivetrain); RMS residuals {:.4} / {:.4} / {:.4} N",
            report.lateral_samples,
            report.longitudinal_samples,
            report.rms_residual_n[0],
            report.rms_residual_n[1],
            report.rms_residual_n[2]
        )?;
        for w in &report.warnings {
            writeln!(out, "  warning: {w}")?;
        }
        if let Some(o) = &report.out {
            writeln!(out, "  wrote {o}")?;
        }
    }
    Ok(())
}

fn run_validate(a: &ValidateArgs, out: &mut dyn Write) -> Result<()> {
    let car = CarParams::from_file(&a.car)?;
    let (windows, position_rms_m, speed_rms_mps, position_max_m) =
        open_loop(&car, &a.log, a.window_s)?;
    let mut report = ValidateReport {
        windows,
        position_rms_m,
        speed_rms_mps,
        position_max_m,
        position_rms_true_m: None,
        lap_fitted_s: None,
        lap_true_s: None,
        lap_rel_diff: None,
        off_track_steps_fitted: None,
    };
    if let Some(tp) = &a.true_car {
        let truth = CarParams::from_file(tp)?;
        report.position_rms_true_m = Some(open_loop(&truth, &a.log, a.window_s)?.1);
        let (lf, off) = mismatch_lap(&a.track, &a.car, &truth, a.laps)?;
        let (lt, _) = mismatch_lap(&a.track, tp, &truth, a.laps)?;
        report.lap_fitted_s = Some(lf);
        report.lap_true_s = Some(lt);
        report.lap_rel_diff = Some((lf - lt) / lt);
        report.off_track_steps_fitted = Some(off);
    }
    if a.json {
        print_json(out, &report)?;
    } else {
        writeln!(
            out,
            "  open loop, {} windows of 1 s: position at the end {:.1} mm RMS ({:.1} mm max{}), speed {:.3} m/s RMS",
            report.windows,
            report.position_rms_m * 1e3,
            report.position_max_m * 1e3,
            report
                .position_rms_true_m
                .map_or(String::new(), |t| format!(
                    "; the true car's model: {:.1} mm RMS",
                    t * 1e3
                )),
            report.speed_rms_mps
        )?;
        if let (Some(lf), Some(lt), Some(d), Some(off)) = (
            report.lap_fitted_s,
            report.lap_true_s,
            report.lap_rel_diff,
            report.off_track_steps_fitted,
        ) {
            writeln!(
                out,
                "  race on {}: {lf:.3} s knowing the fitted car, {lt:.3} s knowing the true one ({:+.2} %), {off} steps off",
                a.track.display(),
                d * 100.0
            )?;
        }
    }
    Ok(())
}
