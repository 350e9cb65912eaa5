//! The whole simulated scene: the controlled cars (one, or several racing each other), the
//! obstacle cars, the track, the contacts between any two of them, lap counting and the fake
//! VPU, advanced on an injected clock.
//!
//! **Ids.** The controlled cars are ids 0 to N - 1 (car 0 alone in a single-car run); the
//! obstacle cars follow them, N, N + 1, ... (1, 2, ... with one controlled car, as before
//! races). `Truth` lists them in that order, and each controlled car's fake-VPU estimate
//! carries its id (`car_id`) with every other car, controlled or not, in its obstacles.
//!
//! **The grid.** Car 0 starts where `[start]` says; car k > 0 starts `k * race.grid_spacing_m`
//! behind it along the track, on alternate sides (`race.grid_offset_m` to the right for odd
//! k, to the left for even k, car 0 at `start.offset_m`), at the same heading to the track
//! and speed.
//!
//! Time is the simulation's own (seconds from 0). The service decides how it relates to the
//! wall clock: in real time it advances the world to the elapsed wall time; in lock-step it
//! advances from one publication to the next as fast as the controller answers.

use crate::config::{ObstacleConfig, ObstacleLine, SimConfig};
use crate::fake_vpu::{FakeVpu, wrap_angle};
use crate::geometry::OrientedBox;
use crate::plant::{CarState, CommandOutcome, Plant};
use crate::racing_line::RacingLine;
use nalgebra::Vector2;
use racecars_model::CarParams;
use racecars_protocol::{
    CarList, CarTruth, Command, Obstacle, ObstacleList, Pose, StateEstimate, Timestamp, Truth,
};
use racecars_track::{LapCounter, Track};

/// Why a world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The settings do not fit the track or the car.
    #[error("{0}")]
    Setup(String),
}

/// An obstacle car: parked, driving along the track at constant speed and offset, or driving
/// the racing line at a fraction of its pace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstacleCar {
    /// Identifier in Truth and the fake VPU's list (1, 2, ...).
    pub id: u32,
    /// Arc length now, m.
    pub s: f64,
    /// Offset to the right of the centre line, m.
    pub offset: f64,
    /// Speed along the track, m/s (negative: against the driving direction).
    pub speed: f64,
    /// Body length, m.
    pub length: f64,
    /// Body width, m.
    pub width: f64,
    /// On the racing line at this fraction of its speed (offset and speed follow the line).
    pub racing_pace: Option<f64>,
    /// Taken off the track at this time, s.
    pub remove_at: f64,
    /// Still on the track.
    pub present: bool,
}

/// Counters of what happened in the run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SimStats {
    /// Plant steps integrated.
    pub plant_steps: u64,
    /// Plant steps with a body corner outside the borders.
    pub off_track_steps: u64,
    /// Times the car left the track (transitions on -> off).
    pub off_track_events: u64,
    /// Times the car's body started to overlap another car's (an obstacle's or, in a race,
    /// another controlled car's).
    pub collisions: u64,
    /// Commands taken by the plant.
    pub commands: u64,
    /// Commands with non-finite values, ignored.
    pub commands_rejected: u64,
    /// Times the failsafe cut the motor.
    pub failsafe_events: u64,
    /// Completed laps, with their times (the first from the start, the others flying), s.
    pub lap_times_s: Vec<f64>,
    /// Largest distance of the car's centre from the centre line, m.
    pub max_lateral_offset_m: f64,
    /// Smallest distance between the car's body and any other car's body over the run, m (0
    /// when they touched; none without other cars).
    pub min_gap_m: Option<f64>,
}

/// A contact between two cars' bodies, counted when it begins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct PairContacts {
    /// The lower id.
    pub a: u32,
    /// The higher id.
    pub b: u32,
    /// Contacts begun between them.
    pub contacts: u64,
}

/// One controlled car: its plant and what is counted about it.
#[derive(Debug, Clone)]
struct Racer {
    plant: Plant,
    body: (f64, f64),
    fake_vpu: FakeVpu,
    laps: LapCounter,
    s_hint: f64,
    lateral: f64,
    off_track: bool,
    last_lap_time: f64,
    gap: Option<f64>,
    held: bool,
    stats: SimStats,
}

impl Racer {
    fn body_box(&self) -> OrientedBox {
        let c = self.plant.state();
        OrientedBox {
            x: c.x,
            y: c.y,
            yaw: c.yaw,
            length: self.body.0,
            width: self.body.1,
        }
    }

    /// As an obstacle in another car's estimate, with id `id`.
    fn as_obstacle(&self, id: u32) -> Obstacle {
        let c = self.plant.state();
        let v = c.world_velocity();
        Obstacle {
            id,
            pose: Pose {
                x: c.x,
                y: c.y,
                yaw: wrap_angle(c.yaw),
            },
            vx: v.x,
            vy: v.y,
            length: self.body.0,
            width: self.body.1,
            confidence: 1.0,
        }
    }
}

/// The simulated scene.
#[derive(Debug, Clone)]
pub struct World {
    track: Track,
    racers: Vec<Racer>,
    obstacles: Vec<ObstacleCar>,
    obstacle_list: ObstacleList,
    racing_line: Option<RacingLine>,
    /// Every car's body this step: the racers, then the obstacles on the track (with ids).
    boxes: Vec<(u32, OrientedBox)>,
    /// Whether each pair of `boxes` (by id, `n_ids` x `n_ids`) touches now.
    touching: Vec<bool>,
    /// Contacts begun per pair of ids, the same layout.
    pair_contacts: Vec<u64>,
    n_ids: usize,
    /// Scratch: the obstacles of one racer's estimate.
    others: ObstacleList,
}

impl World {
    /// The scene at time 0: the car placed at `cfg.start` on `track`. Obstacles on the
    /// racing line need [`World::with_racing_line`].
    pub fn new(car: &CarParams, track: Track, cfg: &SimConfig) -> Result<Self, SimError> {
        Self::with_racing_line(car, track, cfg, None)
    }

    /// [`World::new`] with the racing line that obstacles with `line = "racing"` drive.
    pub fn with_racing_line(
        car: &CarParams,
        track: Track,
        cfg: &SimConfig,
        racing_line: Option<RacingLine>,
    ) -> Result<Self, SimError> {
        Self::with_cars(std::slice::from_ref(car), track, cfg, racing_line)
    }

    /// Several controlled cars, one per entry of `cars` (ids 0, 1, ...), on the grid the
    /// module docs describe; the obstacle cars of `cfg` after them.
    pub fn with_cars(
        cars: &[CarParams],
        track: Track,
        cfg: &SimConfig,
        racing_line: Option<RacingLine>,
    ) -> Result<Self, SimError> {
        if cars.is_empty() {
            return Err(SimError::Setup("at least one controlled car".into()));
        }
        let n = cars.len();
        if n + cfg.obstacles.len() > racecars_protocol::MAX_CARS {
            return Err(SimError::Setup(format!(
                "{n} controlled cars and {} obstacles: at most {} cars in all (each car's \
                 estimate lists the others, at most {})",
                cfg.obstacles.len(),
                racecars_protocol::MAX_CARS,
                racecars_protocol::MAX_OBSTACLES
            )));
        }
        let st = &cfg.start;
        let len = track.length();
        let mut racers = Vec::with_capacity(n);
        for (k, car) in cars.iter().enumerate() {
            let s0 = (st.s_m - k as f64 * cfg.race.grid_spacing_m).rem_euclid(len);
            let offset = if k == 0 {
                st.offset_m
            } else if k % 2 == 1 {
                cfg.race.grid_offset_m
            } else {
                -cfg.race.grid_offset_m
            };
            // The car's centre must start on the track (a body corner over the border is
            // allowed: that is an off-track start the run reports, not a car in the next room).
            let (right, left) = (track.width_right(s0), track.width_left(s0));
            if !(-left..=right).contains(&offset) {
                let what = if k == 0 {
                    format!("start.offset_m = {offset}")
                } else {
                    format!("race.grid_offset_m = {} (car {k})", cfg.race.grid_offset_m)
                };
                return Err(SimError::Setup(format!(
                    "{what} puts the car's centre off the track at s = {s0:.3} m: it must be \
                     in [-{left:.3}, {right:.3}] m there (right of the centre line positive)"
                )));
            }
            let p = track.position(s0) + track.normal(s0) * offset;
            let t = track.tangent(s0);
            let yaw = t.y.atan2(t.x) + st.heading_rad;
            let start = CarState {
                x: p.x,
                y: p.y,
                yaw,
                vx: st.speed_mps,
                ..Default::default()
            };
            let mut fv = cfg.fake_vpu.clone();
            // Each car's noise of its own (car 0 keeps the configured seed).
            fv.seed = fv
                .seed
                .wrapping_add((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let mut laps = LapCounter::new(len);
            laps.update_timed(s0);
            racers.push(Racer {
                plant: Plant::new(car, &cfg.plant, start),
                body: (car.body.length_m, car.body.width_m),
                fake_vpu: FakeVpu::new(&fv),
                laps,
                s_hint: s0,
                lateral: offset,
                off_track: false,
                last_lap_time: 0.0,
                gap: None,
                held: false,
                stats: SimStats {
                    max_lateral_offset_m: offset.abs(),
                    ..Default::default()
                },
            });
        }
        let obstacles = cfg
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o): (usize, &ObstacleConfig)| {
                let racing = o.line == ObstacleLine::Racing;
                if racing && racing_line.is_none() {
                    return Err(SimError::Setup(format!(
                        "obstacle {} drives the racing line, but no racing line was given \
                         (racecars-sim --raceline FILE, from `vcu plan --out`)",
                        i + 1
                    )));
                }
                Ok(ObstacleCar {
                    id: (n + i) as u32,
                    s: o.s_m.rem_euclid(len),
                    offset: o.offset_m,
                    speed: o.speed_mps,
                    length: o.length_m,
                    width: o.width_m,
                    racing_pace: racing.then_some(o.pace),
                    remove_at: o.remove_at_s.unwrap_or(f64::INFINITY),
                    present: o.remove_at_s.is_none_or(|t| t > 0.0),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n_ids = n + obstacles.len();
        let mut w = World {
            racers,
            obstacles,
            obstacle_list: ObstacleList::new(),
            racing_line,
            boxes: Vec::with_capacity(n_ids),
            touching: vec![false; n_ids * n_ids],
            pair_contacts: vec![0; n_ids * n_ids],
            n_ids,
            others: ObstacleList::new(),
            track,
        };
        w.refresh_obstacle_list();
        w.update_contacts();
        w.capture();
        Ok(w)
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.racers[0].plant.time()
    }

    /// The plant step, s.
    pub fn dt(&self) -> f64 {
        self.racers[0].plant.dt()
    }

    /// The track.
    pub fn track(&self) -> &Track {
        &self.track
    }

    /// The number of controlled cars.
    pub fn car_count(&self) -> usize {
        self.racers.len()
    }

    /// The controlled car's (car 0's) true state.
    pub fn car(&self) -> CarState {
        self.car_state(0)
    }

    /// Car `k`'s true state (k < [`World::car_count`]).
    pub fn car_state(&self, k: usize) -> CarState {
        self.racers[k].plant.state()
    }

    /// Arc length and offset (right of the centre line) of the controlled car (car 0).
    pub fn car_on_track(&self) -> (f64, f64) {
        self.car_k_on_track(0)
    }

    /// Arc length and offset of car `k`.
    pub fn car_k_on_track(&self, k: usize) -> (f64, f64) {
        (self.racers[k].s_hint, self.racers[k].lateral)
    }

    /// Laps completed plus the fraction of the current one (car 0).
    pub fn progress(&self) -> f64 {
        self.car_progress(0)
    }

    /// Car `k`'s laps completed plus the fraction of the current one, counted from its grid
    /// place (a car behind the line starts just under a whole lap and crosses it to 1).
    pub fn car_progress(&self, k: usize) -> f64 {
        self.racers[k].laps.progress()
    }

    /// The obstacle cars now.
    pub fn obstacles(&self) -> &[ObstacleCar] {
        &self.obstacles
    }

    /// Whether a body corner of the car (car 0) is outside the borders now.
    pub fn is_off_track(&self) -> bool {
        self.racers[0].off_track
    }

    /// Whether a body corner of car `k` is outside the borders now.
    pub fn is_car_off_track(&self, k: usize) -> bool {
        self.racers[k].off_track
    }

    /// The distance between car 0's body and the nearest other car's now, m (none without
    /// other cars on the track).
    pub fn gap(&self) -> Option<f64> {
        self.racers[0].gap
    }

    /// Whether car 0's body overlaps another car's now.
    pub fn is_colliding(&self) -> bool {
        (1..self.n_ids).any(|j| self.touching[j])
    }

    /// The counters so far (car 0).
    pub fn stats(&self) -> &SimStats {
        &self.racers[0].stats
    }

    /// Car `k`'s counters so far.
    pub fn car_stats(&self, k: usize) -> &SimStats {
        &self.racers[k].stats
    }

    /// Contacts begun so far between each pair of cars that has touched (ids as in the
    /// module docs), lower id first.
    pub fn pair_contacts(&self) -> Vec<PairContacts> {
        let n = self.n_ids;
        let mut out = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                let c = self.pair_contacts[a * n + b];
                if c > 0 {
                    out.push(PairContacts {
                        a: a as u32,
                        b: b as u32,
                        contacts: c,
                    });
                }
            }
        }
        out
    }

    /// Whether the bodies of cars `a` and `b` (ids) touch now.
    pub fn touching(&self, a: u32, b: u32) -> bool {
        let (a, b) = (a as usize, b as usize);
        a < self.n_ids && b < self.n_ids && self.touching[a * self.n_ids + b]
    }

    /// A command for the controlled car (car 0) arrives now.
    pub fn command(&mut self, cmd: &Command) -> CommandOutcome {
        self.command_car(0, cmd)
    }

    /// A command for car `k` arrives now. A held car (the grid before the start) takes the
    /// steering but D = 0.
    pub fn command_car(&mut self, k: usize, cmd: &Command) -> CommandOutcome {
        let r = &mut self.racers[k];
        let duty = if r.held && cmd.duty_cycle.is_finite() {
            0.0
        } else {
            cmd.duty_cycle
        };
        let out = r.plant.command(cmd.steering, duty);
        match out {
            CommandOutcome::Accepted => r.stats.commands += 1,
            CommandOutcome::RejectedNonFinite => r.stats.commands_rejected += 1,
        }
        out
    }

    /// Hold car `k` on the grid (its commands' duty cycle replaced by 0, and D = 0 at once)
    /// or release it.
    pub fn set_held(&mut self, k: usize, held: bool) {
        let r = &mut self.racers[k];
        if held && !r.held {
            let s = r.plant.state();
            let _ = r.plant.command(s.steering, 0.0);
        }
        r.held = held;
    }

    /// When the fake VPU next captures or sends (for any car).
    pub fn next_estimate_event(&self) -> f64 {
        self.racers
            .iter()
            .map(|r| r.fake_vpu.next_event_time())
            .fold(f64::INFINITY, f64::min)
    }

    /// Frames the fake VPU dropped (its dropout setting), all cars.
    pub fn dropped_frames(&self) -> u64 {
        self.racers.iter().map(|r| r.fake_vpu.dropped()).sum()
    }

    /// The next fake-VPU estimate due by now, if any (car 0's of a frame first, then car 1's,
    /// ...).
    pub fn pop_estimate(&mut self) -> Option<StateEstimate> {
        let now = self.time();
        self.racers
            .iter_mut()
            .find_map(|r| r.fake_vpu.pop_ready(now))
    }

    /// The next fake-VPU estimate of car `k` due by now, if any.
    pub fn pop_estimate_of(&mut self, k: usize) -> Option<StateEstimate> {
        let now = self.time();
        self.racers[k].fake_vpu.pop_ready(now)
    }

    /// Integrate up to time `t` (by whole plant steps: the world ends at the last step at or
    /// before `t`, up to rounding).
    pub fn advance_to(&mut self, t: f64) {
        let dt = self.racers[0].plant.dt();
        while self.time() + 0.5 * dt <= t {
            self.step();
        }
    }

    /// One plant step: cars, obstacles, contacts, laps, fake VPU.
    pub fn step(&mut self) {
        for r in &mut self.racers {
            r.plant.step();
        }
        let dt = self.racers[0].plant.dt();
        let len = self.track.length();
        let now = self.time();
        for i in 0..self.obstacles.len() {
            let o = self.obstacles[i];
            let mut o2 = o;
            if let (Some(pace), Some(line)) = (o.racing_pace, &self.racing_line) {
                // A car on the racing line drives it at its pace, but like a driver, not a
                // train: it does not move into a controlled car. Where its body, a little
                // further along its line, would touch one's (2 cm to spare), it holds its
                // place and lets the car go by. Two probes: the body's length ahead of it (a
                // car in front), and the body where its line takes it over the next 0.1 s
                // (a car alongside that the line would swerve it into).
                let (offset_line, v_line) = line.at(o.s);
                let probe_at = |ahead: f64, length: f64| {
                    let (off_ahead, _) = line.at(ahead);
                    let t = self.track.tangent(ahead);
                    let p = self.track.position(ahead) + self.track.normal(ahead) * off_ahead;
                    OrientedBox {
                        x: p.x,
                        y: p.y,
                        yaw: t.y.atan2(t.x),
                        length,
                        width: o.width + 0.04,
                    }
                };
                let front = probe_at(o.s + 0.5 * o.length + 0.02, o.length);
                let reach = (0.1 * pace * v_line).max(0.01);
                let blocked = self.racers.iter().any(|r| {
                    let car = r.body_box();
                    front.overlaps(&car)
                        || (1..=4).any(|i| {
                            probe_at(o.s + 0.25 * f64::from(i) * reach, o.length + 0.02)
                                .overlaps(&car)
                        })
                });
                if blocked {
                    o2.speed = 0.0;
                } else {
                    o2.offset = offset_line;
                    o2.speed = pace * v_line;
                }
            }
            o2.s = (o2.s + o2.speed * dt).rem_euclid(len);
            if now >= o2.remove_at {
                o2.present = false;
            }
            self.obstacles[i] = o2;
        }
        self.refresh_obstacle_list();
        self.update_contacts();
        for r in &mut self.racers {
            r.stats.plant_steps += 1;
            r.stats.failsafe_events = r.plant.failsafe_events();
        }
        self.capture();
    }

    /// Each car's fake VPU captures if a frame is due: the car itself, and every other car in
    /// its obstacles.
    fn capture(&mut self) {
        let now = self.time();
        for k in 0..self.racers.len() {
            if self.racers[k].fake_vpu.next_capture_time() > now + 1e-9 {
                continue;
            }
            self.others.clear();
            for (j, r) in self.racers.iter().enumerate() {
                if j != k {
                    // Capacity checked in `with_cars`: pushes cannot fail.
                    let _ = self.others.push(r.as_obstacle(j as u32));
                }
            }
            for o in self.obstacle_list.iter() {
                let _ = self.others.push(*o);
            }
            let r = &mut self.racers[k];
            let car = r.plant.state();
            r.fake_vpu.capture_if_due(now, k as u32, &car, &self.others);
        }
    }

    /// The true poses of all cars: the controlled ones first (ids 0 to N - 1), then the
    /// obstacles.
    pub fn truth(&self) -> Truth {
        let mut cars = CarList::new();
        // Capacity is MAX_CARS, checked in `with_cars`: pushes cannot fail.
        for (k, r) in self.racers.iter().enumerate() {
            let c = r.plant.state();
            let o = r.as_obstacle(k as u32);
            let _ = cars.push(CarTruth {
                id: o.id,
                pose: o.pose,
                vx: o.vx,
                vy: o.vy,
                yaw_rate: c.yaw_rate,
                length: o.length,
                width: o.width,
            });
        }
        for o in self.obstacle_list.iter() {
            let _ = cars.push(CarTruth {
                id: o.id,
                pose: o.pose,
                vx: o.vx,
                vy: o.vy,
                yaw_rate: 0.0,
                length: o.length,
                width: o.width,
            });
        }
        Truth {
            sim_time: Timestamp::from_secs_f64(self.time()),
            cars,
        }
    }

    /// The obstacles as the world's truth has them now (those still on the track).
    pub fn obstacle_list(&self) -> &ObstacleList {
        &self.obstacle_list
    }

    fn obstacle_pose(&self, o: &ObstacleCar) -> (Vector2<f64>, f64, Vector2<f64>) {
        let t = self.track.tangent(o.s);
        let p = self.track.position(o.s) + self.track.normal(o.s) * o.offset;
        let mut yaw = t.y.atan2(t.x);
        let mut v = t * o.speed;
        if let (Some(_), Some(line)) = (o.racing_pace, &self.racing_line) {
            // The line's own heading: the offset grows to the right, so the heading turns
            // clockwise by atan(d offset / ds); the velocity has the sideways part too.
            let h = 0.01;
            let slope = (line.at(o.s + h).0 - line.at(o.s - h).0) / (2.0 * h);
            yaw -= slope.atan();
            v += self.track.normal(o.s) * (o.speed * slope);
        }
        (p, yaw, v)
    }

    fn refresh_obstacle_list(&mut self) {
        self.obstacle_list.clear();
        for i in 0..self.obstacles.len() {
            let o = self.obstacles[i];
            if !o.present {
                continue;
            }
            let (p, yaw, v) = self.obstacle_pose(&o);
            let _ = self.obstacle_list.push(Obstacle {
                id: o.id,
                pose: Pose {
                    x: p.x,
                    y: p.y,
                    yaw,
                },
                vx: v.x,
                vy: v.y,
                length: o.length,
                width: o.width,
                confidence: 1.0,
            });
        }
    }

    fn update_contacts(&mut self) {
        let now = self.time();
        for r in &mut self.racers {
            let car = r.body_box();
            let centre = self
                .track
                .project(Vector2::new(car.x, car.y), Some(r.s_hint));
            r.s_hint = centre.s;
            r.lateral = centre.offset;
            r.stats.max_lateral_offset_m = r.stats.max_lateral_offset_m.max(centre.offset.abs());
            if r.laps.update_timed(centre.s) {
                r.stats.lap_times_s.push(now - r.last_lap_time);
                r.last_lap_time = now;
            }
            let off = car.corners().iter().any(|c| {
                let pr = self.track.project(Vector2::new(c[0], c[1]), Some(centre.s));
                pr.offset > self.track.width_right(pr.s) || -pr.offset > self.track.width_left(pr.s)
            });
            if off {
                r.stats.off_track_steps += 1;
                if !r.off_track {
                    r.stats.off_track_events += 1;
                }
            }
            r.off_track = off;
            r.gap = None;
        }
        // Every car's body, then every pair.
        self.boxes.clear();
        for (k, r) in self.racers.iter().enumerate() {
            self.boxes.push((k as u32, r.body_box()));
        }
        for o in self.obstacle_list.iter() {
            self.boxes.push((
                o.id,
                OrientedBox {
                    x: o.pose.x,
                    y: o.pose.y,
                    yaw: o.pose.yaw,
                    length: o.length,
                    width: o.width,
                },
            ));
        }
        let n = self.n_ids;
        let mut now_touching = [false; racecars_protocol::MAX_CARS * racecars_protocol::MAX_CARS];
        let n_racers = self.racers.len();
        for i in 0..self.boxes.len() {
            let (a, ba) = self.boxes[i];
            for j in i + 1..self.boxes.len() {
                let (b, bb) = self.boxes[j];
                // Two obstacle cars may overlap (a scene's business): only contacts with a
                // controlled car count.
                if (a as usize) >= n_racers && (b as usize) >= n_racers {
                    continue;
                }
                let gap = ba.distance(&bb);
                for id in [a, b] {
                    if let Some(r) = self.racers.get_mut(id as usize) {
                        r.gap = Some(r.gap.map_or(gap, |g| g.min(gap)));
                        r.stats.min_gap_m = Some(r.stats.min_gap_m.map_or(gap, |g| g.min(gap)));
                    }
                }
                let (lo, hi) = (a.min(b) as usize, a.max(b) as usize);
                if gap <= 0.0 {
                    now_touching[lo * n + hi] = true;
                }
            }
        }
        // A contact is counted when it begins, for the pair and for each controlled car in it.
        for lo in 0..n {
            for hi in lo + 1..n {
                let t = now_touching[lo * n + hi];
                if t && !self.touching[lo * n + hi] {
                    self.pair_contacts[lo * n + hi] += 1;
                    for id in [lo, hi] {
                        if let Some(r) = self.racers.get_mut(id) {
                            r.stats.collisions += 1;
                        }
                    }
                }
                self.touching[lo * n + hi] = t;
            }
        }
    }
}
