//! `vcu race`: a race of several cars in one process, in lock-step: the simulator's world
//! with N controlled cars, a VCU controller per car (planner at the car's pace, NMPC, the
//! avoidance of every other car as a moving obstacle), and the simulator's race director
//! (grid, lights, laps, finishing order, contacts and penalties, overtakes). Each car's
//! controller sees only its own fake-VPU estimate (its car and the others in its obstacles),
//! as `vcu run --car-id K` does over UDP; `scripts/race` runs the same race as separate
//! processes.
//!
//! The paces: `--paces` in grid order (car 0 on pole), default evenly from 0.7 (pole) to 1.0
//! (last place): the slow-to-fast grid, so the fast cars must overtake. A car's pace scales
//! its plan's speed everywhere (`vcu run --pace`).
//!
//! Per-car step time: the controller's CPU time per step (median and p99 per car), and the
//! wall time of a whole lock-step round (all N controllers and the plant) per car, to show
//! how the cost grows with N.
//!
//! When the race is over (every car finished or timed out, or `--max-time`), every car brakes
//! to a standstill along its line (the controller's finish mode, as `vcu run` ends), all at
//! once; `braking` in the report has each car's braking (off-track steps judged on the truth).

use anyhow::{Context, Result, bail};
use racecars_control::{
    BrakingEnd, CarMeasurement, FinishPhase, Histogram, NmpcTracker, Percentiles, StepOutcome,
    Tracker,
};
use racecars_lab::lockstep::{Extras, Scenario, StartAt};
use racecars_nmpc::SlipNmpc;
use racecars_protocol::{Command, ObstacleList, Timestamp};
use racecars_simulator::{RaceDirector, RaceResult, SimConfig, World};
use racecars_vcu_runtime::{Driver, StateInput};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `vcu race`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cars (ids 0 to N - 1 in grid order, 0 on pole).
    #[arg(long, default_value_t = 3)]
    pub cars: usize,
    /// Laps of the race.
    #[arg(long, default_value_t = 10)]
    pub laps: u32,
    /// Track file.
    #[arg(long, default_value = "configs/tracks/default.csv")]
    pub track: PathBuf,
    /// Car file (every car).
    #[arg(long, default_value = "configs/cars/orca.toml")]
    pub car: PathBuf,
    /// Controller preset.
    #[arg(long, default_value = "race")]
    pub preset: String,
    /// Each car's pace in grid order, in (0, 1] (default: 0.7 on pole to 1.0 last, evenly).
    #[arg(long, value_delimiter = ',')]
    pub paces: Vec<f64>,
    /// Avoidance settings of every car (the race's: configs/avoid/default.toml with
    /// `yield_to_faster`).
    #[arg(long, default_value = "configs/race/avoid.toml")]
    pub avoid_config: PathBuf,
    /// Simulator settings (the grid and the race rules are its `[race]`).
    #[arg(long, default_value = "configs/race/sim.toml")]
    pub sim_config: PathBuf,
    /// The state each controller gets: the EKF fusing its car's estimates with its commands
    /// (as `vcu run` does by default), or the estimate as it is.
    #[arg(long, value_enum, default_value = "ekf")]
    pub estimator: racecars_vcu_runtime::config::EstimatorKind,
    /// Give up after this much simulation time, s (default: 30 s a lap).
    #[arg(long)]
    pub max_time: Option<f64>,
    /// Write a CSV of every car's true state per step here (t_s, car, x_m, y_m, yaw_rad,
    /// vx_mps, s_m, offset_m, off_track, avoid_active), for `scripts/race`'s plot.
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Print the report as JSON on stdout (nothing else goes there).
    #[arg(long)]
    pub json: bool,
}

/// The report of `vcu race`.
#[derive(Debug, serde::Serialize)]
pub struct RaceReport {
    /// The race director's result (`cars` in finishing order).
    #[serde(flatten)]
    pub race: RaceResult,
    /// Each car's pace, by id.
    pub paces: Vec<f64>,
    /// Controller CPU time per step, ms, by car id.
    pub step_ms: Vec<Percentiles>,
    /// Wall time of a lock-step round (every controller and the plant) divided by the number
    /// of cars, ms.
    pub round_ms_per_car: Percentiles,
    /// Each car's braking to a standstill after the race, by car id (none: it never drove).
    pub braking: Vec<Option<CarBraking>>,
    /// Simulation time at the end, s.
    pub sim_time_s: f64,
    /// Wall time, s.
    pub wall_time_s: f64,
}

/// One car's braking to a standstill after the race.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct CarBraking {
    /// Its true speed when the race was over, m/s.
    pub start_speed_mps: f64,
    /// From the end of the race to its last braking step, s.
    pub time_s: f64,
    /// Steps with its body over a border while braking (the truth).
    pub off_track_steps: u64,
    /// Contacts with other cars that began while it braked.
    pub contacts: u64,
    /// How it ended (`stopped`; `overdue`: its controller's time bound passed, D = 0; `cut`:
    /// the braking's own bound in this loop).
    pub end: BrakingEnd,
}

/// The default paces: 0.7 on pole to 1.0 last, evenly (one car: 1.0).
pub fn default_paces(n: usize) -> Vec<f64> {
    if n == 1 {
        return vec![1.0];
    }
    (0..n)
        .map(|k| 0.7 + 0.3 * k as f64 / (n - 1) as f64)
        .collect()
}

/// One control step of car `k` at `t` on its freshest estimate, its command sent to the world;
/// none before its first estimate.
fn step_car(
    r: &mut Racer,
    k: usize,
    world: &mut World,
    track: &racecars_track::Track,
    t: f64,
) -> Option<StepOutcome> {
    let truth = world.car_state(k);
    while let Some(e) = world.pop_estimate_of(k) {
        r.driver
            .filter_mut()
            .on_estimate(&e, e.capture_time.as_secs_f64());
        let m = racecars_control::state_from_estimate(&e, truth.steering, truth.duty_cycle);
        r.last = Some((m, e.obstacles));
    }
    let (m, list) = r.last.as_ref()?;
    r.driver.obstacles_from_list(list);
    let input = StateInput::Estimated {
        measured: m,
        latency_s: 0.0,
    };
    let (_, o) = r.driver.drive(t, input, track);
    r.cpu
        .record(o.answer.cpu_s + o.avoid.avoid_s + o.avoid.plan_s);
    r.seq += 1;
    r.driver
        .on_command(t, o.answer.steering, o.answer.duty_cycle);
    world.command_car(
        k,
        &Command {
            seq: r.seq,
            steering: o.answer.steering,
            duty_cycle: o.answer.duty_cycle,
            estimate_seq: r.seq,
            issue_time: Timestamp::from_secs_f64(t),
        },
    );
    Some(o)
}

struct Racer {
    setup: Scenario,
    /// The control step every way of driving runs.
    driver: Driver<NmpcTracker<racecars_nmpc::SlipModel, 8>>,
    last: Option<(CarMeasurement, ObstacleList)>,
    cpu: Histogram,
    seq: u64,
}

/// Run `vcu race`.
pub fn run(args: &Args, out: &mut dyn Write) -> Result<()> {
    // The director's events (lights, laps, overtakes, contacts) on stderr.
    super::init_tracing();
    let report = race(args)?;
    if args.json {
        return super::print_json(out, &report);
    }
    print_report(&report, out)
}

/// The race of `args`.
pub fn race(args: &Args) -> Result<RaceReport> {
    let n = args.cars;
    if !(1..=racecars_protocol::MAX_CARS).contains(&n) {
        bail!(
            "--cars must be in [1, {}], got {n}",
            racecars_protocol::MAX_CARS
        );
    }
    if args.laps == 0 {
        bail!("--laps must be at least 1");
    }
    let paces = if args.paces.is_empty() {
        default_paces(n)
    } else {
        args.paces.clone()
    };
    if paces.len() != n {
        bail!("--paces has {} values for {n} cars", paces.len());
    }
    let sim = SimConfig::from_file(&args.sim_config)?;
    let mut racers = Vec::with_capacity(n);
    for &pace in &paces {
        let mut setup = Scenario::load_with(
            &args.track,
            &args.car,
            &args.preset,
            None,
            None,
            StartAt::Config,
            &Extras {
                always: true,
                pace: Some(pace),
                avoid_config: Some(args.avoid_config.clone()),
                ..Extras::default()
            },
        )
        .with_context(|| format!("the car at pace {pace}"))?;
        setup.sim = sim.clone();
        if args.estimator == racecars_vcu_runtime::config::EstimatorKind::Ekf {
            setup.estimator = Some(racecars_estimation::EkfConfig::default());
        }
        let tracker = NmpcTracker::new(SlipNmpc::new(&setup.car, &setup.preset)?);
        let ctl = setup.controller(tracker, false)?;
        let filter = racecars_vcu_runtime::estimator::StateFilter::new(&setup.car, setup.estimator);
        racers.push(Racer {
            driver: Driver::new(ctl, filter, &setup.car),
            setup,
            last: None,
            cpu: Histogram::new(),
            seq: 0,
        });
    }
    let cars: Vec<_> = racers.iter().map(|r| r.setup.car.clone()).collect();
    let track = racers[0].setup.track.clone();
    let mut world = World::with_cars(&cars, track.clone(), &sim, None)?;
    let mut director = RaceDirector::new(&sim.race, args.laps, &mut world);
    let ts = racers[0].driver.controller().tracker().ts();
    let max_time = args.max_time.unwrap_or(30.0 * f64::from(args.laps) + 10.0);
    let mut trace = match &args.trace {
        Some(p) => {
            let mut w = std::io::BufWriter::new(
                std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
            );
            writeln!(
                w,
                "t_s,car,x_m,y_m,yaw_rad,vx_mps,s_m,offset_m,off_track,avoid_active"
            )?;
            Some(w)
        }
        None => None,
    };
    let mut round = Histogram::new();
    let wall = std::time::Instant::now();
    let mut active = vec![false; n];
    while !director.is_finished() && world.time() < max_time {
        let t = world.time();
        let round_start = std::time::Instant::now();
        // Before the lights the controllers do not run (they start afresh at the lights, as a
        // VCU that gets no estimates until then does in `scripts/race`): D = 0.
        let racing = director.phase() == racecars_simulator::race::Phase::Racing;
        for (k, r) in racers.iter_mut().enumerate() {
            if !racing {
                while world.pop_estimate_of(k).is_some() {}
                world.command_car(
                    k,
                    &Command {
                        seq: 0,
                        steering: 0.0,
                        duty_cycle: 0.0,
                        estimate_seq: 0,
                        issue_time: Timestamp::from_secs_f64(t),
                    },
                );
                director.on_command(k);
                continue;
            }
            let Some(o) = step_car(r, k, &mut world, &track, t) else {
                continue;
            };
            active[k] = o.avoid.active;
            director.on_command(k);
        }
        let dt = world.dt();
        while world.time() + 0.5 * dt <= t + ts && !director.is_finished() {
            world.step();
            director.update(&mut world);
        }
        round.record(round_start.elapsed().as_secs_f64() / n as f64);
        for e in director.take_events() {
            tracing::info!("{e}");
        }
        if let Some(w) = &mut trace {
            for (k, &av) in active.iter().enumerate() {
                trace_row(w, &world, k, av)?;
            }
        }
    }
    // The race is over: every car that drove brakes to a standstill along its line, as `vcu
    // run` ends (the director has its result already).
    let result = director.result(&world);
    let t_end = world.time();
    let mut braking: Vec<Option<CarBraking>> = racers
        .iter_mut()
        .enumerate()
        .map(|(k, r)| {
            r.last.as_ref()?;
            r.driver.finish();
            let c = world.car_state(k);
            Some(CarBraking {
                start_speed_mps: c.vx.hypot(c.vy),
                time_s: 0.0,
                off_track_steps: 0,
                // Counted from the race's total: the difference is the braking's.
                contacts: world.car_stats(k).collisions,
                end: BrakingEnd::Cut,
            })
        })
        .collect();
    let mut over = vec![false; n];
    // The controllers' own time bounds end it; this one only guards the loop.
    while over.iter().zip(&braking).any(|(o, b)| !o && b.is_some()) && world.time() < t_end + 60.0 {
        let t = world.time();
        for (k, r) in racers.iter_mut().enumerate() {
            let (false, Some(b)) = (over[k], braking[k].as_mut()) else {
                continue;
            };
            let Some(o) = step_car(r, k, &mut world, &track, t) else {
                continue;
            };
            b.time_s = t - t_end;
            match o.finish {
                FinishPhase::Stopped => (over[k], b.end) = (true, BrakingEnd::Stopped),
                FinishPhase::Overdue => (over[k], b.end) = (true, BrakingEnd::Overdue),
                _ => {}
            }
        }
        world.advance_to(t + ts);
        for (k, b) in braking.iter_mut().enumerate() {
            if let (false, Some(b)) = (over[k], b.as_mut()) {
                b.off_track_steps += u64::from(world.is_car_off_track(k));
            }
        }
        if let Some(w) = &mut trace {
            for k in 0..n {
                trace_row(w, &world, k, false)?;
            }
        }
    }
    for (k, b) in braking.iter_mut().enumerate() {
        if let Some(b) = b {
            b.contacts = world.car_stats(k).collisions - b.contacts;
        }
        if let Some(b) = b
            && b.end != BrakingEnd::Stopped
        {
            tracing::warn!(
                "car {k}: the braking after the race did not reach a standstill ({:?}): D = 0",
                b.end
            );
        }
    }
    if let Some(w) = &mut trace {
        w.flush()?;
    }
    Ok(RaceReport {
        race: result,
        braking,
        paces,
        step_ms: racers.iter().map(|r| Percentiles::from(&r.cpu)).collect(),
        round_ms_per_car: Percentiles::from(&round),
        sim_time_s: world.time(),
        wall_time_s: wall.elapsed().as_secs_f64(),
    })
}

fn print_report(r: &RaceReport, out: &mut dyn Write) -> Result<()> {
    writeln!(
        out,
        "vcu race: {} cars, paces {}",
        r.paces.len(),
        r.paces
            .iter()
            .map(|p| format!("{p:.2}"))
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    r.race.write_table(out)?;
    writeln!(out, "  controller step, ms (median / p99) by car:")?;
    for (k, p) in r.step_ms.iter().enumerate() {
        writeln!(out, "    car {k}: {:.3} / {:.3}", p.median, p.p99)?;
    }
    writeln!(out, "  braking after the race by car:")?;
    for (k, b) in r.braking.iter().enumerate() {
        match b {
            Some(b) => writeln!(
                out,
                "    car {k}: {:.2} m/s, {:?} after {:.2} s, {} steps off track, {} contacts",
                b.start_speed_mps, b.end, b.time_s, b.off_track_steps, b.contacts
            )?,
            None => writeln!(out, "    car {k}: did not drive")?,
        }
    }
    writeln!(
        out,
        "  lock-step round per car, ms (median / p99): {:.3} / {:.3}",
        r.round_ms_per_car.median, r.round_ms_per_car.p99
    )?;
    writeln!(
        out,
        "  simulation {:.2} s in {:.2} s of wall time",
        r.sim_time_s, r.wall_time_s
    )?;
    Ok(())
}

/// One trace row of car `k` now (`active`: whether it was driven this step).
fn trace_row(w: &mut impl Write, world: &World, k: usize, active: bool) -> std::io::Result<()> {
    let c = world.car_state(k);
    let (s, off) = world.car_k_on_track(k);
    writeln!(
        w,
        "{:.3},{k},{:.5},{:.5},{:.5},{:.4},{:.4},{:.5},{},{}",
        world.time(),
        c.x,
        c.y,
        c.yaw,
        c.vx,
        s,
        off,
        u8::from(world.is_car_off_track(k)),
        u8::from(active)
    )
}
