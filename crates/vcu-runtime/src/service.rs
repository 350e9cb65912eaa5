//! The control loop of `vcu run`: estimates in, one control step, a Command out.
//!
//! Each step: drain the estimate socket and keep the freshest valid StateEstimate (the
//! [`Receiver`] drops and counts garbage, duplicates and replays); feed the watchdog with
//! the arrival time on the VCU's clock; predict the state over the latency
//! ([`crate::predict`]); run the controller; send through the link. While the watchdog says
//! stop, the Command is D = 0 with the steering held, and the controller is reset before it
//! drives again. A step whose work took longer than Ts sends the previous command again and
//! counts an overrun (as the thesis did). Nothing is allocated per step: the buffers, the
//! receiver, the controller and the histograms are made at start.
//!
//! The end of a run (its laps, its duration, a stop asked for) is not a cut: after
//! [`Service::begin_finish`] the steps go on in the controller's finish mode
//! ([`racecars_control::finish`]), braking the car to a standstill along its line, until a step
//! ends with [`StepEnd::Finished`]: stopped, overdue (the time bound passed: the motor is cut
//! anyway, with a warning), or cut (the watchdog or an e-stop stopped the car meanwhile, which
//! they do at once as ever). The braking's steps count no lap; the report's `braking` has them.

use crate::link::{LinkGuard, LinkStats};
use crate::predict;
use crate::step::{Driver, StateInput};
use racecars_control::{
    BrakingEnd, CarMeasurement, Controller, FinishPhase, Histogram, Percentiles, RunReport,
    RunStats, Tracker, Watchdog,
};
use racecars_model::CarParams;
use racecars_model::body::OrientedBox;
use racecars_protocol::{
    Command, Encoder, MAX_DATAGRAM_LEN, Message, ReceiveCounters, Receiver, StateEstimate,
    Timestamp,
};
use racecars_track::{Track, Vec2};
use racecars_transport::{Endpoint, Transport};
use std::time::Instant;

/// The phase histograms of the steps.
pub struct Phases {
    receive: Histogram,
    predict: Histogram,
    reference: Histogram,
    avoid: Histogram,
    plan: Histogram,
    prepare: Histogram,
    feedback: Histogram,
    send: Histogram,
    step: Histogram,
    in_to_out: Histogram,
}

/// Phase percentiles, ms.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PhaseReport {
    /// Draining the socket and decoding.
    pub receive: Percentiles,
    /// The latency prediction.
    pub predict: Percentiles,
    /// Projection on the track and the reference over the horizon.
    pub reference: Percentiles,
    /// Obstacle avoidance: threats, grid, dynamic programme, narrowed borders (0 without it).
    pub avoid: Percentiles,
    /// The horizon plan in the narrowed borders (steps with a threat on the grid; 0 otherwise).
    pub plan: Percentiles,
    /// The NMPC's preparation phase.
    pub prepare: Percentiles,
    /// The NMPC's feedback phase.
    pub feedback: Percentiles,
    /// Handing the command to the link.
    pub send: Percentiles,
    /// The whole step.
    pub step: Percentiles,
    /// From the freshest estimate's datagram leaving the socket to its command leaving the
    /// VCU (steps that used a new estimate).
    pub estimate_in_to_command_out: Percentiles,
}

impl Phases {
    fn new() -> Self {
        Phases {
            receive: Histogram::new(),
            predict: Histogram::new(),
            reference: Histogram::new(),
            avoid: Histogram::new(),
            plan: Histogram::new(),
            prepare: Histogram::new(),
            feedback: Histogram::new(),
            send: Histogram::new(),
            step: Histogram::new(),
            in_to_out: Histogram::new(),
        }
    }
    fn report(&self) -> PhaseReport {
        PhaseReport {
            receive: (&self.receive).into(),
            predict: (&self.predict).into(),
            reference: (&self.reference).into(),
            avoid: (&self.avoid).into(),
            plan: (&self.plan).into(),
            prepare: (&self.prepare).into(),
            feedback: (&self.feedback).into(),
            send: (&self.send).into(),
            step: (&self.step).into(),
            estimate_in_to_command_out: (&self.in_to_out).into(),
        }
    }
}

/// What a step decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// Go on.
    Continue,
    /// The lap count is reached.
    LapsDone,
    /// After [`Service::begin_finish`]: the braking is over, as it says (the run ends).
    Finished(BrakingEnd),
}

/// The report of `vcu run` (the keys of `vcu simulate`'s and the service's own).
#[derive(Debug, serde::Serialize)]
pub struct ServiceReport {
    /// Preset name.
    pub preset: String,
    /// Horizon N.
    #[serde(rename = "N")]
    pub horizon: usize,
    /// "clock" or "estimates".
    pub loop_mode: &'static str,
    /// Car link kind.
    pub link: &'static str,
    /// Laps, E_rr, off-track steps (judged from the estimates), step times.
    #[serde(flatten)]
    pub run: RunReport,
    /// Steps whose work took longer than Ts (the previous command was sent again).
    pub overruns: u64,
    /// Times the watchdog stopped a driving car.
    pub stale_stops: u64,
    /// Steps run while stopped by the watchdog (D = 0 sent).
    pub stopped_steps: u64,
    /// Steps whose latency came from send - capture (clocks not comparable).
    pub clock_fallback_steps: u64,
    /// Latency compensated, ms.
    pub latency_ms: Percentiles,
    /// What arrived on the estimate socket.
    pub datagrams: ReceiveCounters,
    /// The car this VCU drove (`car_id`).
    pub car_id: u32,
    /// Valid estimates of other cars (a race's stream), not used as this car's state.
    pub other_car_estimates: u64,
    /// Phase times, ms.
    pub phases_ms: PhaseReport,
    /// Commands issued.
    pub commands: u64,
    /// The link's counters.
    pub link_stats: LinkStats,
    /// Smallest distance between the car's body and an obstacle's, both as estimated, m (none
    /// without obstacles).
    pub min_gap_m: Option<f64>,
    /// Obstacle avoidance's counters (none when it is off).
    pub avoidance: Option<racecars_control::AvoidStats>,
    /// What went wrong while it ran, each cause with its count (see [`super::alarms`]).
    pub alarms: Vec<crate::alarms::AlarmReport>,
    /// `--web`: steps sent as D = 0 with the e-stop latched.
    pub estop_steps: u64,
    /// `--web`: e-stop requests refused (no or a wrong token).
    pub estop_refused: u64,
    /// `--web`: the longest time from an e-stop request's arrival to the first stop command
    /// after it, ms (none: never latched).
    pub estop_latency_ms: Option<f64>,
    /// `--web`: steps not shown (the snapshot was being read).
    pub web_skipped: u64,
    /// Wall time, s.
    pub wall_time_s: f64,
}

/// The service's state.
pub struct Service<T: Tracker> {
    interval: Option<Interval>,
    socket: Endpoint,
    rx: Receiver,
    challenger: Encoder,
    buf: Vec<u8>,
    reply: Vec<u8>,
    link: LinkGuard,
    /// The control step (controller, estimator, obstacles).
    driver: Driver<T>,
    track: Track,
    car: CarParams,
    watchdog: Watchdog,
    stale_after: f64,
    stats: Option<RunStats>,
    laps: Option<u32>,
    ts: f64,
    start: Instant,
    latest: Option<StateEstimate>,
    latest_rx: f64,
    latest_rx_instant: Instant,
    fresh: bool,
    /// An estimate of this car arrived since the last step.
    arrived: bool,
    car_id: u32,
    other_car_estimates: u64,
    driving: bool,
    last: Command,
    seq: u64,
    phases: Phases,
    latency: Histogram,
    overruns: u64,
    stopped_steps: u64,
    clock_fallbacks: u64,
    preset: String,
    loop_mode: &'static str,
    min_gap: Option<f64>,
    touching: u64,
    alarms: crate::alarms::Alarms,
    outputs: Option<Outputs>,
    estop_steps: u64,
    /// Braking to a standstill after the run's end ([`Service::begin_finish`]).
    finishing: bool,
}

/// `--record` and `--web`: each step is filled once into `scratch` (sized at start), then
/// copied into a recorder's buffer and into the web view's snapshot; neither allocates or
/// waits.
pub struct Outputs {
    /// The recorder (`--record`).
    pub recorder: Option<racecars_telemetry::Recorder<racecars_telemetry::vcu::VcuRecord>>,
    /// The web view (`--web`).
    pub web: Option<crate::web::Publisher>,
    /// For the narrowed borders.
    pub geometry: crate::record::BorderGeometry,
    /// This step's record.
    pub scratch: Box<racecars_telemetry::vcu::VcuRecord>,
}

fn command_record(c: &Command) -> racecars_telemetry::CommandRecord {
    racecars_telemetry::CommandRecord {
        seq: c.seq,
        steering: c.steering,
        duty_cycle: c.duty_cycle,
        estimate_seq: c.estimate_seq,
    }
}

/// The wall clock as a protocol timestamp (ns since the Unix epoch).
pub fn realtime_now() -> Timestamp {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Timestamp(d.as_nanos().min(u128::from(u64::MAX)) as u64)
}

fn secs(a: Instant, b: Instant) -> f64 {
    b.saturating_duration_since(a).as_secs_f64()
}

/// The `--stats-every` interval: its own step-time histogram, cleared at each line.
struct Interval {
    every_s: f64,
    next_s: f64,
    steps: Histogram,
    start_steps: u64,
}

/// What a service needs at start.
pub struct ServiceParts<T: Tracker> {
    /// The estimate input: the bound UDP socket, or a Zenoh endpoint subscribed to the
    /// estimates key.
    pub socket: Endpoint,
    /// The receiver (key, senders).
    pub rx: Receiver,
    /// Writes the challenges to new senders (keyed: same key as `rx`).
    pub challenger: Encoder,
    /// The guarded link.
    pub link: LinkGuard,
    /// The controller.
    pub ctl: Controller<T>,
    /// The track.
    pub track: Track,
    /// The car.
    pub car: CarParams,
    /// Watchdog's stale time, s.
    pub stale_after: f64,
    /// Stop after this many laps.
    pub laps: Option<u32>,
    /// Preset name.
    pub preset: String,
    /// Loop mode name.
    pub loop_mode: &'static str,
    /// Print a `vcu stats:` line every this many seconds.
    pub stats_every_s: Option<f64>,
    /// Record every step and/or show it in the web view.
    pub outputs: Option<Outputs>,
    /// The state estimator.
    pub filter: crate::estimator::StateFilter,
    /// The car this service drives (`car_id`).
    pub car_id: u32,
}

impl<T: Tracker> Service<T> {
    /// The service, not yet running.
    pub fn new(p: ServiceParts<T>) -> Self {
        let ts = p.ctl.tracker().ts();
        let mut driver = Driver::new(p.ctl, p.filter, &p.car);
        // The first driving step starts the controller afresh, as every resumption does.
        driver.hold();
        let now = Instant::now();
        let steer0 = p.car.limits.steering_rad.clamp(0.0);
        let duty0 = p.car.limits.duty_cycle.clamp(0.0);
        Service {
            interval: p.stats_every_s.map(|every_s| Interval {
                every_s,
                next_s: every_s,
                steps: Histogram::new(),
                start_steps: 0,
            }),
            socket: p.socket,
            rx: p.rx,
            challenger: p.challenger,
            buf: vec![0; MAX_DATAGRAM_LEN + 1],
            reply: vec![0; MAX_DATAGRAM_LEN],
            link: p.link,
            driver,
            track: p.track,
            car: p.car,
            watchdog: Watchdog::new(p.stale_after),
            stale_after: p.stale_after,
            stats: None,
            laps: p.laps,
            ts,
            start: now,
            latest: None,
            latest_rx: 0.0,
            latest_rx_instant: now,
            fresh: false,
            arrived: false,
            car_id: p.car_id,
            other_car_estimates: 0,
            driving: false,
            last: Command {
                seq: 0,
                steering: steer0,
                duty_cycle: duty0,
                estimate_seq: 0,
                issue_time: Timestamp(0),
            },
            seq: 0,
            phases: Phases::new(),
            latency: Histogram::new(),
            overruns: 0,
            stopped_steps: 0,
            clock_fallbacks: 0,
            preset: p.preset,
            loop_mode: p.loop_mode,
            min_gap: None,
            touching: 0,
            alarms: crate::alarms::Alarms::default(),
            outputs: p.outputs,
            estop_steps: 0,
            finishing: false,
        }
    }

    /// The run is over (its laps, its duration, a stop asked for): from the next step on, the
    /// car brakes to a standstill along its line instead of the drive being cut (see the module
    /// docs); the steps then end with [`StepEnd::Finished`]. False when there is nothing to
    /// brake, the car not driving (stopped by the watchdog or an e-stop, or not started): the
    /// caller ends at once.
    pub fn begin_finish(&mut self) -> bool {
        if self.finishing {
            return true;
        }
        let (Some(e), true, Some(stats)) = (&self.latest, self.driving, &mut self.stats) else {
            return false;
        };
        let now = secs(self.start, Instant::now());
        let speed = e.vx.hypot(e.vy);
        stats.begin_braking(now, speed);
        self.driver.finish();
        self.finishing = true;
        tracing::info!(
            speed_mps = format!("{speed:.2}"),
            "the run is over: braking to a standstill along the line"
        );
        true
    }

    /// The braking is given up before a standstill (a second stop request): the caller cuts
    /// the motor ([`Service::stop`]). Said loudly.
    pub fn cut_finish(&mut self, why: &str) {
        if !self.finishing {
            return;
        }
        tracing::warn!("{why} while braking to a standstill: the motor is cut (D = 0)");
        if let Some(s) = &mut self.stats {
            s.end_braking(BrakingEnd::Cut);
        }
    }

    /// The outputs, to finish the recording after the last step.
    pub fn take_outputs(&mut self) -> Option<Outputs> {
        self.outputs.take()
    }

    fn web_ref(&self) -> Option<&crate::web::Publisher> {
        self.outputs.as_ref().and_then(|o| o.web.as_ref())
    }

    fn web(&mut self) -> Option<&mut crate::web::Publisher> {
        self.outputs.as_mut().and_then(|o| o.web.as_mut())
    }

    /// Hand this step's record to the recorder and the web view.
    fn emit(&mut self) {
        let Some(o) = self.outputs.as_mut() else {
            return;
        };
        if let Some(rec) = o.recorder.as_mut()
            && let Some(mut slot) = rec.slot()
        {
            slot.copy_from(&o.scratch);
            rec.commit(slot);
        }
        if let Some(w) = o.web.as_mut() {
            let laps = self.stats.as_ref().map_or(&[][..], RunStats::laps);
            let c = self.rx.counters();
            let l = self.link.stats();
            let counters = crate::web::counters(
                self.overruns,
                self.watchdog.stops(),
                self.stopped_steps,
                c.accepted,
                c.received() - c.accepted - c.challenges_received,
                l.sent,
                l.dropped,
                self.estop_steps,
            );
            let scratch = &o.scratch;
            w.publish(|s| {
                s.record.copy_from(scratch);
                s.laps.clear();
                let n = laps.len().min(s.laps.capacity());
                s.laps.extend_from_slice(&laps[..n]);
                s.counters = counters;
            });
        }
    }

    /// Records the step's time and, when an interval is over, prints its `vcu stats:` line
    /// (formatted straight to stderr: no allocation).
    fn interval_stats(&mut self, now: f64, step_s: f64) {
        let steps_total = self.phases.step.count();
        let Some(iv) = self.interval.as_mut() else {
            return;
        };
        iv.steps.record(step_s);
        if now < iv.next_s {
            return;
        }
        let c = self.rx.counters();
        let l = self.link.stats();
        eprintln!(
            "vcu stats: {{\"t_s\":{:.3},\"steps\":{},\"step_p50_ms\":{:.4},\"step_p99_ms\":{:.4},\
             \"step_max_ms\":{:.4},\"overruns\":{},\"stale_stops\":{},\"accepted\":{},\
             \"rejected\":{},\"commands_sent\":{},\"commands_dropped\":{}}}",
            now,
            steps_total - iv.start_steps,
            iv.steps.quantile(0.5) * 1e3,
            iv.steps.quantile(0.99) * 1e3,
            iv.steps.max() * 1e3,
            self.overruns,
            self.watchdog.stops(),
            c.accepted,
            c.received() - c.accepted - c.challenges_received,
            l.sent,
            l.dropped,
        );
        iv.steps.clear();
        iv.start_steps = steps_total;
        while iv.next_s <= now {
            iv.next_s += iv.every_s;
        }
    }

    /// The estimate endpoint, to wait on (`racecars_transport::readable`).
    pub fn socket(&self) -> &Endpoint {
        &self.socket
    }

    /// Sample time, s.
    pub fn ts(&self) -> f64 {
        self.ts
    }

    /// In the `estimates` loop mode, how long to wait for the next estimate before a step runs
    /// anyway: while driving, until the newest estimate turns stale (plus 1 ms), so the stop
    /// goes out as soon as the watchdog calls it and no extra step runs while estimates flow;
    /// while stopped, Ts (the stop command repeats every Ts).
    pub fn idle_timeout(&self) -> std::time::Duration {
        let s = if self.driving {
            let now = secs(self.start, Instant::now());
            (self.latest_rx + self.stale_after - now).max(0.0) + 1e-3
        } else {
            self.ts
        };
        std::time::Duration::from_secs_f64(s)
    }

    /// Take what has arrived without stepping; true when an estimate of this car is among
    /// it (the `estimates` loop steps then, not for another car's estimate).
    pub fn prefetch(&mut self) -> std::io::Result<bool> {
        self.drain()?;
        Ok(self.arrived)
    }

    fn drain(&mut self) -> std::io::Result<()> {
        loop {
            // The UDP endpoint skips the ICMP reports of earlier sends and signals.
            let Some((n, from)) = self.socket.try_recv(&mut self.buf)? else {
                return Ok(());
            };
            let e = match self.rx.try_receive(&self.buf[..n]) {
                Ok((_, Message::StateEstimate(e), _)) if e.car_id == self.car_id => e,
                Ok((_, Message::StateEstimate(_), _)) => {
                    // Another car's estimate of the same stream (a race): its car is
                    // in this car's own estimates' obstacles.
                    self.other_car_estimates += 1;
                    continue;
                }
                Ok(_) => continue,
                Err(rej) => {
                    // A keyed sender not on this session yet: challenge its source.
                    let now = secs(self.start, Instant::now());
                    if let Some(len) =
                        self.rx
                            .answer(&rej, now, &mut self.challenger, &mut self.reply)
                    {
                        // Lost with the socket full: the sender's next datagram asks again.
                        let _ = self.socket.reply(&from, &self.reply[..len]);
                    }
                    continue;
                }
            };
            let at = Instant::now();
            // Freshest by capture time; a newer datagram with an older frame (a second
            // VPU, or a restarted one) does not replace a newer frame.
            let newer = self
                .latest
                .as_ref()
                .is_none_or(|l| !self.arrived || e.capture_time >= l.capture_time);
            // The estimator takes every one, at its capture time on this clock (the
            // EKF puts an out-of-order frame where it belongs).
            let (age, comparable) =
                predict::latency(e.capture_time, e.send_time, realtime_now(), 0.0);
            self.driver.filter_mut().on_estimate_read(
                &e,
                secs(self.start, at),
                comparable.then_some(age),
            );
            if newer {
                self.watchdog.on_estimate(secs(self.start, at), e.status);
                self.latest_rx = secs(self.start, at);
                self.latest_rx_instant = at;
                self.latest = Some(e);
                self.arrived = true;
                self.link.peer_seen(&from);
            }
        }
    }

    /// Send a command; `t` is the step's time (the estimator's command time).
    fn issue(&mut self, t: f64, steering: f64, duty: f64, estimate_seq: u64) -> Command {
        self.seq += 1;
        let cmd = Command {
            seq: self.seq,
            steering,
            duty_cycle: duty,
            estimate_seq,
            issue_time: realtime_now(),
        };
        let sent = self.link.send(&cmd);
        self.last = sent;
        self.driver.on_command(t, sent.steering, sent.duty_cycle);
        sent
    }

    /// Send D = 0 with the steering held (exit).
    pub fn stop(&mut self) {
        let now = secs(self.start, Instant::now());
        self.stop_at(now);
    }

    /// Send D = 0 with the steering held, at the step time `now`.
    fn stop_at(&mut self, now: f64) {
        let d0 = self.car.limits.duty_cycle.clamp(0.0);
        self.issue(now, self.last.steering, d0, 0);
        // Counted now: the stop at exit comes after the last step.
        let at = Instant::now();
        self.check_alarms(at, secs(self.start, at));
    }

    /// One control step.
    pub fn step(&mut self) -> std::io::Result<StepEnd> {
        let t0 = Instant::now();
        self.drain()?;
        self.fresh = std::mem::take(&mut self.arrived);
        let now = secs(self.start, Instant::now());
        let health = self.watchdog.check(now);
        let estop = self.web().is_some_and(|w| w.estop());
        if !estop && let Some(w) = self.web() {
            w.released();
        }
        let t1 = Instant::now();
        self.phases.receive.record(secs(t0, t1));
        let (Some(e), true) = (self.latest.as_ref(), health.may_drive() && !estop) else {
            if self.driving {
                if estop {
                    tracing::warn!("e-stop latched: D = 0, steering held");
                } else {
                    self.alarms.watchdog_stop(t1, now, health.name());
                }
            }
            self.driving = false;
            self.driver.hold();
            self.stopped_steps += 1;
            self.stop_at(now);
            if estop {
                self.estop_steps += 1;
                if let Some(w) = self.web() {
                    w.stop_sent();
                }
            }
            let t2 = Instant::now();
            self.phases.send.record(secs(t1, t2));
            self.phases.step.record(secs(t0, t2));
            self.record_stop(now, [secs(t0, t1), secs(t1, t2), secs(t0, t2)]);
            self.interval_stats(now, secs(t0, t2));
            self.check_alarms(t2, now);
            if self.finishing {
                // The braking after the end is cut as any driving is: D = 0 at once.
                tracing::warn!(
                    "the watchdog or an e-stop stopped the car while it braked to a standstill \
                     after the run's end: D = 0"
                );
                if let Some(s) = &mut self.stats {
                    s.end_braking(BrakingEnd::Cut);
                }
                return Ok(StepEnd::Finished(BrakingEnd::Cut));
            }
            return Ok(StepEnd::Continue);
        };
        if !self.driving {
            // Resuming (or starting): the driver resets the controller (no warm start from
            // before the stop).
            self.driving = true;
            tracing::info!("estimates fresh: driving");
        }
        let measured =
            racecars_control::state_from_estimate(e, self.last.steering, self.last.duty_cycle);
        let frame_seq = e.frame_seq;
        let capture_ns = e.capture_time.0;
        let (lat, comparable) = predict::latency(
            e.capture_time,
            e.send_time,
            realtime_now(),
            secs(self.latest_rx_instant, t1),
        );
        self.clock_fallbacks += u64::from(!comparable);
        self.latency.record(lat);
        self.driver.obstacles_from_list(&e.obstacles);
        let m = self.driver.state(
            now,
            StateInput::Estimated {
                measured: &measured,
                latency_s: lat,
            },
        );
        let t2 = Instant::now();
        self.phases.predict.record(secs(t1, t2));
        let (_, out) = self.driver.drive(now, StateInput::Exact(&m), &self.track);
        let t3 = Instant::now();
        let a = out.answer;
        self.phases.prepare.record(a.prepare_s);
        self.phases.feedback.record(a.feedback_s);
        self.phases.avoid.record(out.avoid.avoid_s);
        self.phases.plan.record(out.avoid.plan_s);
        let reference_s =
            (secs(t2, t3) - a.prepare_s - a.feedback_s - out.avoid.avoid_s - out.avoid.plan_s)
                .max(0.0);
        self.phases.reference.record(reference_s);
        let work = secs(t0, t3);
        let overrun = work > self.ts;
        let sent = if overrun {
            self.overruns += 1;
            let (s, d) = (self.last.steering, self.last.duty_cycle);
            self.issue(now, s, d, self.last.estimate_seq)
        } else {
            self.issue(now, a.steering, a.duty_cycle, frame_seq)
        };
        let t4 = Instant::now();
        self.phases.send.record(secs(t3, t4));
        self.phases.step.record(secs(t0, t4));
        self.interval_stats(now, secs(t0, t4));
        self.check_alarms(t4, now);
        if self.fresh {
            self.phases
                .in_to_out
                .record(secs(self.latest_rx_instant, t4));
        }
        // The run is judged from the state the controller was given (the VCU sees no truth).
        let off = self.body_off_track(&m, out.s);
        if let Some(o) = self.outputs.as_mut() {
            use crate::record as r;
            let st = &mut o.scratch.step;
            st.step = self.phases.step.count() - 1;
            st.t_s = now;
            st.driving = true;
            st.measured = measured.to_array();
            st.latency_s = Some(lat);
            st.state = m.to_array();
            st.frame_seq = frame_seq;
            st.capture_time_ns = capture_ns;
            r::obstacles_into(self.driver.obstacles(), &mut st.obstacles);
            st.overrun = overrun;
            st.command = command_record(&sent);
            st.off_track = off;
            st.truth = None;
            self.driver
                .filter_mut()
                .take_received(&mut st.received, &mut st.received_dropped);
            r::fill_controller(
                &mut o.scratch,
                &o.geometry,
                &self.track,
                self.driver.controller(),
                &out,
            );
            let ph = &mut o.scratch.step.phases_ms;
            ph.receive = secs(t0, t1) * 1e3;
            ph.predict = secs(t1, t2) * 1e3;
            ph.reference = reference_s * 1e3;
            ph.send = secs(t3, t4) * 1e3;
            ph.step = secs(t0, t4) * 1e3;
        }
        self.driver.filter_mut().clear_received();
        let contacts = self.contacts(&m);
        let max_laps = self.laps.map_or(64, |l| l as usize + 1);
        let stats = self
            .stats
            .get_or_insert_with(|| RunStats::new(self.track.length(), now, out.s, max_laps));
        let jumps = stats.jumps();
        let lap = stats.record(
            now,
            out.s,
            out.offset,
            out.e_rr,
            off,
            contacts,
            a.prepare_s + a.feedback_s,
        );
        let jumped = stats.jumps() > jumps;
        let completed = stats.completed_laps();
        self.emit();
        if jumped {
            tracing::warn!(
                s_m = format!("{:.2}", out.s),
                "the car jumped along the track (or its estimates stopped for over {} s): \
                 the lap in progress is void",
                racecars_control::JUMP_GAP_S
            );
        }
        if self.finishing {
            let end = match out.finish {
                FinishPhase::Stopped => BrakingEnd::Stopped,
                FinishPhase::Overdue => BrakingEnd::Overdue,
                _ => return Ok(StepEnd::Continue),
            };
            let b = self.stats.as_mut().and_then(|s| {
                s.end_braking(end);
                s.braking().copied()
            });
            let (t_s, d_m, off) = b.map_or((0.0, 0.0, 0), |b| {
                (b.time_s, b.distance_m, b.off_track_steps)
            });
            if end == BrakingEnd::Stopped {
                tracing::info!(
                    time_s = format!("{t_s:.2}"),
                    distance_m = format!("{d_m:.3}"),
                    off_track_steps = off,
                    "stopped on the line"
                );
            } else {
                tracing::warn!(
                    time_s = format!("{t_s:.2}"),
                    distance_m = format!("{d_m:.3}"),
                    speed_mps = format!("{:.2}", m.vx.hypot(m.vy)),
                    "the braking after the run's end did not reach a standstill within its \
                     time bound: the motor is cut (D = 0)"
                );
            }
            return Ok(StepEnd::Finished(end));
        }
        if let Some(lap) = lap {
            tracing::info!(
                lap = completed,
                time_s = format!("{:.3}", lap.time_s),
                err_mean_cm = format!("{:.2}", lap.err_mean_m * 100.0),
                err_max_cm = format!("{:.2}", lap.err_max_m * 100.0),
                overruns = self.overruns,
                stale_stops = self.watchdog.stops(),
                "lap"
            );
            if self.laps.is_some_and(|l| completed >= l as usize) {
                return Ok(StepEnd::LapsDone);
            }
        }
        Ok(StepEnd::Continue)
    }

    /// Record a stop step (`times`: receive, send and the whole step, s).
    fn record_stop(&mut self, now: f64, times: [f64; 3]) {
        let step = self.phases.step.count() - 1;
        let last = self.last;
        // Where the car was last seen (the view keeps drawing it there); zeros before any
        // estimate. Not a replay input: a stop step's command does not depend on it.
        let seen = self.latest.as_ref().map(|e| {
            (
                racecars_control::state_from_estimate(e, last.steering, last.duty_cycle).to_array(),
                e.frame_seq,
                e.capture_time.0,
            )
        });
        let Some(o) = self.outputs.as_mut() else {
            self.driver.filter_mut().clear_received();
            return;
        };
        let slot = &mut o.scratch;
        let st = &mut slot.step;
        self.driver
            .filter_mut()
            .take_received(&mut st.received, &mut st.received_dropped);
        st.step = step;
        st.t_s = now;
        st.driving = false;
        (st.measured, st.frame_seq, st.capture_time_ns) = seen.unwrap_or(([0.0; 8], 0, 0));
        st.latency_s = None;
        st.state = st.measured;
        st.obstacles.clear();
        st.overrun = false;
        st.command = command_record(&last);
        st.s_m = 0.0;
        st.offset_m = 0.0;
        st.e_rr_m = 0.0;
        st.v_ref_mps = 0.0;
        st.qp_iterations = 0;
        st.fallback = false;
        (st.avoid_active, st.avoid_blocked, st.avoid_stop) = (false, false, false);
        st.finishing = false;
        st.off_track = false;
        st.reference.clear();
        st.predicted.clear();
        st.truth = None;
        st.phases_ms = racecars_telemetry::PhaseTimes {
            receive: times[0] * 1e3,
            send: times[1] * 1e3,
            step: times[2] * 1e3,
            ..Default::default()
        };
        slot.has_grid = false;
        self.emit();
    }

    /// Warn (at most once a second per cause) about what went wrong since the last step.
    fn check_alarms(&mut self, at: Instant, now: f64) {
        let dropped = self.link.stats().dropped;
        let any = self.latest.is_some();
        self.alarms.check(at, now, dropped, self.rx.counters(), any);
    }

    /// Gaps between the car's body and the obstacles' (as estimated): keeps the smallest,
    /// returns the contacts that began this step.
    fn contacts(&mut self, m: &CarMeasurement) -> u64 {
        let car = OrientedBox {
            x: m.x,
            y: m.y,
            yaw: m.yaw,
            length: self.car.body.length_m,
            width: self.car.body.width_m,
        };
        let mut touching = 0u64;
        for (i, o) in self.driver.obstacles().iter().enumerate() {
            let gap = car.distance(&OrientedBox {
                x: o.x,
                y: o.y,
                yaw: o.yaw,
                length: o.length,
                width: o.width,
            });
            self.min_gap = Some(self.min_gap.map_or(gap, |g| g.min(gap)));
            if gap <= 0.0 {
                touching |= 1 << i;
            }
        }
        let new = u64::from((touching & !self.touching).count_ones());
        self.touching = touching;
        new
    }

    fn body_off_track(&self, m: &CarMeasurement, s_hint: f64) -> bool {
        let b = OrientedBox {
            x: m.x,
            y: m.y,
            yaw: m.yaw,
            length: self.car.body.length_m,
            width: self.car.body.width_m,
        };
        b.corners().iter().any(|c| {
            let pr = self.track.project(Vec2::new(c[0], c[1]), Some(s_hint));
            pr.offset > self.track.width_right(pr.s) || -pr.offset > self.track.width_left(pr.s)
        })
    }

    /// The report so far.
    pub fn report(&self) -> ServiceReport {
        let run = match &self.stats {
            Some(s) => s.report(),
            None => RunStats::new(self.track.length(), 0.0, 0.0, 1).report(),
        };
        ServiceReport {
            car_id: self.car_id,
            other_car_estimates: self.other_car_estimates,
            preset: self.preset.clone(),
            horizon: self.driver.controller().tracker().horizon(),
            loop_mode: self.loop_mode,
            link: self.link.kind(),
            run,
            overruns: self.overruns,
            stale_stops: self.watchdog.stops(),
            stopped_steps: self.stopped_steps,
            clock_fallback_steps: self.clock_fallbacks,
            latency_ms: (&self.latency).into(),
            datagrams: *self.rx.counters(),
            phases_ms: self.phases.report(),
            commands: self.seq,
            link_stats: self.link.stats(),
            min_gap_m: self.min_gap,
            avoidance: self.driver.controller().avoidance().map(|a| *a.stats()),
            alarms: self.alarms.report(),
            estop_steps: self.estop_steps,
            estop_refused: self.web_ref().map_or(0, |w| w.refused()),
            estop_latency_ms: self.web_ref().and_then(|w| w.estop_latency_ms()),
            web_skipped: self.web_ref().map_or(0, |w| w.skipped()),
            wall_time_s: self.start.elapsed().as_secs_f64(),
        }
    }
}
