//! The whole simulated scene: the controlled car, the obstacle cars, the track, the contacts
//! between them, lap counting and the fake VPU, advanced on an injected clock.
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
    /// Times the car's body started to overlap an obstacle's.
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
    /// Smallest distance between the car's body and any obstacle's body over the run, m (0
    /// when they touched; none without obstacles).
    pub min_gap_m: Option<f64>,
}

/// The simulated scene.
#[derive(Debug, Clone)]
pub struct World {
    track: Track,
    plant: Plant,
    body: (f64, f64),
    obstacles: Vec<ObstacleCar>,
    obstacle_list: ObstacleList,
    racing_line: Option<RacingLine>,
    gap: Option<f64>,
    fake_vpu: FakeVpu,
    laps: LapCounter,
    s_hint: f64,
    lateral: f64,
    off_track: bool,
    touching: u64,
    last_lap_time: f64,
    stats: SimStats,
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
        if cfg.obstacles.len() > racecars_protocol::MAX_OBSTACLES {
            return Err(SimError::Setup(format!(
                "at most {} obstacles",
                racecars_protocol::MAX_OBSTACLES
            )));
        }
        let st = &cfg.start;
        let s0 = st.s_m.rem_euclid(track.length());
        // The car's centre must start on the track (a body corner over the border is allowed:
        // that is an off-track start the run reports, not a car in the next room).
        let (right, left) = (track.width_right(s0), track.width_left(s0));
        if !(-left..=right).contains(&st.offset_m) {
            return Err(SimError::Setup(format!(
                "start.offset_m = {} puts the car's centre off the track at start.s_m = {}: \
                 it must be in [-{left:.3}, {right:.3}] m there (right of the centre line \
                 positive)",
                st.offset_m, st.s_m
            )));
        }
        let p = track.position(s0) + track.normal(s0) * st.offset_m;
        let t = track.tangent(s0);
        let yaw = t.y.atan2(t.x) + st.heading_rad;
        let start = CarState {
            x: p.x,
            y: p.y,
            yaw,
            vx: st.speed_mps,
            ..Default::default()
        };
        let plant = Plant::new(car, &cfg.plant, start);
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
                    id: i as u32 + 1,
                    s: o.s_m.rem_euclid(track.length()),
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
        let mut laps = LapCounter::new(track.length());
        laps.update_timed(s0);
        let mut w = World {
            body: (car.body.length_m, car.body.width_m),
            plant,
            obstacles,
            obstacle_list: ObstacleList::new(),
            racing_line,
            gap: None,
            fake_vpu: FakeVpu::new(&cfg.fake_vpu),
            laps,
            s_hint: s0,
            lateral: st.offset_m,
            off_track: false,
            touching: 0,
            last_lap_time: 0.0,
            stats: SimStats {
                max_lateral_offset_m: st.offset_m.abs(),
                ..Default::default()
            },
            track,
        };
        w.refresh_obstacle_list();
        w.update_contacts();
        let car = w.plant.state();
        w.fake_vpu.capture_if_due(0.0, &car, &w.obstacle_list);
        Ok(w)
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.plant.time()
    }

    /// The track.
    pub fn track(&self) -> &Track {
        &self.track
    }

    /// The controlled car's true state.
    pub fn car(&self) -> CarState {
        self.plant.state()
    }

    /// Arc length and offset (right of the centre line) of the controlled car.
    pub fn car_on_track(&self) -> (f64, f64) {
        (self.s_hint, self.lateral)
    }

    /// Laps completed plus the fraction of the current one.
    pub fn progress(&self) -> f64 {
        self.laps.progress()
    }

    /// The obstacle cars now.
    pub fn obstacles(&self) -> &[ObstacleCar] {
        &self.obstacles
    }

    /// Whether a body corner of the car is outside the borders now.
    pub fn is_off_track(&self) -> bool {
        self.off_track
    }

    /// The distance between the car's body and the nearest obstacle's now, m (none without
    /// obstacles on the track).
    pub fn gap(&self) -> Option<f64> {
        self.gap
    }

    /// Whether the car's body overlaps an obstacle's now.
    pub fn is_colliding(&self) -> bool {
        self.touching != 0
    }

    /// The counters so far.
    pub fn stats(&self) -> &SimStats {
        &self.stats
    }

    /// A command arrives now.
    pub fn command(&mut self, cmd: &Command) -> CommandOutcome {
        let out = self.plant.command(cmd.steering, cmd.duty_cycle);
        match out {
            CommandOutcome::Accepted => self.stats.commands += 1,
            CommandOutcome::RejectedNonFinite => self.stats.commands_rejected += 1,
        }
        out
    }

    /// When the fake VPU next captures or sends.
    pub fn next_estimate_event(&self) -> f64 {
        self.fake_vpu.next_event_time()
    }

    /// Frames the fake VPU dropped (its dropout setting).
    pub fn dropped_frames(&self) -> u64 {
        self.fake_vpu.dropped()
    }

    /// The next fake-VPU estimate due by now, if any.
    pub fn pop_estimate(&mut self) -> Option<StateEstimate> {
        self.fake_vpu.pop_ready(self.time())
    }

    /// Integrate up to time `t` (by whole plant steps: the world ends at the last step at or
    /// before `t`, up to rounding).
    pub fn advance_to(&mut self, t: f64) {
        let dt = self.plant.dt();
        while self.time() + 0.5 * dt <= t {
            self.step();
        }
    }

    /// One plant step: car, obstacles, contacts, laps, fake VPU.
    pub fn step(&mut self) {
        self.plant.step();
        let dt = self.plant.dt();
        let len = self.track.length();
        let now = self.plant.time();
        let car = self.car_box();
        for o in &mut self.obstacles {
            if let (Some(pace), Some(line)) = (o.racing_pace, &self.racing_line) {
                // A car on the racing line drives it at its pace, but like a driver, not a
                // train: it does not move into the controlled car. Where its body, a little
                // further along its line, would touch the car's (2 cm to spare), it holds its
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
                let soon = (1..=4).any(|i| {
                    probe_at(o.s + 0.25 * f64::from(i) * reach, o.length + 0.02).overlaps(&car)
                });
                if front.overlaps(&car) || soon {
                    o.speed = 0.0;
                } else {
                    o.offset = offset_line;
                    o.speed = pace * v_line;
                }
            }
            o.s = (o.s + o.speed * dt).rem_euclid(len);
            if now >= o.remove_at {
                o.present = false;
            }
        }
        self.refresh_obstacle_list();
        self.update_contacts();
        self.stats.plant_steps += 1;
        self.stats.failsafe_events = self.plant.failsafe_events();
        let now = self.time();
        let car = self.plant.state();
        self.fake_vpu.capture_if_due(now, &car, &self.obstacle_list);
    }

    /// The true poses of all cars, the controlled one first (id 0).
    pub fn truth(&self) -> Truth {
        let car = self.plant.state();
        let v = car.world_velocity();
        let mut cars = CarList::new();
        // Capacity is MAX_OBSTACLES + 1, checked in `new`: pushes cannot fail.
        let _ = cars.push(CarTruth {
            id: 0,
            pose: Pose {
                x: car.x,
                y: car.y,
                yaw: wrap_angle(car.yaw),
            },
            vx: v.x,
            vy: v.y,
            yaw_rate: car.yaw_rate,
            length: self.body.0,
            width: self.body.1,
        });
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

    fn car_box(&self) -> OrientedBox {
        let c = self.plant.state();
        OrientedBox {
            x: c.x,
            y: c.y,
            yaw: c.yaw,
            length: self.body.0,
            width: self.body.1,
        }
    }

    fn update_contacts(&mut self) {
        let car = self.car_box();
        let centre = self
            .track
            .project(Vector2::new(car.x, car.y), Some(self.s_hint));
        self.s_hint = centre.s;
        self.lateral = centre.offset;
        self.stats.max_lateral_offset_m = self.stats.max_lateral_offset_m.max(centre.offset.abs());
        if self.laps.update_timed(centre.s) {
            let now = self.time();
            self.stats.lap_times_s.push(now - self.last_lap_time);
            self.last_lap_time = now;
        }
        let mut off = false;
        for c in car.corners() {
            let pr = self.track.project(Vector2::new(c[0], c[1]), Some(centre.s));
            if pr.offset > self.track.width_right(pr.s) || -pr.offset > self.track.width_left(pr.s)
            {
                off = true;
                break;
            }
        }
        if off {
            self.stats.off_track_steps += 1;
            if !self.off_track {
                self.stats.off_track_events += 1;
            }
        }
        self.off_track = off;
        let mut touching = 0u64;
        self.gap = None;
        for (i, o) in self.obstacle_list.iter().enumerate() {
            let ob = OrientedBox {
                x: o.pose.x,
                y: o.pose.y,
                yaw: o.pose.yaw,
                length: o.length,
                width: o.width,
            };
            let gap = car.distance(&ob);
            self.gap = Some(self.gap.map_or(gap, |g| g.min(gap)));
            self.stats.min_gap_m = Some(self.stats.min_gap_m.map_or(gap, |g| g.min(gap)));
            if gap <= 0.0 {
                touching |= 1 << i;
            }
        }
        // A collision is counted when a contact with an obstacle begins.
        self.stats.collisions += u64::from((touching & !self.touching).count_ones());
        self.touching = touching;
    }
}
