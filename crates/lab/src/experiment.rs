//! The work of `vcu experiment`: the thesis's chapter-4 cases in lock-step simulation.
//!
//! `vcu experiment --all [--json] [--out DIR]` gives the thesis's chapter-4 evidence from one
//! command. Each case of SEED_NOTES' table (the presets `optimal_low` ... `best_lap`), the
//! no-slip (4-state) baseline at its best and `race`, in lock-step simulation on
//! `configs/tracks/thesis.csv` with the thesis car, printed beside the thesis's simulation
//! figures. Nothing is tuned per case: each preset is the thesis's weights as shipped.
//!
//! How each case is driven and measured (the choices a reader needs to compare):
//! - two laps from rest on the planned line at the start; the figures are those of the second
//!   (flying) lap, which the thesis's laps (started at speed) are closer to;
//! - `err_mean_m`: the thesis's E_rr, the mean distance between the planned and the driven
//!   position at each step, over the lap;
//! - `path_dev_mean_m` / `path_dev_max_m`: the distance of each driven (true) position from the
//!   planned *path* (the global plan's polyline, wherever along it), mean and max over the lap:
//!   unlike E_rr it does not count being early or late on the plan;
//! - `plan_lap_time_s`: the planner's own minimum-time estimate on its path (the speed profile
//!   at the car's limit), against which `lap_time_s` is the driven figure;
//! - `max_ay_mps2`: the largest |a_y| over the lap, a_y = dv_y/dt + v_x r from the true state;
//!   P = max |a_y| / g (eq 4.2);
//! - rows: `ideal` (the controller gets the true state), `vpu` (the fake VPU with the noise and
//!   latency that `vpu eval` measures, configs/sim/vpu_measured.toml) and `sim2real` (the true
//!   state; the simulated car's motor gain C_m1 15 % lower and its tyres' peak forces D 10 %
//!   lower, the controller unchanged: the battery and dust of section 4.5);
//! - the 4-state baseline "at its best": the highest constant speed (0.1 m/s steps from
//!   0.6 m/s, capped where the tyres cannot hold it) at which the no-slip NMPC (the
//!   `constant_mid` weights, N = 40) drives both laps with no step off the track; the same
//!   search with the lateral-slip NMPC is the row it is compared with.

use crate::lockstep::{Extras, LoopOptions, LoopResult, Scenario, StartAt, run_loop};
use anyhow::{Context, Result, bail};
use racecars_control::NmpcTracker;
use racecars_model::CarParams;
use racecars_nmpc::{KinematicNmpc, SlipNmpc};
use std::path::{Path, PathBuf};

/// Where the cases run and what they write.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The track.
    pub track: PathBuf,
    /// The car.
    pub car: PathBuf,
    /// The fake VPU's settings for the `vpu` rows.
    pub vpu_sim_config: PathBuf,
    /// Each case's recording and plots into DIR/<case>/, the solver-time-vs-N plot into DIR.
    pub out: Option<PathBuf>,
    /// Font for the plots.
    pub font: PathBuf,
}

/// The thesis's simulation figures of a case (SEED_NOTES' table), and its experiment's.
struct Thesis {
    n: usize,
    err_m: Option<f64>,
    lap_s: Option<f64>,
    exp_err_m: Option<f64>,
    exp_lap_s: Option<f64>,
}

const CASES: [(&str, Thesis); 7] = [
    (
        "optimal_low",
        Thesis {
            n: 20,
            err_m: Some(0.029),
            lap_s: Some(15.890),
            exp_err_m: Some(0.079),
            exp_lap_s: Some(18.921),
        },
    ),
    (
        "optimal_mid",
        Thesis {
            n: 20,
            err_m: Some(0.031),
            lap_s: Some(5.917),
            exp_err_m: Some(0.103),
            exp_lap_s: Some(7.998),
        },
    ),
    (
        "constant_short",
        Thesis {
            n: 20,
            err_m: Some(0.124),
            lap_s: Some(7.837),
            exp_err_m: None,
            exp_lap_s: None,
        },
    ),
    (
        "constant_low",
        Thesis {
            n: 40,
            err_m: Some(0.0127),
            lap_s: Some(15.861),
            exp_err_m: Some(0.030),
            exp_lap_s: Some(17.200),
        },
    ),
    (
        "constant_mid",
        Thesis {
            n: 40,
            err_m: Some(0.041),
            lap_s: Some(8.038),
            exp_err_m: Some(0.090),
            exp_lap_s: Some(8.666),
        },
    ),
    (
        "constant_high",
        Thesis {
            n: 40,
            err_m: Some(0.094),
            lap_s: Some(5.361),
            exp_err_m: Some(0.104),
            exp_lap_s: Some(5.965),
        },
    ),
    (
        "best_lap",
        Thesis {
            n: 40,
            err_m: None,
            lap_s: None,
            exp_err_m: Some(0.104),
            exp_lap_s: Some(5.800),
        },
    ),
];

/// One row of the table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaseReport {
    /// Case name (`constant_mid`, `kinematic_best`, `race`, ...).
    pub name: String,
    /// `ideal`, `vpu` or `sim2real`.
    pub variant: &'static str,
    /// Tracker model.
    pub model: &'static str,
    /// Horizon N.
    pub n: usize,
    /// The constant speed driven (the best-speed searches), m/s.
    pub speed_mps: Option<f64>,
    /// Flying-lap time, s (none: the second lap was not completed).
    pub lap_time_s: Option<f64>,
    /// E_rr (thesis), mean over the lap, m.
    pub err_mean_m: Option<f64>,
    /// Mean distance of the driven path from the planned path, m.
    pub path_dev_mean_m: Option<f64>,
    /// Max distance of the driven path from the planned path, m.
    pub path_dev_max_m: Option<f64>,
    /// The planner's minimum-time estimate on its path, s.
    pub plan_lap_time_s: f64,
    /// The plan's own profile lap time, s.
    pub profile_lap_time_s: f64,
    /// Largest |a_y| over the lap, m/s^2.
    pub max_ay_mps2: Option<f64>,
    /// P = max |a_y| / g.
    pub p: Option<f64>,
    /// Steps with a corner of the car off the track (both laps, true state).
    pub off_track_steps: u64,
    /// Thesis: simulated E_rr, m.
    pub thesis_err_m: Option<f64>,
    /// Thesis: simulated lap time, s.
    pub thesis_lap_time_s: Option<f64>,
    /// Thesis: experiment E_rr, m.
    pub thesis_exp_err_m: Option<f64>,
    /// Thesis: experiment lap time, s.
    pub thesis_exp_lap_time_s: Option<f64>,
}

/// The thesis's claims, checked.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Finding {
    /// What the thesis found.
    pub claim: String,
    /// Whether this run shows it.
    pub holds: bool,
    /// The figures behind it.
    pub detail: String,
}

/// The whole report.
#[derive(Debug, serde::Serialize)]
pub struct ExperimentReport {
    /// Track file.
    pub track: String,
    /// Car file.
    pub car: String,
    /// Rows.
    pub cases: Vec<CaseReport>,
    /// The thesis's findings, checked.
    pub findings: Vec<Finding>,
    /// Wall time, s.
    pub wall_time_s: f64,
}

#[derive(Clone, Copy, PartialEq)]
enum Variant {
    Ideal,
    Vpu,
    Sim2Real,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Variant::Ideal => "ideal",
            Variant::Vpu => "vpu",
            Variant::Sim2Real => "sim2real",
        }
    }
}

/// One run to make.
#[derive(Clone)]
struct Job {
    name: String,
    preset: String,
    variant: Variant,
    kinematic: bool,
    speed: Option<f64>,
    record: Option<PathBuf>,
}

/// Distance from `p` to the closed polyline `line`.
fn distance_to_path(line: &[(f64, f64)], p: (f64, f64)) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..line.len() {
        let (a, b) = (line[i], line[(i + 1) % line.len()]);
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let l2 = dx * dx + dy * dy;
        let t = if l2 > 0.0 {
            (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        best = best.min((p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy));
    }
    best
}

fn run_job(args: &Settings, job: &Job) -> Result<CaseReport> {
    let sim = (job.variant == Variant::Vpu).then_some(args.vpu_sim_config.as_path());
    let mut setup = Scenario::load_with(
        &args.track,
        &args.car,
        &job.preset,
        None,
        sim,
        StartAt::Line,
        &Extras {
            constant_speed: job.speed,
            ..Extras::default()
        },
    )
    .with_context(|| format!("case {}", job.name))?;
    if job.variant == Variant::Sim2Real {
        let mut plant: CarParams = setup.car.clone();
        plant.drivetrain.cm1 *= 0.85;
        plant.tyres.front.d *= 0.9;
        plant.tyres.rear.d *= 0.9;
        setup.plant_car = Some(plant);
    }
    let opts = LoopOptions {
        laps: 2,
        max_time: 90.0,
        estimates: job.variant == Variant::Vpu,
        replan: false,
        grid: None,
        keep_path: true,
        // Figures of the laps alone: the run ends on the last lap's step.
        brake_at_end: false,
    };
    let mut recorder = match &job.record {
        Some(p) => {
            if let Some(d) = p.parent() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            Some(racecars_vcu_runtime::record::start(
                p,
                &setup,
                &racecars_vcu_runtime::record::SpecArgs {
                    command: "simulate",
                    model: if job.kinematic { "kinematic" } else { "slip" },
                    replan: false,
                    constant_speed: job.speed,
                },
                0,
            )?)
        }
        None => None,
    };
    let r: LoopResult = if job.kinematic {
        let t = NmpcTracker::new(KinematicNmpc::new(&setup.car, &setup.preset)?);
        run_loop(&setup, t, &opts, None, recorder.as_mut(), None)?
    } else {
        let t = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
        run_loop(&setup, t, &opts, None, recorder.as_mut(), None)?
    };
    if let (Some(rec), Some(p)) = (recorder, &job.record) {
        racecars_vcu_runtime::record::finish(rec, p)?;
    }
    let lap = r.run.laps.get(1);
    // The flying lap's steps: after the first lap's time.
    let first = r.run.laps.first().map_or(f64::INFINITY, |l| l.time_s);
    let line: Vec<(f64, f64)> = setup.plan.points.iter().map(|p| (p.x, p.y)).collect();
    let start_t = r
        .path
        .first()
        .map_or(0.0, |p| p.0[0] - setup.preset.sample_time_s);
    let flying: Vec<&[f64; 7]> = r
        .path
        .iter()
        .map(|(p, _)| p)
        .filter(|p| {
            lap.is_some()
                && p[0] - start_t > first
                && p[0] - start_t <= first + lap.map_or(0.0, |l| l.time_s)
        })
        .collect();
    let dev: Vec<f64> = flying
        .iter()
        .map(|p| distance_to_path(&line, (p[1], p[2])))
        .collect();
    let mut ay_max: Option<f64> = None;
    for w in flying.windows(2) {
        let dt = w[1][0] - w[0][0];
        if dt > 0.0 {
            let ay = ((w[1][5] - w[0][5]) / dt + w[1][4] * w[1][6]).abs();
            ay_max = Some(ay_max.map_or(ay, |m| m.max(ay)));
        }
    }
    let thesis = CASES.iter().find(|(n, _)| *n == job.name).map(|(_, t)| t);
    let n = setup.preset.horizon;
    if let Some(t) = thesis {
        anyhow::ensure!(
            t.n == n,
            "preset {}: N = {n}, the thesis's case has N = {}",
            job.preset,
            t.n
        );
    }
    Ok(CaseReport {
        name: job.name.clone(),
        variant: job.variant.name(),
        model: if job.kinematic { "kinematic" } else { "slip" },
        n,
        speed_mps: job.speed,
        lap_time_s: lap.map(|l| l.time_s),
        err_mean_m: lap.map(|l| l.err_mean_m),
        path_dev_mean_m: (!dev.is_empty()).then(|| dev.iter().sum::<f64>() / dev.len() as f64),
        path_dev_max_m: dev.iter().copied().reduce(f64::max),
        plan_lap_time_s: setup.plan.limit_time,
        profile_lap_time_s: setup.plan.profile_time,
        max_ay_mps2: ay_max,
        p: ay_max.map(|a| a / 9.81),
        off_track_steps: r.run.off_track_steps,
        thesis_err_m: thesis.and_then(|t| t.err_m),
        thesis_lap_time_s: thesis.and_then(|t| t.lap_s),
        thesis_exp_err_m: thesis.and_then(|t| t.exp_err_m),
        thesis_exp_lap_time_s: thesis.and_then(|t| t.exp_lap_s),
    })
}

/// Run jobs on both cores, in order.
fn run_all(args: &Settings, jobs: &[Job]) -> Result<Vec<CaseReport>> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(4);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<CaseReport>>>> =
        jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let r = run_job(args, job);
                    *results[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
                }
            });
        }
    });
    results
        .into_iter()
        .map(|m| {
            m.into_inner()
                .unwrap_or_else(|p| p.into_inner())
                .context("a case did not run")?
        })
        .collect()
}

/// The highest clean constant speed of a model: 0.1 m/s steps from 0.6 m/s.
fn best_speed(args: &Settings, kinematic: bool) -> Result<Option<CaseReport>> {
    let mut best = None;
    // Two speeds at a time, one per core; stop at the first pair with a failure.
    let mut v = 0.6;
    while v < 3.0 {
        let jobs: Vec<Job> = [v, v + 0.1]
            .iter()
            .map(|&sp| Job {
                name: if kinematic {
                    "kinematic_best"
                } else {
                    "slip_best"
                }
                .into(),
                preset: "constant_mid".into(),
                variant: Variant::Ideal,
                kinematic,
                speed: Some((sp * 10.0_f64).round() / 10.0),
                record: None,
            })
            .collect();
        let rs = run_all(args, &jobs)?;
        let mut failed = false;
        for r in rs {
            if r.off_track_steps == 0 && r.lap_time_s.is_some() && !failed {
                best = Some(r);
            } else {
                failed = true;
            }
        }
        if failed {
            break;
        }
        v += 0.2;
    }
    Ok(best)
}

fn findings(cases: &[CaseReport]) -> Vec<Finding> {
    let get = |n: &str, v: &str| cases.iter().find(|c| c.name == n && c.variant == v);
    let mut f = Vec::new();
    if let (Some(a), Some(b)) = (get("constant_mid", "ideal"), get("constant_short", "ideal")) {
        let (ea, eb) = (
            a.err_mean_m.unwrap_or(f64::INFINITY),
            b.err_mean_m.unwrap_or(f64::INFINITY),
        );
        f.push(Finding {
            claim: "N = 40 tracks better than N = 20 at constant speed (1.0 m/s: constant_mid vs constant_short)".into(),
            holds: ea < eb,
            detail: format!("E_rr {} cm (N = 40) vs {} cm (N = 20); path deviation {} vs {} cm", cm(a.err_mean_m), cm(b.err_mean_m), cm(a.path_dev_mean_m), cm(b.path_dev_mean_m)),
        });
    }
    if let (Some(s), Some(k)) = (get("slip_best", "ideal"), get("kinematic_best", "ideal")) {
        let (ts, tk) = (
            s.lap_time_s.unwrap_or(f64::INFINITY),
            k.lap_time_s.unwrap_or(f64::INFINITY),
        );
        let race = get("race", "ideal")
            .filter(|r| r.off_track_steps == 0)
            .and_then(|r| r.lap_time_s);
        let best_slip = race.map_or(ts, |r| r.min(ts));
        let gain = tk / best_slip - 1.0;
        f.push(Finding {
            claim: "the lateral-slip NMPC is >= 25 % faster than the 4-state one at its limit".into(),
            holds: gain >= 0.25,
            detail: format!(
                "4-state best clean lap {} s at {} m/s; lateral-slip best clean lap {:.3} s ({} s at {} m/s constant{}): {:+.0} %",
                sec(k.lap_time_s),
                k.speed_mps.map_or("-".into(), |v| format!("{v:.1}")),
                best_slip,
                sec(s.lap_time_s),
                s.speed_mps.map_or("-".into(), |v| format!("{v:.1}")),
                race.map_or(String::new(), |r| format!(", race {r:.3} s")),
                gain * 100.0
            ),
        });
    }
    f
}

/// Run the cases (`all`, or those named in `cases`) and compare them with the thesis.
pub fn experiment(args: &Settings, all: bool, cases: &[String]) -> Result<ExperimentReport> {
    if !all && cases.is_empty() {
        bail!(
            "vcu experiment: pass --all (every case of the thesis's table) or --cases A,B (see --help)"
        );
    }
    let known: Vec<&str> = CASES
        .iter()
        .map(|(n, _)| *n)
        .chain(["race", "kinematic_best", "slip_best"])
        .collect();
    if let Some(bad) = cases.iter().find(|c| !known.contains(&c.as_str())) {
        bail!(
            "--cases: unknown case {bad:?}; the cases are {}",
            known.join(", ")
        );
    }
    let wanted = |name: &str| all || cases.iter().any(|c| c == name);
    let wall = std::time::Instant::now();
    let rec_path = |name: &str, v: Variant| -> Option<PathBuf> {
        args.out
            .as_ref()
            .map(|d| d.join(format!("{name}_{}", v.name())).join("run.mcap"))
    };
    if args.out.is_some() {
        crate::charts::register_font(&args.font)?;
    }
    let mut jobs = Vec::new();
    for v in [Variant::Ideal, Variant::Vpu, Variant::Sim2Real] {
        for name in CASES
            .iter()
            .map(|(n, _)| *n)
            .chain(std::iter::once("race"))
            .filter(|n| wanted(n))
        {
            jobs.push(Job {
                name: name.into(),
                preset: name.into(),
                variant: v,
                kinematic: false,
                speed: None,
                record: rec_path(name, v),
            });
        }
    }
    let mut cases = run_all(args, &jobs)?;
    for kinematic in [true, false] {
        if !wanted(if kinematic {
            "kinematic_best"
        } else {
            "slip_best"
        }) {
            continue;
        }
        match best_speed(args, kinematic)? {
            Some(r) => cases.push(r),
            None => eprintln!(
                "vcu experiment: the {} NMPC laps at no speed from 0.6 m/s without a step off",
                if kinematic { "4-state" } else { "lateral-slip" }
            ),
        }
    }
    if let Some(d) = &args.out {
        for job in &jobs {
            if let Some(p) = &job.record {
                let rec = racecars_telemetry::Recording::read_topics(p, |t| {
                    t != racecars_telemetry::TOPIC_SCENE
                })?;
                let dir = p.parent().unwrap_or(Path::new("."));
                crate::charts::vcu_plots(&rec, dir)
                    .with_context(|| format!("plots of {}", p.display()))?;
            }
        }
        solver_vs_n(d, &jobs)?;
    }
    let report = ExperimentReport {
        track: args.track.display().to_string(),
        car: args.car.display().to_string(),
        findings: findings(&cases),
        cases,
        wall_time_s: wall.elapsed().as_secs_f64(),
    };
    Ok(report)
}

/// A length in m as cm with 2 decimals, `-` for none.
pub fn cm(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{:.2}", v * 100.0))
}

/// A time in s with 3 decimals, `-` for none.
pub fn sec(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.3}"))
}

/// Solver time (prepare + feedback) against N over the ideal runs (Table 4.1).
fn solver_vs_n(dir: &Path, jobs: &[Job]) -> Result<()> {
    use crate::charts::{Chart, Series, save};
    let mut med = Vec::new();
    let mut p99 = Vec::new();
    for job in jobs.iter().filter(|j| j.variant == Variant::Ideal) {
        let Some(p) = &job.record else { continue };
        let rec = racecars_telemetry::Recording::read_topics(p, |t| {
            t != racecars_telemetry::TOPIC_SCENE
        })?;
        let steps: Vec<racecars_telemetry::VcuStep> = rec.parse(racecars_telemetry::TOPIC_STEP)?;
        let n = steps
            .first()
            .map_or(0, |s| s.reference.len().saturating_sub(1)) as f64;
        let mut t: Vec<f64> = steps
            .iter()
            .map(|s| s.phases_ms.prepare + s.phases_ms.feedback)
            .collect();
        t.sort_by(f64::total_cmp);
        if t.is_empty() {
            continue;
        }
        med.push((n, t[t.len() / 2]));
        p99.push((n, t[((t.len() - 1) as f64 * 0.99) as usize]));
    }
    save(
        dir,
        "solver_time_vs_n",
        &Chart {
            title: "NMPC time (prepare + feedback) against N over the thesis cases (N = 20, 40; vcu bench nmpc: 20..50)",
            x_label: "N [stages]",
            y_label: "time [ms]",
            series: vec![
                Series::dots("median", med, plotters::style::BLUE),
                Series::dots("p99", p99, plotters::style::RED),
            ],
            equal: false,
        },
    )?;
    Ok(())
}
