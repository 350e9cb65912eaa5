//! The race director: start grid, lights, lap count, finishing order, lap table, contacts
//! (with a penalty rule), off-track steps and overtakes per car. Pure bookkeeping over a
//! [`World`] with several controlled cars, called after every plant step.
//!
//! **The start.** Every car is held (D = 0) until each has had a command (every VCU is up);
//! the lights go out `race.lights_s` of simulation time later and release them all at once.
//!
//! **Race progress.** Car k's race progress is its laps and fraction (the world's lap
//! counter, crossings of s = 0), less one when it started behind the line (grid place in the
//! second half of the track): every car is at or just below 0 on the grid, and at L when it
//! has crossed the line L times after the start. Positions are by race progress.
//!
//! **Laps.** Lap 1 runs from the lights to the first crossing of race progress 1, lap j from
//! the crossing of j - 1 to that of j. A car finishes when it completes the race's laps, or,
//! once a car has won, when it next completes a lap (a lapped car finishes a lap down), or
//! `race.finish_window_s` after the winner at the latest (not finished: classified by its
//! laps and progress). The race is over when every car has finished or timed out.
//!
//! **Contacts and penalties.** A contact between two controlled cars is counted when their
//! bodies begin to touch; the one behind by race progress then ran into the other and is
//! given `race.penalty_per_contact_s` (a contact with an obstacle car is the controlled
//! car's). The order is by laps completed, then race time plus penalties.
//!
//! **Overtakes.** Car i overtakes car j when its race progress goes from more than 0.1 m
//! behind j's to more than 0.1 m ahead (the band keeps two cars side by side from counting
//! swaps); lapping a car counts, as it does on track. Only while both are racing.

use crate::config::RaceConfig;
use crate::world::World;

/// Where the race is.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Waiting for every car's first command.
    Grid,
    /// Every car is up; the lights go out at this simulation time, s.
    Lights {
        /// Lights out, s.
        out_at: f64,
    },
    /// Racing.
    Racing,
    /// Every car has finished or timed out.
    Finished,
}

/// One car's race, as reported.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CarResult {
    /// The car's id (0 to N - 1: its grid place, 0 on pole).
    pub id: u32,
    /// Its place in the finishing order, 1 for the winner.
    pub finish_position: u32,
    /// Whether it finished (took the flag) rather than timing out.
    pub finished: bool,
    /// Its lap times, s (lap 1 from the lights).
    pub laps: Vec<f64>,
    /// From the lights to its last completed lap, s (none without a lap).
    pub race_time_s: Option<f64>,
    /// Time added for contacts it caused, s.
    pub penalty_s: f64,
    /// Contacts begun with any other car.
    pub contacts: u64,
    /// Contacts it caused (it was behind when the contact began).
    pub contacts_caused: u64,
    /// Plant steps with a body corner over the border.
    pub off_track_steps: u64,
    /// Cars it passed on track.
    pub overtakes: u32,
    /// Times another car passed it.
    pub overtaken: u32,
    /// Race progress at the end, laps.
    pub progress: f64,
}

/// The race's result.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RaceResult {
    /// Laps of the race.
    pub race_laps: u32,
    /// When the lights went out, s of simulation time (none: the race never started).
    pub lights_out_s: Option<f64>,
    /// Where the race ended.
    pub phase: Phase,
    /// Every car, in finishing order.
    pub cars: Vec<CarResult>,
    /// Contacts per pair of cars (controlled cars 0 to N - 1, obstacle cars after them).
    pub pairs: Vec<crate::world::PairContacts>,
}

impl RaceResult {
    /// The race's table: finishing order, then each car's laps.
    pub fn write_table(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        let r = self;
        writeln!(
            out,
            "race: {} laps, lights out at {}, {:?}",
            r.race_laps,
            r.lights_out_s
                .map_or("- (never)".to_string(), |t| format!("{t:.3} s")),
            r.phase
        )?;
        writeln!(
            out,
            "  pos  car  laps  race time  penalty  contacts (caused)  off-track steps  overtakes  passed by  best lap"
        )?;
        for c in &r.cars {
            let best = c.laps.iter().skip(1).copied().fold(f64::INFINITY, f64::min);
            writeln!(
                out,
                "  {:>3}  {:>3}  {:>4}  {:>9}  {:>7.1}  {:>8} ({:>6})  {:>15}  {:>9}  {:>9}  {}",
                c.finish_position,
                c.id,
                c.laps.len(),
                c.race_time_s
                    .map_or("-".to_string(), |t| format!("{t:.3} s")),
                c.penalty_s,
                c.contacts,
                c.contacts_caused,
                c.off_track_steps,
                c.overtakes,
                c.overtaken,
                if best.is_finite() {
                    format!("{best:.3} s")
                } else {
                    "-".to_string()
                },
            )?;
        }
        writeln!(out, "  lap times (s):")?;
        for c in &r.cars {
            let laps: Vec<String> = c.laps.iter().map(|t| format!("{t:.3}")).collect();
            writeln!(out, "    car {}: {}", c.id, laps.join(" "))?;
        }
        for p in &r.pairs {
            writeln!(
                out,
                "  contacts between {} and {}: {}",
                p.a, p.b, p.contacts
            )?;
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Default)]
struct CarRace {
    commanded: bool,
    behind_line: bool,
    crossings: Vec<f64>,
    finished_at: Option<f64>,
    timed_out: bool,
    penalties: u64,
    overtakes: u32,
    overtaken: u32,
}

/// The race director (see the module docs).
#[derive(Debug, Clone)]
pub struct RaceDirector {
    cfg: RaceConfig,
    race_laps: u32,
    phase: Phase,
    lights_out: Option<f64>,
    winner_at: Option<f64>,
    cars: Vec<CarRace>,
    /// Pair (i, j), i < j: +1 when i is ahead by more than the band, -1 behind, 0 level.
    order: Vec<i8>,
    touching: Vec<bool>,
    length: f64,
    events: Vec<String>,
}

/// Two cars closer than this along the track are level (no overtake counted), m.
const OVERTAKE_BAND_M: f64 = 0.1;

impl RaceDirector {
    /// A race of `race_laps` laps for every controlled car of `world`, which holds them on
    /// the grid from now on.
    pub fn new(cfg: &RaceConfig, race_laps: u32, world: &mut World) -> Self {
        let n = world.car_count();
        let length = world.track().length();
        let cars = (0..n)
            .map(|k| CarRace {
                behind_line: world.car_k_on_track(k).0 > 0.5 * length,
                ..Default::default()
            })
            .collect();
        for k in 0..n {
            world.set_held(k, true);
        }
        let mut d = RaceDirector {
            cfg: cfg.clone(),
            race_laps,
            phase: Phase::Grid,
            lights_out: None,
            winner_at: None,
            cars,
            order: vec![0; n * n],
            touching: vec![false; n * n],
            length,
            events: Vec::new(),
        };
        d.update_order(world, false);
        d
    }

    /// Where the race is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// What happened since the last call (lights, laps, overtakes, contacts), one line each,
    /// for the service's log.
    pub fn take_events(&mut self) -> Vec<String> {
        std::mem::take(&mut self.events)
    }

    /// Whether the race is over.
    pub fn is_finished(&self) -> bool {
        self.phase == Phase::Finished
    }

    /// Car `k`'s VCU sent a command.
    pub fn on_command(&mut self, k: usize) {
        if let Some(c) = self.cars.get_mut(k) {
            c.commanded = true;
        }
    }

    /// Car `k`'s race progress (see the module docs), laps.
    pub fn race_progress(&self, world: &World, k: usize) -> f64 {
        world.car_progress(k) - if self.cars[k].behind_line { 1.0 } else { 0.0 }
    }

    /// After every plant step.
    pub fn update(&mut self, world: &mut World) {
        let now = world.time();
        match self.phase {
            Phase::Grid => {
                if self.cars.iter().all(|c| c.commanded) {
                    self.phase = Phase::Lights {
                        out_at: now + self.cfg.lights_s,
                    };
                }
                return;
            }
            Phase::Lights { out_at } => {
                if now + 1e-9 < out_at {
                    return;
                }
                for k in 0..self.cars.len() {
                    world.set_held(k, false);
                }
                self.lights_out = Some(now);
                self.phase = Phase::Racing;
                self.events.push(format!("race: lights out at {now:.3} s"));
            }
            Phase::Racing => {}
            Phase::Finished => return,
        }
        let n = self.cars.len();
        // Laps and finishes.
        for k in 0..n {
            let p = self.race_progress(world, k);
            let c = &mut self.cars[k];
            if c.finished_at.is_some() || c.timed_out {
                continue;
            }
            let done = c.crossings.len();
            if p >= (done + 1) as f64 {
                c.crossings.push(now);
                let laps = c.crossings.len() as u32;
                self.events
                    .push(format!("race: car {k} completed lap {laps} at {now:.3} s"));
                if laps >= self.race_laps || self.winner_at.is_some() {
                    c.finished_at = Some(now);
                    if self.winner_at.is_none() {
                        self.winner_at = Some(now);
                        self.events.push(format!("race: car {k} wins"));
                    }
                }
            }
        }
        if let Some(w) = self.winner_at
            && now > w + self.cfg.finish_window_s
        {
            for c in &mut self.cars {
                if c.finished_at.is_none() {
                    c.timed_out = true;
                }
            }
        }
        // Contacts between controlled cars begun now: the one behind caused it.
        for i in 0..n {
            for j in i + 1..n {
                let t = world.touching(i as u32, j as u32);
                if t && !self.touching[i * n + j] {
                    let (pi, pj) = (self.race_progress(world, i), self.race_progress(world, j));
                    let culprit = if pi < pj { i } else { j };
                    self.cars[culprit].penalties += 1;
                    self.events.push(format!(
                        "race: contact between cars {i} and {j} at {now:.3} s: car {culprit} \
                         was behind, penalty {} s",
                        self.cfg.penalty_per_contact_s
                    ));
                }
                self.touching[i * n + j] = t;
            }
        }
        self.update_order(world, true);
        if self
            .cars
            .iter()
            .all(|c| c.finished_at.is_some() || c.timed_out)
        {
            self.phase = Phase::Finished;
        }
    }

    fn update_order(&mut self, world: &World, count: bool) {
        let n = self.cars.len();
        let band = OVERTAKE_BAND_M / self.length;
        for i in 0..n {
            for j in i + 1..n {
                let d = self.race_progress(world, i) - self.race_progress(world, j);
                let now = if d > band {
                    1
                } else if d < -band {
                    -1
                } else {
                    0
                };
                let before = self.order[i * n + j];
                if now == 0 || now == before {
                    continue;
                }
                let racing = |c: &CarRace| c.finished_at.is_none() && !c.timed_out;
                if count && before != 0 && racing(&self.cars[i]) && racing(&self.cars[j]) {
                    let (pass, passed) = if now > 0 { (i, j) } else { (j, i) };
                    self.cars[pass].overtakes += 1;
                    self.cars[passed].overtaken += 1;
                    self.events.push(format!(
                        "race: car {pass} overtakes car {passed} at {:.3} s",
                        world.time()
                    ));
                }
                self.order[i * n + j] = now;
            }
        }
    }

    /// The result so far (final once [`RaceDirector::is_finished`]).
    pub fn result(&self, world: &World) -> RaceResult {
        let lights = self.lights_out;
        let mut cars: Vec<CarResult> = self
            .cars
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let mut laps = Vec::with_capacity(c.crossings.len());
                let mut prev = lights.unwrap_or(0.0);
                for &t in &c.crossings {
                    laps.push(t - prev);
                    prev = t;
                }
                let stats = world.car_stats(k);
                CarResult {
                    id: k as u32,
                    finish_position: 0,
                    finished: c.finished_at.is_some(),
                    race_time_s: c.crossings.last().map(|t| t - lights.unwrap_or(0.0)),
                    laps,
                    penalty_s: c.penalties as f64 * self.cfg.penalty_per_contact_s,
                    contacts: stats.collisions,
                    contacts_caused: c.penalties,
                    off_track_steps: stats.off_track_steps,
                    overtakes: c.overtakes,
                    overtaken: c.overtaken,
                    progress: self.race_progress(world, k),
                }
            })
            .collect();
        cars.sort_by(|a, b| {
            b.laps.len().cmp(&a.laps.len()).then_with(|| {
                let t = |c: &CarResult| c.race_time_s.unwrap_or(f64::INFINITY) + c.penalty_s;
                t(a).total_cmp(&t(b))
                    .then_with(|| b.progress.total_cmp(&a.progress))
            })
        });
        for (i, c) in cars.iter_mut().enumerate() {
            c.finish_position = i as u32 + 1;
        }
        RaceResult {
            race_laps: self.race_laps,
            lights_out_s: lights,
            phase: self.phase,
            cars,
            pairs: world.pair_contacts(),
        }
    }
}
