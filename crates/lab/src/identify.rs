//! The work of `vcu identify` (thesis section 2.3): the experiments in lock-step simulation,
//! the logs (from a recording, as CSV), the fits of [`racecars_ident`] with their confidence
//! and saturation, the fitted car file, the force-vs-slip plot and the open-loop validation.
//!
//! The CSV: header `t_s,x_m,y_m,yaw_rad,steering_cmd_rad,duty_cmd`, one row per pose the car
//! was seen in (capture time, on the clock of the commands), with the last command sent
//! before it.

use crate::charts::{Chart, Series, save};
use crate::lockstep::{Extras, LoopOptions, Scenario, StartAt, run_loop};
use anyhow::{Context, Result, bail};
use racecars_ident::experiment::{ExperimentDriver, Kind, SPEED_LEVELS};
use racecars_ident::fit::{self, Fit};
use racecars_ident::forces::{ForceSample, LogSample, Mechanics, forces};
use racecars_model::{CarParams, DynamicInput, DynamicModel, DynamicState, rk4_step};
use racecars_telemetry::{Recording, TOPIC_STEP, VcuStep};
use std::path::{Path, PathBuf};

/// What [`fit_samples`] is asked beyond the samples and the nominal car.
pub struct FitOptions<'a> {
    /// Half width of the smoothing window, s.
    pub window_s: f64,
    /// The true car (simulator runs): each value's error against it.
    pub compare: Option<&'a Path>,
    /// The fitted car file to write.
    pub out: Option<&'a Path>,
    /// The logs the fit came from (named in the file written).
    pub logs: &'a [PathBuf],
}

/// The name of an experiment in file names and reports.
pub fn kind_name(k: Kind) -> &'static str {
    match k {
        Kind::SteadyState => "steady_state",
        Kind::Longitudinal => "longitudinal",
    }
}

/// A track CSV driven the other way: rows reversed, left and right widths swapped.
pub fn reversed_track(src: &Path, dst: &Path) -> Result<()> {
    let text =
        std::fs::read_to_string(src).with_context(|| format!("reading {}", src.display()))?;
    let (mut comments, mut rows) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            if rows.is_empty() {
                comments.push(line.to_string());
            }
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != 4 {
            bail!(
                "{}:{}: reversing needs rows x_m,y_m,w_tr_right_m,w_tr_left_m",
                src.display(),
                i + 1
            );
        }
        rows.push(format!("{},{},{},{}", f[0], f[1], f[3], f[2]));
    }
    rows.reverse();
    let mut s = comments.join("\n");
    s.push_str(&format!(
        "\n# reversed from {} by vcu identify\n",
        src.display()
    ));
    s.push_str(&rows.join("\n"));
    s.push('\n');
    std::fs::write(dst, s).with_context(|| format!("writing {}", dst.display()))
}

/// The fit's inputs from a VCU recording: every seen estimate with the last command before it.
pub fn log_from_recording(path: &Path) -> Result<Vec<LogSample>> {
    let rec = Recording::read_topics(path, |t| t == TOPIC_STEP)?;
    let steps: Vec<VcuStep> = rec.parse(TOPIC_STEP)?;
    // The commands by the time they were sent (the step's), and each pose with the last one
    // sent before its capture (a pose arrives a latency after it; both times are the step
    // clock's). A command sent at the capture's instant (lock-step) came from that frame or
    // later, so it is not before it: 1 us of tolerance for the clocks' rounding.
    let commands: Vec<(f64, f64, f64)> = steps
        .iter()
        .map(|st| (st.t_s, st.command.steering, st.command.duty_cycle))
        .collect();
    let mut out = Vec::new();
    for r in steps.iter().flat_map(|st| &st.received).filter(|r| r.seen) {
        let i = commands.partition_point(|c| c.0 < r.t_capture_s - 1e-6);
        if i == 0 {
            continue;
        }
        let (_, s, d) = commands[i - 1];
        out.push(LogSample {
            t: r.t_capture_s,
            x: r.vpu[0],
            y: r.vpu[1],
            yaw: r.vpu[2],
            steering_cmd: s,
            duty_cmd: d,
        });
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    out.dedup_by(|a, b| a.t == b.t);
    if out.is_empty() {
        bail!("{}: no seen estimate recorded", path.display());
    }
    Ok(out)
}

/// Write a log as the fit's CSV (see the module docs).
pub fn write_csv(path: &Path, log: &[LogSample]) -> Result<()> {
    let mut s = String::from("t_s,x_m,y_m,yaw_rad,steering_cmd_rad,duty_cmd\n");
    for r in log {
        s.push_str(&format!(
            "{:.6},{:.7},{:.7},{:.7},{:.7},{:.7}\n",
            r.t, r.x, r.y, r.yaw, r.steering_cmd, r.duty_cmd
        ));
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// Read a log: CSV (the header above) or a VCU recording.
pub fn read_log(path: &Path) -> Result<Vec<LogSample>> {
    if path.extension().is_some_and(|e| e == "mcap") {
        return log_from_recording(path);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let want = "t_s,x_m,y_m,yaw_rad,steering_cmd_rad,duty_cmd";
    if header.trim() != want {
        bail!("{}:1: the header must be `{want}`", path.display());
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == 6 && v.iter().all(|x| x.is_finite()))
            .with_context(|| {
                format!("{}:{}: six finite numbers expected", path.display(), i + 2)
            })?;
        let s = LogSample {
            t: v[0],
            x: v[1],
            y: v[2],
            yaw: v[3],
            steering_cmd: v[4],
            duty_cmd: v[5],
        };
        if out.last().is_some_and(|p: &LogSample| s.t <= p.t) {
            bail!("{}:{}: time must increase", path.display(), i + 2);
        }
        out.push(s);
    }
    if out.len() < 20 {
        bail!("{}: fewer than 20 samples", path.display());
    }
    Ok(out)
}

/// One experiment's run: what it wrote and how it went.
#[derive(serde::Serialize)]
pub struct RunRecord {
    /// The experiment ([`kind_name`]).
    pub kind: &'static str,
    /// `forward` or `reverse`.
    pub direction: &'static str,
    /// The recording written.
    pub mcap: String,
    /// The log written (what the fit reads).
    pub csv: String,
    /// Rows of the log.
    pub samples: usize,
    /// Each speed or duty level: reached, held, abandoned.
    pub levels: Vec<racecars_ident::experiment::LevelOutcome>,
    /// Plant steps with the car off the track.
    pub off_track_steps: u64,
}

/// Drive the experiment `kind` on `track` in lock-step simulation against the car file `car`
/// with the fake VPU of `sim_config`; writes `base`.mcap (the recording) and `base`.csv.
pub fn simulate_experiment(
    car: &Path,
    sim_config: &Path,
    kind: Kind,
    track: &Path,
    base: &Path,
) -> Result<RunRecord> {
    let mut setup = Scenario::load_with(
        track,
        car,
        "constant_low",
        None,
        Some(sim_config),
        StartAt::Line,
        &Extras::default(),
    )?;
    // Start on the centre line, at rest: the driver follows it.
    setup.sim.start.offset_m = 0.0;
    setup.sim.start.heading_rad = 0.0;
    let driver = ExperimentDriver::new(
        kind,
        &setup.car,
        &setup.track,
        setup.preset.sample_time_s,
        setup.preset.horizon,
        SPEED_LEVELS,
    );
    let max_time = driver.max_duration_s();
    let mcap = base.with_extension("mcap");
    let mut recorder = racecars_vcu_runtime::record::start(
        &mcap,
        &setup,
        &racecars_vcu_runtime::record::SpecArgs {
            command: "simulate",
            model: "identify",
            replan: false,
            constant_speed: None,
        },
        0,
    )?;
    let opts = LoopOptions {
        laps: 10_000,
        max_time,
        estimates: true,
        replan: false,
        grid: None,
        keep_path: false,
        // The experiment's schedule ends the run (the car then coasts).
        brake_at_end: false,
    };
    let levels = std::cell::RefCell::new(Vec::new());
    let r = run_loop(
        &setup,
        Recorded {
            inner: driver,
            levels: &levels,
        },
        &opts,
        None,
        Some(&mut recorder),
        None,
    )?;
    racecars_vcu_runtime::record::finish(recorder, &mcap)?;
    let log = log_from_recording(&mcap)?;
    let csv = base.with_extension("csv");
    write_csv(&csv, &log)?;
    Ok(RunRecord {
        kind: kind_name(kind),
        direction: "",
        mcap: mcap.display().to_string(),
        csv: csv.display().to_string(),
        samples: log.len(),
        levels: levels.into_inner(),
        off_track_steps: r.run.off_track_steps,
    })
}

/// The driver, reporting its levels when the loop drops it.
pub struct Recorded<'a> {
    inner: ExperimentDriver,
    levels: &'a std::cell::RefCell<Vec<racecars_ident::experiment::LevelOutcome>>,
}

impl Drop for Recorded<'_> {
    fn drop(&mut self) {
        *self.levels.borrow_mut() = self.inner.outcomes().to_vec();
    }
}

impl racecars_control::Tracker for Recorded<'_> {
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }
    fn ts(&self) -> f64 {
        self.inner.ts()
    }
    fn prepare(&mut self, r: &[racecars_planner::TrajectoryPoint]) {
        self.inner.prepare(r);
    }
    fn feedback(
        &mut self,
        m: &racecars_control::CarMeasurement,
    ) -> racecars_control::TrackerAnswer {
        self.inner.feedback(m)
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
}

/// The mechanical parameters the force estimates need, from a car file.
pub fn mechanics(car: &CarParams, input_delay_s: f64) -> Mechanics {
    Mechanics {
        mass_kg: car.chassis.mass_kg,
        yaw_inertia_kgm2: car.chassis.yaw_inertia_kgm2,
        lf_m: car.chassis.lf_m,
        lr_m: car.chassis.lr_m,
        steering_rate_radps: car.limits.steering_rate_radps,
        input_delay_s,
    }
}

/// One fitted value under the car file's key.
#[derive(Debug, Clone, serde::Serialize)]
pub struct KeyValue {
    /// `tyres.bf`, ...
    pub key: &'static str,
    /// The value.
    pub value: f64,
    /// 95 % interval half width.
    pub ci95: f64,
    /// With --compare: the true value and the relative error.
    pub truth: Option<f64>,
    /// (value - truth) / truth.
    pub rel_error: Option<f64>,
}

/// Whether an axle's data reached the saturation of its curve, per side.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Saturation {
    /// `front` or `rear`.
    pub axle: &'static str,
    /// Largest positive slip angle in the data, rad.
    pub max_alpha_pos: f64,
    /// Largest negative one (as a magnitude), rad.
    pub max_alpha_neg: f64,
    /// The fitted curve's slope there relative to its slope at 0 (positive side).
    pub slope_pos: f64,
    /// Same, negative side.
    pub slope_neg: f64,
    /// Reached on the positive side (relative slope below 0.25).
    pub saturated_pos: bool,
    /// Reached on the negative side.
    pub saturated_neg: bool,
}

/// What `vcu identify fit` found.
#[derive(Debug, serde::Serialize)]
pub struct FitReport {
    /// Values under the car file's keys.
    pub values: Vec<KeyValue>,
    /// Saturation of each axle's data.
    pub saturation: Vec<Saturation>,
    /// Quasi-steady samples of the lateral fits.
    pub lateral_samples: usize,
    /// Samples of the drivetrain fit.
    pub longitudinal_samples: usize,
    /// RMS residuals, N: front, rear, drivetrain.
    pub rms_residual_n: [f64; 3],
    /// The file written.
    pub out: Option<String>,
    /// Warnings (data that did not reach saturation, wide intervals).
    pub warnings: Vec<String>,
}

/// The samples of every log.
pub fn all_forces(logs: &[PathBuf], m: &Mechanics, window: f64) -> Result<Vec<ForceSample>> {
    let mut all = Vec::new();
    for p in logs {
        let log = read_log(p)?;
        all.extend(forces(&log, m, window));
    }
    Ok(all)
}

/// How far into the tyre curve an axle's data reach (the fit is trusted only there).
pub fn saturation(axle: &'static str, data: &[(f64, f64)], f: &Fit) -> Saturation {
    let (b, c) = (f.params[0].value, f.params[1].value);
    let pos = data.iter().map(|d| d.0).fold(0.0, f64::max);
    let neg = data.iter().map(|d| -d.0).fold(0.0, f64::max);
    let (sp, sn) = (
        fit::relative_slope(b, c, pos),
        fit::relative_slope(b, c, neg),
    );
    Saturation {
        axle,
        max_alpha_pos: pos,
        max_alpha_neg: neg,
        slope_pos: sp,
        slope_neg: sn,
        saturated_pos: sp < 0.25,
        saturated_neg: sn < 0.25,
    }
}

/// The tyre and drivetrain fits on the force samples, with 95 % intervals widened by the
/// smoothing window's correlation; writes the fitted car file when asked.
pub fn fit_samples(
    samples: &[ForceSample],
    nominal: &CarParams,
    o: &FitOptions<'_>,
) -> Result<FitReport> {
    let steady: Vec<&ForceSample> = samples.iter().filter(|s| s.steady).collect();
    let front: Vec<(f64, f64)> = steady.iter().map(|s| (s.alpha_f, s.f_fy)).collect();
    let rear: Vec<(f64, f64)> = steady.iter().map(|s| (s.alpha_r, s.f_ry)).collect();
    // Neighbouring samples share a smoothing window: the intervals widen by its sample count.
    let dt = if samples.len() > 1 {
        (samples[samples.len() - 1].t - samples[0].t).abs() / samples.len() as f64
    } else {
        0.01
    };
    let corr = (2.0 * o.window_s / dt.max(1e-4)).max(1.0);
    let ff = fit::pacejka(&front)
        .context("too few quasi-steady samples for the front axle")?
        .with_correlation(corr);
    let fr = fit::pacejka(&rear)
        .context("too few quasi-steady samples for the rear axle")?
        .with_correlation(corr);
    let lon: Vec<&ForceSample> = samples
        .iter()
        .filter(|s| s.vx >= racecars_ident::forces::MIN_SPEED && s.duty_steady)
        .collect();
    let x: Vec<Vec<f64>> = lon
        .iter()
        .map(|s| vec![s.duty, -s.duty * s.vx, -1.0, -s.vx * s.vx])
        .collect();
    let y: Vec<f64> = lon.iter().map(|s| s.f_rx).collect();
    let fl = fit::linear(&x, &y)
        .context("the drivetrain fit is singular: the logs need duty steps and coasts")?
        .with_correlation(corr);
    let truth = o.compare.map(CarParams::from_file).transpose()?;
    let mut values = Vec::new();
    let mut push = |key: &'static str, e: fit::Estimate, t: Option<f64>| {
        values.push(KeyValue {
            key,
            value: e.value,
            ci95: e.ci95,
            truth: t,
            rel_error: t.map(|t| (e.value - t) / t),
        });
    };
    let tt = truth.as_ref().map(|c| c.tyres);
    let td = truth.as_ref().map(|c| c.drivetrain);
    push("tyres.bf", ff.params[0], tt.map(|t| t.front.b));
    push("tyres.cf", ff.params[1], tt.map(|t| t.front.c));
    push("tyres.df", ff.params[2], tt.map(|t| t.front.d));
    push("tyres.br", fr.params[0], tt.map(|t| t.rear.b));
    push("tyres.cr", fr.params[1], tt.map(|t| t.rear.c));
    push("tyres.dr", fr.params[2], tt.map(|t| t.rear.d));
    push("drivetrain.cm1", fl.params[0], td.map(|t| t.cm1));
    push("drivetrain.cm2", fl.params[1], td.map(|t| t.cm2));
    push("drivetrain.cr0", fl.params[2], td.map(|t| t.cr0));
    push("drivetrain.cr2", fl.params[3], td.map(|t| t.cr2));
    let sat = vec![
        saturation("front", &front, &ff),
        saturation("rear", &rear, &fr),
    ];
    let mut warnings = Vec::new();
    for s in &sat {
        for (side, ok, amax) in [
            ("positive", s.saturated_pos, s.max_alpha_pos),
            ("negative", s.saturated_neg, s.max_alpha_neg),
        ] {
            if !ok {
                warnings.push(format!(
                    "the {} axle's data did not reach saturation for {side} slip (up to {:.3} rad): its D is an extrapolation of the curve",
                    s.axle, amax
                ));
            }
        }
    }
    for v in &values {
        if v.value <= 0.0 || v.ci95 > 0.5 * v.value.abs() {
            warnings.push(format!(
                "{} = {:.6} +- {:.6}: not determined by these data",
                v.key, v.value, v.ci95
            ));
        }
    }
    let out_path = match o.out {
        Some(p) => {
            write_car(p, nominal, &values, o.logs)?;
            Some(p.display().to_string())
        }
        None => None,
    };
    Ok(FitReport {
        values,
        saturation: sat,
        lateral_samples: steady.len(),
        longitudinal_samples: lon.len(),
        rms_residual_n: [ff.rms_residual, fr.rms_residual, fl.rms_residual],
        out: out_path,
        warnings,
    })
}

/// The nominal car file with the fitted keys, every key written out; refused when a fitted
/// value is outside what a car file accepts (the file would not load).
pub fn write_car(path: &Path, nominal: &CarParams, v: &[KeyValue], logs: &[PathBuf]) -> Result<()> {
    let g = |k: &str| {
        v.iter()
            .find(|x| x.key == k)
            .map(|x| x.value)
            .unwrap_or(f64::NAN)
    };
    let c = &nominal.chassis;
    let l = &nominal.limits;
    let b = &nominal.body;
    let lo = &nominal.low_speed;
    let text = format!(
        "# Fitted by `vcu identify fit` from {}.\n# Mechanical parameters, limits and body from {}.\n\
         name = \"{}-fitted\"\nsource = \"vcu identify fit\"\n\n[chassis]\nmass_kg = {}\nyaw_inertia_kgm2 = {}\nlf_m = {}\nlr_m = {}\n\n\
         [drivetrain]\nunits = \"newton\"\ncm1 = {}\ncm2 = {}\ncr0 = {}\ncr2 = {}\n\n\
         [tyres]\nbf = {}\ncf = {}\ndf = {}\nbr = {}\ncr = {}\ndr = {}\n\n\
         [kinematic]\nc1 = {}\nc2 = {}\n\n\
         [limits]\nsteering_rad = [{}, {}]\nduty_cycle = [{}, {}]\nsteering_rate_radps = {}\nduty_rate_per_s = {}\n\n\
         [body]\nlength_m = {}\nwidth_m = {}\n\n\
         [low_speed]\nblend_lo_mps = {}\nblend_hi_mps = {}\nrolling_eps_mps = {}\nkinematic_tau_s = {}\n",
        logs.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        nominal.name,
        nominal.name,
        c.mass_kg,
        c.yaw_inertia_kgm2,
        c.lf_m,
        c.lr_m,
        g("drivetrain.cm1"),
        g("drivetrain.cm2"),
        g("drivetrain.cr0"),
        g("drivetrain.cr2"),
        g("tyres.bf"),
        g("tyres.cf"),
        g("tyres.df"),
        g("tyres.br"),
        g("tyres.cr"),
        g("tyres.dr"),
        nominal.kinematic.c1,
        nominal.kinematic.c2,
        l.steering_rad.lo,
        l.steering_rad.hi,
        l.duty_cycle.lo,
        l.duty_cycle.hi,
        l.steering_rate_radps,
        l.duty_rate_per_s,
        b.length_m,
        b.width_m,
        lo.blend_lo_mps,
        lo.blend_hi_mps,
        lo.rolling_eps_mps,
        lo.kinematic_tau_s,
    );
    CarParams::from_toml_str(&text, &path.display().to_string()).with_context(|| {
        "the fitted values do not make a valid car file (see the warnings: data that does not \
         determine them)"
    })?;
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Figure 2.5: the quasi-steady samples, the fitted curve over twice the data's slip range
/// (so that what is extrapolated shows), and with `--compare` the true curve.
pub fn plot_forces(dir: &Path, samples: &[ForceSample], r: &FitReport) -> Result<()> {
    let get = |k: &str| {
        r.values
            .iter()
            .find(|v| v.key == k)
            .map_or(0.0, |v| v.value)
    };
    let truth = |k: &str| r.values.iter().find(|v| v.key == k).and_then(|v| v.truth);
    for (axle, keys) in [
        ("front", ["tyres.bf", "tyres.cf", "tyres.df"]),
        ("rear", ["tyres.br", "tyres.cr", "tyres.dr"]),
    ] {
        let tyre = racecars_model::Pacejka {
            b: get(keys[0]),
            c: get(keys[1]),
            d: get(keys[2]),
        };
        let steady = samples.iter().filter(|s| s.steady).count();
        let step = (steady / 4000).max(1);
        let pts: Vec<(f64, f64)> = samples
            .iter()
            .filter(|s| s.steady)
            .step_by(step)
            .map(|s| {
                if axle == "front" {
                    (s.alpha_f, s.f_fy)
                } else {
                    (s.alpha_r, s.f_ry)
                }
            })
            .collect();
        let amax = 2.0 * pts.iter().map(|p| p.0.abs()).fold(0.05, f64::max);
        let curve = |t: &racecars_model::Pacejka| -> Vec<(f64, f64)> {
            (0..=200)
                .map(|k| {
                    let a = -amax + 2.0 * amax * k as f64 / 200.0;
                    (a, t.force(a))
                })
                .collect()
        };
        let mut series = vec![
            Series::dots(
                "quasi-steady samples",
                pts,
                plotters::style::RGBColor(120, 120, 200),
            ),
            Series::line("fit", curve(&tyre), plotters::style::RGBColor(200, 30, 30)),
        ];
        if let (Some(b), Some(c), Some(d)) = (truth(keys[0]), truth(keys[1]), truth(keys[2])) {
            let t = racecars_model::Pacejka { b, c, d };
            series.push(Series::line(
                "true (--compare)",
                curve(&t),
                plotters::style::RGBColor(30, 150, 30),
            ));
        }
        save(
            dir,
            &format!("identify_{axle}"),
            &Chart {
                title: &format!(
                    "{axle} axle: stationary force and fitted magic formula (Figure 2.5)"
                ),
                x_label: "slip angle [rad]",
                y_label: "lateral force [N]",
                series,
                equal: false,
            },
        )?;
    }
    Ok(())
}

/// What `vcu identify validate` found.
#[derive(Debug, serde::Serialize)]
pub struct ValidateReport {
    /// 1 s open-loop windows compared.
    pub windows: usize,
    /// RMS position error at the end of a window, m.
    pub position_rms_m: f64,
    /// RMS speed error over the windows' samples, m/s.
    pub speed_rms_mps: f64,
    /// Largest position error at a window's end, m.
    pub position_max_m: f64,
    /// With --true-car: the same RMS with the true car's model, the floor the pose noise and
    /// the windows' start states leave, m.
    pub position_rms_true_m: Option<f64>,
    /// With --true-car: the mean lap (after the first) with the controller knowing the
    /// fitted car, the simulated car the true one, s.
    pub lap_fitted_s: Option<f64>,
    /// The same with the controller knowing the true car, s.
    pub lap_true_s: Option<f64>,
    /// (fitted - true) / true.
    pub lap_rel_diff: Option<f64>,
    /// Plant steps off the track with the fitted car known.
    pub off_track_steps_fitted: Option<u64>,
}

/// The car file's model open loop against logged runs: 1 s windows every 0.5 s from the
/// logged state with the logged commands; (windows, position RMS at the window's end, speed
/// RMS over the windows, largest position error), m and m/s.
pub fn open_loop(
    car: &CarParams,
    logs: &[PathBuf],
    window_s: f64,
) -> Result<(usize, f64, f64, f64)> {
    let model = DynamicModel::new(car);
    let m = mechanics(car, 0.0);
    let (mut sq_end, mut n_end, mut sq_v, mut n_v, mut max_end) =
        (0.0, 0usize, 0.0, 0usize, 0.0f64);
    for p in logs {
        let log = read_log(p)?;
        let f = forces(&log, &m, window_s);
        let (mut i, window) = (0usize, 1.0);
        while i < f.len() {
            let s0 = f[i];
            if s0.vx < racecars_ident::forces::MIN_SPEED {
                i += 1;
                continue;
            }
            let start = log.partition_point(|l| l.t < s0.t);
            let Some(l0) = log.get(start) else { break };
            let mut x = DynamicState::from([l0.x, l0.y, l0.yaw, s0.vx, s0.vy, s0.omega]);
            let mut k = i;
            let mut last_pos_err = 0.0;
            while k + 1 < f.len() && f[k + 1].t - s0.t <= window {
                let h = f[k + 1].t - f[k].t;
                let u = DynamicInput::new(f[k].steering, f[k].duty);
                let nsub = (h / 0.002).ceil().max(1.0) as usize;
                for _ in 0..nsub {
                    x = rk4_step(&model, &x, &u, h / nsub as f64);
                }
                k += 1;
                let lk = &log[log.partition_point(|l| l.t < f[k].t).min(log.len() - 1)];
                last_pos_err = (x[0] - lk.x).hypot(x[1] - lk.y);
                sq_v += (x[3].hypot(x[4]) - f[k].vx.hypot(f[k].vy)).powi(2);
                n_v += 1;
            }
            if k > i {
                sq_end += last_pos_err * last_pos_err;
                max_end = max_end.max(last_pos_err);
                n_end += 1;
            }
            // The next window half a second later.
            let next = f.partition_point(|s| s.t < s0.t + 0.5 * window);
            i = next.max(i + 1);
        }
    }
    if n_end == 0 {
        bail!("no window of the held-out logs has the car moving");
    }
    Ok((
        n_end,
        (sq_end / n_end as f64).sqrt(),
        (sq_v / n_v.max(1) as f64).sqrt(),
        max_end,
    ))
}

/// The mean flying lap (laps after the first) and the steps off the track at `race` on `track`
/// with the controller knowing the car file `known` while the simulated car is `truth`.
pub fn mismatch_lap(
    track: &Path,
    known: &Path,
    truth: &CarParams,
    laps: u32,
) -> Result<(f64, u64)> {
    let mut setup = Scenario::load(track, known, "race", None, None, StartAt::Line)?;
    setup.plant_car = Some(truth.clone());
    let tracker = racecars_control::NmpcTracker::new(racecars_nmpc::SlipNmpc::new(
        &setup.car,
        &setup.preset,
    )?);
    let r = run_loop(
        &setup,
        tracker,
        &LoopOptions {
            laps,
            max_time: 60.0 * f64::from(laps),
            estimates: false,
            replan: false,
            grid: None,
            keep_path: false,
            brake_at_end: false,
        },
        None,
        None,
        None,
    )?;
    let laps: Vec<f64> = r.run.laps.iter().skip(1).map(|l| l.time_s).collect();
    if laps.is_empty() {
        bail!("{}: fewer than two laps completed", known.display());
    }
    Ok((
        laps.iter().sum::<f64>() / laps.len() as f64,
        r.run.off_track_steps,
    ))
}
