//! The simulator's sockets and its two clocks.

use crate::{Args, ClockMode, Mode};
use anyhow::{Context, Result};
use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Message, ReceiveCounters, Receiver};
use racecars_simulator::{SimStats, World};
use socket2::{Domain, Protocol, Socket, Type};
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
    /// What arrived on the command socket.
    pub received: ReceiveCounters,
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
        Ok(())
    }
}

/// The running simulator.
pub struct Service {
    world: World,
    socket: UdpSocket,
    send_to: SocketAddr,
    encoder: Encoder,
    receiver: Receiver,
    mode: Mode,
    clock: ClockMode,
    truth_period: f64,
    next_truth: f64,
    duration: Option<f64>,
    laps: Option<u32>,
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
    let socket = Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    // Room for a burst of commands while the world integrates.
    let _ = socket.set_recv_buffer_size(1 << 20);
    socket
        .bind(&addr.into())
        .with_context(|| format!("binding {addr}"))?;
    Ok(socket.into())
}

impl Service {
    /// Bind the command socket and prepare the log.
    pub fn new(args: &Args, world: World, key: Option<Key>) -> Result<Self> {
        let socket = bind(args.listen)?;
        let local = socket.local_addr()?;
        // Tests and scripts read this line to find an ephemeral port.
        eprintln!(
            "racecars-sim: listening on {local}, sending to {}",
            args.send_to
        );
        let log = match &args.log {
            Some(p) => {
                let f = std::fs::File::create(p)
                    .with_context(|| format!("creating log {}", p.display()))?;
                let mut w = std::io::BufWriter::new(f);
                writeln!(
                    w,
                    "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,yaw_rate_radps,steering_rad,duty_cycle,s_m,offset_m,off_track,wall_s"
                )?;
                Some(w)
            }
            None => None,
        };
        install_signal_handlers();
        Ok(Service {
            world,
            socket,
            send_to: args.send_to,
            encoder: Encoder::with_random_sender(key.clone()),
            receiver: Receiver::new(key, 16),
            mode: args.mode,
            clock: args.clock,
            truth_period: 1.0 / args.truth_rate,
            next_truth: 0.0,
            duration: args.duration,
            laps: args.laps,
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
            || self
                .laps
                .is_some_and(|n| self.world.stats().lap_times_s.len() >= n as usize)
    }

    fn send(&mut self, msg: &Message) -> Result<()> {
        let n = self.encoder.encode(msg, &mut self.buf)?;
        // A VCU that is not up yet refuses on loopback (ECONNREFUSED from a previous send):
        // not an error for a simulator, which goes on publishing.
        match self.socket.send_to(&self.buf[..n], self.send_to) {
            Ok(_) => self.published += 1,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
            Err(e) => return Err(e).context("sending"),
        }
        Ok(())
    }

    /// Publish what is due now; returns whether anything went out.
    fn publish_due(&mut self) -> Result<bool> {
        let mut any = false;
        match self.mode {
            Mode::FakeVpu => {
                while let Some(est) = self.world.pop_estimate() {
                    self.send(&Message::StateEstimate(est))?;
                    any = true;
                }
            }
            Mode::Truth => {
                if self.world.time() + 1e-9 >= self.next_truth {
                    let truth = self.world.truth();
                    self.send(&Message::Truth(truth))?;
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
            let c = self.world.car();
            let (s, off) = self.world.car_on_track();
            writeln!(
                w,
                "{:.4},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.5},{},{:.6}",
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
                u8::from(self.world.is_off_track()),
                // The wall clock (Unix epoch, s): to line the log up with other processes.
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0.0, |d| d.as_secs_f64())
            )?;
        }
        Ok(())
    }

    /// Wait up to `timeout` for datagrams; hand every accepted Command to the world at
    /// `at_time()` (called per datagram). Returns the number of commands taken.
    fn receive(&mut self, timeout: Duration, realtime_start: Option<Instant>) -> Result<u32> {
        let mut taken = 0;
        let mut rx = [0u8; 2048];
        self.socket
            .set_read_timeout(Some(timeout.max(Duration::from_micros(100))))?;
        loop {
            match self.socket.recv_from(&mut rx) {
                Ok((n, from)) => {
                    if let Some(start) = realtime_start {
                        self.world.advance_to(start.elapsed().as_secs_f64());
                    }
                    match self.receiver.try_receive(&rx[..n]) {
                        Ok((_, Message::Command(cmd), _)) => {
                            self.world.command(&cmd);
                            taken += 1;
                        }
                        // The VCU's challenge to the fake VPU's estimates (keyed runs).
                        Ok((_, Message::Challenge(c), _)) => {
                            self.encoder.take_challenge(&c);
                        }
                        Ok(_) => {}
                        Err(rej) => {
                            // A keyed VCU link not on this session yet: challenge it.
                            let now = self.wall.elapsed().as_secs_f64();
                            if let Some(len) =
                                self.receiver
                                    .answer(&rej, now, &mut self.encoder, &mut self.reply)
                            {
                                let _ = self.socket.send_to(&self.reply[..len], from);
                            }
                        }
                    }
                    // After the first datagram, take whatever else is queued without waiting.
                    self.socket.set_nonblocking(true)?;
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                            | std::io::ErrorKind::ConnectionRefused
                    ) =>
                {
                    break;
                }
                Err(e) => return Err(e).context("receiving commands"),
            }
        }
        self.socket.set_nonblocking(false)?;
        Ok(taken)
    }

    /// Run until the duration, the lap count or a signal ends it.
    pub fn run(mut self) -> Result<Summary> {
        let wall = Instant::now();
        match self.clock {
            ClockMode::Realtime => self.run_realtime(wall)?,
            ClockMode::Lockstep => self.run_lockstep()?,
        }
        if let Some(w) = &mut self.log {
            w.flush()?;
        }
        Ok(Summary {
            sim_time_s: self.world.time(),
            wall_time_s: wall.elapsed().as_secs_f64(),
            completed_laps: self.world.stats().lap_times_s.len(),
            stats: self.world.stats().clone(),
            published: self.published,
            dropped_frames: self.world.dropped_frames(),
            lockstep_timeouts: self.lockstep_timeouts,
            received: *self.receiver.counters(),
        })
    }

    fn run_realtime(&mut self, start: Instant) -> Result<()> {
        while !self.finished() {
            self.world.advance_to(start.elapsed().as_secs_f64());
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

    fn run_lockstep(&mut self) -> Result<()> {
        while !self.finished() {
            let mut next = self.next_publication();
            if let Some(d) = self.duration {
                next = next.min(d);
            }
            let before = self.world.time();
            self.world.advance_to(next);
            if self.finished() {
                break;
            }
            if self.publish_due()? {
                let deadline = Instant::now() + self.lockstep_timeout;
                let mut taken = 0;
                while taken == 0 && !STOP.load(Ordering::SeqCst) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        self.lockstep_timeouts += 1;
                        break;
                    }
                    taken = self.receive(left.min(Duration::from_millis(50)), None)?;
                }
            } else if self.world.time() <= before {
                // advance_to stops at whole plant steps: make sure time moves on.
                self.world.step();
            }
        }
        Ok(())
    }
}
