//! The simulator's sockets and its two clocks.

use crate::{Args, ClockMode, Mode};
use anyhow::{Context, Result};
use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Message, ReceiveCounters, Receiver};
use racecars_simulator::race::Phase;
use racecars_simulator::{RaceConfig, RaceDirector, RaceResult, SimStats, World};
use racecars_transport::{Endpoint, Transport, UdpEndpoint, Wire};
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// SIGINT and SIGTERM end the run cleanly, with the summary printed.
fn install_signal_handlers() {
    let handler = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
    }
}

/// What the run did, printed at exit.
#[derive(Debug, serde::Serialize)]
pub struct Summary {
    /// Simulation time reached, s.
    pub sim_time_s: f64,
    /// Wall time taken, s.
    pub wall_time_s: f64,
    /// Completed laps.
    pub completed_laps: usize,
    /// The plant's counters.
    #[serde(flatten)]
    pub stats: SimStats,
    /// Datagrams published (estimates or truth).
    pub published: u64,
    /// Frames the fake VPU dropped on purpose (dropout setting).
    pub dropped_frames: u64,
    /// Lock-step waits that timed out without a command.
    pub lockstep_timeouts: u64,
    /// What arrived on the command sockets (all cars).
    pub received: ReceiveCounters,
    /// With several cars: each car's counters (car 0's are also the flattened ones above).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub cars: Vec<CarSummary>,
    /// `--race-laps`: the race director's result.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub race: Option<RaceResult>,
}

/// One car's counters in a run of several.
#[derive(Debug, serde::Serialize)]
pub struct CarSummary {
    /// The car's id.
    pub id: u32,
    /// Its counters.
    #[serde(flatten)]
    pub stats: SimStats,
    /// Lock-step waits for its command that timed out.
    pub lockstep_timeouts: u64,
}

impl Summary {
    /// A table for people, or JSON for machines, on stdout.
    pub fn print(&self, json: bool) -> Result<()> {
        let mut out = std::io::stdout().lock();
        if json {
            serde_json::to_writer_pretty(&mut out, self)?;
            writeln!(out)?;
            return Ok(());
        }
        writeln!(out, "racecars-sim summary")?;
        if !self.cars.is_empty() {
            writeln!(out, "  (the car's rows are car 0's; every car's below)")?;
        }
        let rows: [(&str, String); 13] = [
            ("simulation time", format!("{:.3} s", self.sim_time_s)),
            ("wall time", format!("{:.3} s", self.wall_time_s)),
            ("completed laps", self.completed_laps.to_string()),
            (
                "lap times",
                self.stats
                    .lap_times_s
                    .iter()
                    .map(|t| format!("{t:.3} s"))
                    .collect::<Vec<_>>()
                    .join(", "),
            ),
            (
                "off-track plant steps",
                self.stats.off_track_steps.to_string(),
            ),
            ("off-track events", self.stats.off_track_events.to_string()),
            ("collisions", self.stats.collisions.to_string()),
            (
                "min gap to obstacles",
                self.stats
                    .min_gap_m
                    .map_or("- (no obstacles)".to_string(), |g| format!("{g:.3} m")),
            ),
            (
                "max lateral offset",
                format!("{:.3} m", self.stats.max_lateral_offset_m),
            ),
            (
                "commands taken / rejected",
                format!("{} / {}", self.stats.commands, self.stats.commands_rejected),
            ),
            ("failsafe events", self.stats.failsafe_events.to_string()),
            (
                "published",
                format!(
                    "{} ({} frames dropped)",
                    self.published, self.dropped_frames
                ),
            ),
            (
                "datagrams in: dup / stale / bad",
                format!(
                    "{} / {} / {}",
                    self.received.duplicates,
                    self.received.stale,
                    self.received.decode_errors()
                ),
            ),
        ];
        for (k, v) in rows {
            writeln!(out, "  {k:<32} {v}")?;
        }
        if self.race.is_none() && !self.cars.is_empty() {
            writeln!(
                out,
                "  car  laps  off-track steps  contacts  lockstep timeouts"
            )?;
            for c in &self.cars {
                writeln!(
                    out,
                    "  {:>3}  {:>4}  {:>15}  {:>8}  {:>17}",
                    c.id,
                    c.stats.lap_times_s.len(),
                    c.stats.off_track_steps,
                    c.stats.collisions,
                    c.lockstep_timeouts
                )?;
            }
        }
        if let Some(r) = &self.race {
            r.write_table(&mut out)?;
        }
        Ok(())
    }
}

/// One car's command input: its endpoint (a UDP socket, or a Zenoh subscription to the
/// car's command key), receiver and lock-step bookkeeping.
struct CarInput {
    endpoint: Endpoint,
    receiver: Receiver,
    /// Its VCU answered lately (lock-step waits for it); false after a wait for it timed out,
    /// true again at its next command.
    live: bool,
    /// Commands taken since the last publication.
    taken: u32,
    lockstep_timeouts: u64,
}

/// One destination of the published datagrams, with its own encoder (a keyed receiver has a
/// session of its own).
struct Destination {
    to: Dest,
    encoder: Encoder,
}

/// Where a destination's datagrams go.
enum Dest {
    /// Sent from car 0's socket to this address (`--send-to`).
    Udp(SocketAddr),
    /// Put on this endpoint's publish key (the estimates or the truth key): one publication
    /// reaches every subscriber.
    #[cfg(feature = "zenoh")]
    Endpoint(Box<Endpoint>),
}

/// The running simulator.
pub struct Service {
    world: World,
    inputs: Vec<CarInput>,
    destinations: Vec<Destination>,
    mode: Mode,
    clock: ClockMode,
    truth_period: f64,
    next_truth: f64,
    duration: Option<f64>,
    laps: Option<u32>,
    director: Option<RaceDirector>,
    lockstep_timeout: Duration,
    log: Option<std::io::BufWriter<std::fs::File>>,
    buf: Vec<u8>,
    /// Challenges to a keyed VCU link are written here.
    reply: Vec<u8>,
    /// The challenges' clock.
    wall: Instant,
    published: u64,
    lockstep_timeouts: u64,
}

fn bind(addr: SocketAddr) -> Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    // Room for a burst of commands while the world integrates.
    let _ = socket.set_recv_buffer_size(1 << 20);
    socket
        .bind(&addr.into())
        .with_context(|| format!("binding {addr}"))?;
    Ok(socket.into())
}

/// How long a wait on Zenoh endpoints sleeps between looks at their queues (they have no
/// file descriptor to poll together).
const ZENOH_POLL: Duration = Duration::from_micros(200);

impl CarInput {
    fn new(endpoint: Endpoint, key: Option<Key>) -> Self {
        CarInput {
            endpoint,
            receiver: Receiver::new(key, 16),
            live: true,
            taken: 0,
            lockstep_timeouts: 0,
        }
    }
}

/// The std socket of a UDP endpoint (the simulator's UDP paths only see UDP endpoints).
fn udp_socket(e: &Endpoint) -> &UdpSocket {
    match e {
        Endpoint::Udp(u) => u.socket(),
        #[cfg(feature = "zenoh")]
        Endpoint::Zenoh(_) => unreachable!("a UDP path given a Zenoh endpoint"),
    }
}

impl Service {
    /// Bind the command sockets (one per car) and prepare the log.
    pub fn new(args: &Args, world: World, race: &RaceConfig, key: Option<Key>) -> Result<Self> {
        let n = world.car_count();
        let wire = args.transport.open("racecars-sim")?;
        let mut inputs = Vec::with_capacity(n);
        let destinations: Vec<Destination> = match wire {
            Wire::Udp => {
                for k in 0..n {
                    let mut addr = args.listen;
                    if addr.port() != 0 {
                        let port = usize::from(addr.port()) + k;
                        anyhow::ensure!(
                            port <= usize::from(u16::MAX),
                            "--listen {}: car {k}'s port {port} is beyond 65535",
                            args.listen
                        );
                        addr.set_port(port as u16);
                    }
                    let socket = bind(addr)?;
                    inputs.push(CarInput::new(
                        UdpEndpoint::from_std(socket, None)?.into(),
                        key.clone(),
                    ));
                }
                let local = udp_socket(&inputs[0].endpoint).local_addr()?;
                let to: Vec<String> = args.send_to.iter().map(|a| a.to_string()).collect();
                // Tests and scripts read this line to find an ephemeral port.
                eprintln!(
                    "racecars-sim: listening on {local}, sending to {}",
                    to.join(", ")
                );
                for (k, c) in inputs.iter().enumerate().skip(1) {
                    eprintln!(
                        "racecars-sim: car {k} listening on {}",
                        udp_socket(&c.endpoint).local_addr()?
                    );
                }
                args.send_to
                    .iter()
                    .map(|&addr| Destination {
                        to: Dest::Udp(addr),
                        encoder: Encoder::with_random_sender(key.clone()),
                    })
                    .collect()
            }
            #[cfg(feature = "zenoh")]
            Wire::Zenoh(session, keys) => {
                for k in 0..n {
                    let sub = keys.command(k as u32);
                    let e = session
                        .endpoint(&keys, None, Some(&sub))
                        .with_context(|| format!("car {k}'s command endpoint"))?;
                    eprintln!("racecars-sim: car {k} commands on zenoh {sub}");
                    inputs.push(CarInput::new(e.into(), key.clone()));
                }
                let publish = match args.mode {
                    Mode::FakeVpu => keys.estimates(),
                    Mode::Truth => keys.truth(),
                };
                let e = session
                    .endpoint(&keys, Some(&publish), None)
                    .context("the publication endpoint")?;
                eprintln!("racecars-sim: publishing on zenoh {publish}");
                vec![Destination {
                    to: Dest::Endpoint(Box::new(e.into())),
                    encoder: Encoder::with_random_sender(key.clone()),
                }]
            }
        };
        let log = match &args.log {
            Some(p) => {
                let f = std::fs::File::create(p)
                    .with_context(|| format!("creating log {}", p.display()))?;
                let mut w = std::io::BufWriter::new(f);
                writeln!(
                    w,
                    "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,yaw_rate_radps,steering_rad,duty_cycle,s_m,offset_m,off_track,wall_s,car"
                )?;
                Some(w)
            }
            None => None,
        };
        install_signal_handlers();
        let mut world = world;
        let director = args
            .race_laps
            .map(|laps| RaceDirector::new(race, laps, &mut world));
        Ok(Service {
            world,
            inputs,
            destinations,
            mode: args.mode,
            clock: args.clock,
            truth_period: 1.0 / args.truth_rate,
            next_truth: 0.0,
            duration: args.duration,
            laps: args.laps,
            director,
            lockstep_timeout: Duration::from_millis(args.lockstep_timeout_ms),
            log,
            buf: vec![0; MAX_DATAGRAM_LEN],
            reply: vec![0; MAX_DATAGRAM_LEN],
            wall: Instant::now(),
            published: 0,
            lockstep_timeouts: 0,
        })
    }

    fn next_publication(&self) -> f64 {
        match self.mode {
            Mode::FakeVpu => self.world.next_estimate_event(),
            Mode::Truth => self.next_truth,
        }
    }

    fn finished(&self) -> bool {
        STOP.load(Ordering::SeqCst)
            || self.duration.is_some_and(|d| self.world.time() >= d - 1e-9)
            || self.director.as_ref().is_some_and(|d| d.is_finished())
            || self.laps.is_some_and(|n| {
                (0..self.world.car_count())
                    .all(|k| self.world.car_stats(k).lap_times_s.len() >= n as usize)
            })
    }

    /// Integrate to `t`, with the race director watching every plant step.
    fn advance_to(&mut self, t: f64) {
        let Some(d) = &mut self.director else {
            self.world.advance_to(t);
            return;
        };
        let dt = self.world.dt();
        while self.world.time() + 0.5 * dt <= t && !d.is_finished() {
            self.world.step();
            d.update(&mut self.world);
        }
        for e in d.take_events() {
            tracing::info!("{e}");
        }
    }

    fn step_once(&mut self) {
        self.world.step();
        if let Some(d) = &mut self.director {
            d.update(&mut self.world);
        }
    }

    fn send(&mut self, msg: &Message) -> Result<()> {
        for d in &mut self.destinations {
            let n = d.encoder.encode(msg, &mut self.buf)?;
            let sent = match &d.to {
                Dest::Udp(addr) => udp_socket(&self.inputs[0].endpoint)
                    .send_to(&self.buf[..n], addr)
                    .map(|_| ()),
                // Nobody subscribed yet is a lost datagram, as for UDP.
                #[cfg(feature = "zenoh")]
                Dest::Endpoint(e) => e.send(&self.buf[..n]),
            };
            // A VCU that is not up yet refuses on loopback (ECONNREFUSED from a previous
            // send): not an error for a simulator, which goes on publishing.
            match sent {
                Ok(()) => self.published += 1,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::WouldBlock
                    ) => {}
                Err(e) => return Err(e).context("sending"),
            }
        }
        Ok(())
    }

    /// Publish what is due now; returns whether anything was due. Before a race's lights go
    /// out nothing is sent (the VCUs, seeing no car, send D = 0 and start afresh at the
    /// lights, as if released by them: a VCU that drove a held car would start with its
    /// estimator believing it had moved); a publication still counts, so lock-step waits
    /// for the VCUs' commands, which tell the director they are up.
    fn publish_due(&mut self) -> Result<bool> {
        let mut any = false;
        let holding = self
            .director
            .as_ref()
            .is_some_and(|d| matches!(d.phase(), Phase::Grid | Phase::Lights { .. }));
        match self.mode {
            Mode::FakeVpu => {
                while let Some(est) = self.world.pop_estimate() {
                    if !holding {
                        self.send(&Message::StateEstimate(est))?;
                    }
                    any = true;
                }
            }
            Mode::Truth => {
                // No fake-VPU estimates in this mode: not counted as dropped frames.
                while self.world.pop_estimate().is_some() {}
                if self.world.time() + 1e-9 >= self.next_truth {
                    if !holding {
                        let truth = self.world.truth();
                        self.send(&Message::Truth(truth))?;
                    }
                    self.next_truth += self.truth_period;
                    any = true;
                }
            }
        }
        if any {
            self.write_log()?;
        }
        Ok(any)
    }

    fn write_log(&mut self) -> Result<()> {
        if let Some(w) = &mut self.log {
            // The wall clock (Unix epoch, s): to line the log up with other processes.
            let wall = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            for k in 0..self.world.car_count() {
                let c = self.world.car_state(k);
                let (s, off) = self.world.car_k_on_track(k);
                writeln!(
                    w,
                    "{:.4},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.5},{},{:.6},{k}",
                    self.world.time(),
                    c.x,
                    c.y,
                    c.yaw,
                    c.vx,
                    c.vy,
                    c.yaw_rate,
                    c.steering,
                    c.duty_cycle,
                    s,
                    off,
                    u8::from(self.world.is_car_off_track(k)),
                    wall
                )?;
            }
        }
        Ok(())
    }

    /// Take every datagram queued on car `k`'s endpoint; hand each accepted Command to the
    /// world (in real time at the elapsed wall time since `realtime_start`). Returns how many
    /// datagrams it took.
    fn drain(&mut self, k: usize, realtime_start: Option<Instant>) -> Result<usize> {
        let mut rx = [0u8; 2048];
        let mut taken = 0;
        loop {
            let Some((n, from)) = self.inputs[k]
                .endpoint
                .try_recv(&mut rx)
                .context("receiving commands")?
            else {
                return Ok(taken);
            };
            taken += 1;
            if let Some(start) = realtime_start {
                let t = start.elapsed().as_secs_f64();
                self.advance_to(t);
            }
            let input = &mut self.inputs[k];
            match input.receiver.try_receive(&rx[..n]) {
                Ok((_, Message::Command(cmd), _)) => {
                    self.world.command_car(k, &cmd);
                    input.taken += 1;
                    if !input.live {
                        tracing::info!("car {k}: commands again");
                    }
                    input.live = true;
                    if let Some(d) = &mut self.director {
                        d.on_command(k);
                    }
                }
                // The VCU's challenge to the fake VPU's estimates (keyed runs): the
                // encoder whose sender id it names takes it.
                Ok((_, Message::Challenge(c), _)) => {
                    for d in &mut self.destinations {
                        d.encoder.take_challenge(&c);
                    }
                }
                Ok(_) => {}
                Err(rej) => {
                    // A keyed VCU link not on this session yet: challenge it.
                    let now = self.wall.elapsed().as_secs_f64();
                    let enc = &mut self.destinations[0].encoder;
                    if let Some(len) = input.receiver.answer(&rej, now, enc, &mut self.reply) {
                        let _ = input.endpoint.reply(&from, &self.reply[..len]);
                    }
                }
            }
        }
    }

    /// Zenoh: the VCUs' challenges to the published estimates arrive on the publication
    /// endpoint's reply key, not on a car's command key.
    #[cfg(feature = "zenoh")]
    fn take_publication_challenges(&mut self) -> Result<usize> {
        let mut taken = 0;
        for d in &mut self.destinations {
            let mut rx = [0u8; 2048];
            let Dest::Endpoint(e) = &d.to else { continue };
            while let Some((n, _)) = e.try_recv(&mut rx).context("receiving challenges")? {
                taken += 1;
                let _ = d.encoder.take_challenge_datagram(&rx[..n]);
            }
        }
        Ok(taken)
    }

    /// Wait up to `timeout` for a datagram on any car's socket, then take everything queued.
    fn receive(&mut self, timeout: Duration, realtime_start: Option<Instant>) -> Result<()> {
        if !matches!(self.inputs[0].endpoint, Endpoint::Udp(_)) {
            return self.receive_polling(timeout, realtime_start);
        }
        use std::os::fd::AsRawFd;
        let mut fds = [libc::pollfd {
            fd: -1,
            events: 0,
            revents: 0,
        }; racecars_protocol::MAX_CARS];
        let n = self.inputs.len();
        for (f, c) in fds.iter_mut().zip(&self.inputs) {
            f.fd = udp_socket(&c.endpoint).as_raw_fd();
            f.events = libc::POLLIN;
        }
        let ms = timeout.as_secs_f64() * 1e3;
        let ms = if timeout.is_zero() {
            0
        } else {
            ms.ceil().max(1.0) as libc::c_int
        };
        // SAFETY: `fds` holds `n` initialised pollfd entries for sockets this service owns.
        let r = unsafe { libc::poll(fds.as_mut_ptr(), n as libc::nfds_t, ms) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e).context("waiting for commands");
            }
        }
        for k in 0..n {
            self.drain(k, realtime_start)?;
        }
        Ok(())
    }

    /// Without Zenoh, no publication endpoint.
    #[cfg(not(feature = "zenoh"))]
    fn take_publication_challenges(&mut self) -> Result<usize> {
        Ok(0)
    }

    /// [`Service::receive`] for endpoints without a file descriptor (Zenoh): look at every
    /// queue, and sleep [`ZENOH_POLL`] between looks until something came or `timeout` passed.
    fn receive_polling(
        &mut self,
        timeout: Duration,
        realtime_start: Option<Instant>,
    ) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut taken = self.take_publication_challenges()?;
            for k in 0..self.inputs.len() {
                taken += self.drain(k, realtime_start)?;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if taken > 0 || left.is_zero() || STOP.load(Ordering::SeqCst) {
                return Ok(());
            }
            std::thread::sleep(left.min(ZENOH_POLL));
        }
    }

    /// Run until the duration, the lap count, the race's end or a signal ends it.
    pub fn run(mut self) -> Result<Summary> {
        let wall = Instant::now();
        match self.clock {
            ClockMode::Realtime => {
                // The plant and the fake VPU ahead of ordinary work (see
                // racecars_transport::priority).
                match racecars_transport::priority::prefer_this_thread("racecars-sim") {
                    Ok(done) => tracing::info!("{done}"),
                    Err(why) => tracing::warn!("{why}"),
                }
                self.run_realtime(wall)?
            }
            ClockMode::Lockstep => self.run_lockstep()?,
        }
        if let Some(w) = &mut self.log {
            w.flush()?;
        }
        let mut received = ReceiveCounters::default();
        for c in &self.inputs {
            received.add(c.receiver.counters());
        }
        let n = self.world.car_count();
        Ok(Summary {
            sim_time_s: self.world.time(),
            wall_time_s: wall.elapsed().as_secs_f64(),
            completed_laps: self.world.stats().lap_times_s.len(),
            stats: self.world.stats().clone(),
            published: self.published,
            dropped_frames: self.world.dropped_frames(),
            lockstep_timeouts: self.lockstep_timeouts,
            received,
            cars: if n > 1 {
                (0..n)
                    .map(|k| CarSummary {
                        id: k as u32,
                        stats: self.world.car_stats(k).clone(),
                        lockstep_timeouts: self.inputs[k].lockstep_timeouts,
                    })
                    .collect()
            } else {
                Vec::new()
            },
            race: self.director.as_ref().map(|d| d.result(&self.world)),
        })
    }

    fn run_realtime(&mut self, start: Instant) -> Result<()> {
        while !self.finished() {
            self.advance_to(start.elapsed().as_secs_f64());
            self.publish_due()?;
            let mut next = self.next_publication();
            if let Some(d) = self.duration {
                next = next.min(d);
            }
            let wait = (next - start.elapsed().as_secs_f64()).clamp(0.0, 0.05);
            self.receive(Duration::from_secs_f64(wait), Some(start))?;
        }
        Ok(())
    }

    /// Lock-step: after each publication, wait until every live car's VCU has sent a
    /// command (at most `--lockstep-timeout-ms`). A car whose VCU did not answer in time is
    /// no longer waited for (its receiver failsafe stops it) until it sends again, so one
    /// dead VCU does not slow the others' race to one step per timeout.
    fn run_lockstep(&mut self) -> Result<()> {
        while !self.finished() {
            let mut next = self.next_publication();
            if let Some(d) = self.duration {
                next = next.min(d);
            }
            let before = self.world.time();
            self.advance_to(next);
            if self.finished() {
                break;
            }
            for c in &mut self.inputs {
                c.taken = 0;
            }
            if self.publish_due()? {
                let deadline = Instant::now() + self.lockstep_timeout;
                loop {
                    if STOP.load(Ordering::SeqCst) {
                        break;
                    }
                    let waiting = self.inputs.iter().any(|c| c.live && c.taken == 0);
                    if !waiting && self.inputs.iter().any(|c| c.taken > 0) {
                        break;
                    }
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        self.lockstep_timeouts += 1;
                        let several = self.inputs.len() > 1;
                        for (k, c) in self.inputs.iter_mut().enumerate() {
                            if c.taken == 0 && c.live {
                                c.lockstep_timeouts += 1;
                                if several {
                                    tracing::warn!(
                                        "car {k}: no command within the lock-step timeout: \
                                         no longer waited for until it sends again"
                                    );
                                }
                                c.live = false;
                            }
                        }
                        break;
                    }
                    self.receive(left.min(Duration::from_millis(50)), None)?;
                }
            } else if self.world.time() <= before {
                // advance_to stops at whole plant steps: make sure time moves on.
                self.step_once();
            }
        }
        Ok(())
    }
}
