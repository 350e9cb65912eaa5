//! The car link: where the VCU's Commands go. One trait, three kinds.
//!
//! - `sim`: each Command as a datagram (the protocol crate's format) to `racecars-sim`.
//! - `serial`: each Command as an 8-byte frame on a tty such as `/dev/rfcomm0` (a Bluetooth
//!   serial port bound to the car's radio module). The frame, for firmware authors:
//!
//!   | offset | size | field | value |
//!   |---:|---:|---|---|
//!   | 0 | 1 | start | `A5` |
//!   | 1 | 1 | sequence | `u8`, +1 per frame, wrapping |
//!   | 2 | 2 | steering | `i16` LE, `round(trim + counts_per_rad * steering_rad)`, clamped to ±limit |
//!   | 4 | 2 | throttle | `i16` LE, `round(counts_per_duty * duty_cycle)`; 0 = motor off |
//!   | 6 | 2 | CRC-16 | LE, CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over bytes 1..=5 |
//!
//!   (`racecars_protocol::carlink` has the full reference and a streaming parser.) The
//!   calibration is `[link.serial.calibration]` in the VCU config. When the port goes away
//!   (write error), the link reopens it with exponential backoff (`backoff_min_s` doubling up
//!   to `backoff_max_s`) and drops the commands of the steps in between: nothing is queued, so
//!   the first frame after a reconnect is the command of the step that reconnected (the
//!   current command, or a stop while the watchdog holds the car), never a stale one.
//!   Opening the port happens on the control thread; an rfcomm device that connects on open
//!   may block that step (a known limit: counted as an overrun).
//! - `dry-run`: logs each command at debug level, sends nothing.
//!
//! Every Command is checked again before it leaves ([`LinkGuard`]): a non-finite value is a
//! stop (steering 0, D = 0), and both values are clamped into the car's bounds.

use racecars_model::Limits;
use racecars_protocol::carlink::{Calibration, Frame};
use racecars_protocol::{Command, Encoder, Key, MAX_DATAGRAM_LEN, Message};
use racecars_transport::Peer;
#[cfg(feature = "zenoh")]
use racecars_transport::{Endpoint, Transport};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What a link did, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Commands handed on (datagrams or frames written in full).
    pub sent: u64,
    /// Commands dropped: no port, the peer refused, or a full buffer.
    pub dropped: u64,
    /// Times the serial port was reopened after it went away.
    pub reconnects: u64,
    /// Commands corrected by the guard (non-finite or out of bounds).
    pub corrected: u64,
    /// Challenges taken (the `sim` link, keyed: one per simulator session).
    pub challenges: u64,
}

/// A car link: hand on one Command now, without blocking for long.
pub trait CarLink {
    /// Send `cmd` (already checked by [`LinkGuard`]); returns whether it went out.
    fn send(&mut self, cmd: &Command) -> bool;
    /// The estimates' source address, for links that answer to it.
    fn peer_seen(&mut self, _from: &Peer) {}
    /// Counters.
    fn stats(&self) -> LinkStats;
    /// The kind's name.
    fn kind(&self) -> &'static str;
}

/// A Command made safe for the car: a non-finite value means stop; values clamped into bounds.
pub fn sanitize(cmd: &Command, lim: &Limits) -> (Command, bool) {
    let mut c = *cmd;
    if !(c.steering.is_finite() && c.duty_cycle.is_finite()) {
        c.steering = 0.0;
        c.duty_cycle = 0.0;
    }
    c.steering = lim.steering_rad.clamp(c.steering);
    c.duty_cycle = lim.duty_cycle.clamp(c.duty_cycle);
    let changed = c.steering.to_bits() != cmd.steering.to_bits()
        || c.duty_cycle.to_bits() != cmd.duty_cycle.to_bits();
    (c, changed)
}

/// A link behind the last check of every Command.
pub struct LinkGuard {
    inner: Box<dyn CarLink>,
    limits: Limits,
    corrected: u64,
}

impl LinkGuard {
    /// Guard `inner` with the car's bounds.
    pub fn new(inner: Box<dyn CarLink>, limits: Limits) -> Self {
        LinkGuard {
            inner,
            limits,
            corrected: 0,
        }
    }
    /// Check and send; returns the Command as sent.
    pub fn send(&mut self, cmd: &Command) -> Command {
        let (c, changed) = sanitize(cmd, &self.limits);
        if changed {
            self.corrected += 1;
            tracing::warn!(?cmd, "command corrected at the link");
        }
        self.inner.send(&c);
        c
    }
    /// See [`CarLink::peer_seen`].
    pub fn peer_seen(&mut self, from: &Peer) {
        self.inner.peer_seen(from);
    }
    /// Counters of the link and the guard.
    pub fn stats(&self) -> LinkStats {
        LinkStats {
            corrected: self.corrected,
            ..self.inner.stats()
        }
    }
    /// The kind's name.
    pub fn kind(&self) -> &'static str {
        self.inner.kind()
    }
}

/// `cmd` encoded into `buf` for a datagram link; an encoding error is logged and counted as
/// dropped (none).
fn encode_command(
    encoder: &mut Encoder,
    cmd: &Command,
    buf: &mut [u8],
    stats: &mut LinkStats,
) -> Option<usize> {
    match encoder.encode(&Message::Command(*cmd), buf) {
        Ok(n) => Some(n),
        Err(e) => {
            tracing::error!("encoding a command: {e}");
            stats.dropped += 1;
            None
        }
    }
}

/// `sim` over a [`Transport`] endpoint (`--transport zenoh`: puts on car K's command key):
/// the same datagrams as [`SimLink`]'s, with the simulator's challenges arriving on the
/// endpoint's own reply key.
#[cfg(feature = "zenoh")]
pub struct TransportLink {
    endpoint: Endpoint,
    encoder: Encoder,
    buf: Vec<u8>,
    stats: LinkStats,
    kind: &'static str,
}

#[cfg(feature = "zenoh")]
impl TransportLink {
    /// A link that sends every command through `endpoint` (its publish key or address);
    /// `kind` names it in the report.
    pub fn new(endpoint: Endpoint, key: Option<Key>, kind: &'static str) -> Self {
        TransportLink {
            endpoint,
            encoder: Encoder::with_random_sender(key),
            buf: vec![0; MAX_DATAGRAM_LEN],
            stats: LinkStats::default(),
            kind,
        }
    }

    /// Takes the simulator's challenges queued on the endpoint (see [`SimLink`]).
    fn take_challenges(&mut self) {
        while let Ok(Some((n, _))) = self.endpoint.try_recv(&mut self.buf) {
            if let Ok(true) = self.encoder.take_challenge_datagram(&self.buf[..n]) {
                self.stats.challenges += 1;
            }
        }
    }
}

#[cfg(feature = "zenoh")]
impl CarLink for TransportLink {
    fn send(&mut self, cmd: &Command) -> bool {
        self.take_challenges();
        let Some(n) = encode_command(&mut self.encoder, cmd, &mut self.buf, &mut self.stats) else {
            return false;
        };
        match self.endpoint.send(&self.buf[..n]) {
            Ok(()) => {
                self.stats.sent += 1;
                true
            }
            Err(e) => {
                tracing::debug!("sending a command: {e}");
                self.stats.dropped += 1;
                false
            }
        }
    }
    fn stats(&self) -> LinkStats {
        self.stats
    }
    fn kind(&self) -> &'static str {
        self.kind
    }
}

/// `sim`: datagrams to the simulator.
pub struct SimLink {
    socket: UdpSocket,
    to: SocketAddr,
    reply_to_sender: bool,
    encoder: Encoder,
    buf: Vec<u8>,
    stats: LinkStats,
}

impl SimLink {
    /// A non-blocking socket that sends to `to` (or to the estimates' sender).
    pub fn new(
        socket: UdpSocket,
        to: SocketAddr,
        reply_to_sender: bool,
        key: Option<Key>,
    ) -> std::io::Result<Self> {
        socket.set_nonblocking(true)?;
        Ok(SimLink {
            socket,
            to,
            reply_to_sender,
            encoder: Encoder::with_random_sender(key),
            buf: vec![0; MAX_DATAGRAM_LEN],
            stats: LinkStats::default(),
        })
    }

    /// Takes the simulator's challenges waiting on the socket (keyed links: the simulator
    /// accepts commands only for its session, see the protocol crate). Anything else that
    /// arrives here is dropped.
    fn take_challenges(&mut self) {
        while let Ok(n) = self.socket.recv(&mut self.buf) {
            if let Ok(true) = self.encoder.take_challenge_datagram(&self.buf[..n]) {
                self.stats.challenges += 1;
                tracing::debug!(
                    "sim link: challenged, session {:#018x}",
                    self.encoder.session()
                );
            }
        }
    }
}

impl CarLink for SimLink {
    fn send(&mut self, cmd: &Command) -> bool {
        self.take_challenges();
        let Some(n) = encode_command(&mut self.encoder, cmd, &mut self.buf, &mut self.stats) else {
            return false;
        };
        match self.socket.send_to(&self.buf[..n], self.to) {
            Ok(_) => {
                self.stats.sent += 1;
                true
            }
            Err(e) => {
                // Refused (no simulator yet) or a full buffer: the next step sends afresh.
                tracing::debug!("sending a command to {}: {e}", self.to);
                self.stats.dropped += 1;
                false
            }
        }
    }
    fn peer_seen(&mut self, from: &Peer) {
        if let (true, Peer::Udp(addr)) = (self.reply_to_sender, from) {
            self.to = *addr;
        }
    }
    fn stats(&self) -> LinkStats {
        self.stats
    }
    fn kind(&self) -> &'static str {
        "sim"
    }
}

/// `dry-run`: logs only.
#[derive(Default)]
pub struct DryRunLink {
    stats: LinkStats,
}

impl CarLink for DryRunLink {
    fn send(&mut self, cmd: &Command) -> bool {
        tracing::debug!(
            seq = cmd.seq,
            steering = cmd.steering,
            duty = cmd.duty_cycle,
            "dry-run command"
        );
        self.stats.sent += 1;
        true
    }
    fn stats(&self) -> LinkStats {
        self.stats
    }
    fn kind(&self) -> &'static str {
        "dry-run"
    }
}

/// `serial`: frames on a tty, reopened with backoff when it goes away (see the module docs).
pub struct SerialLink {
    path: PathBuf,
    baud: u32,
    calibration: Calibration,
    port: Option<tokio_serial::SerialStream>,
    ever_open: bool,
    seq: u8,
    backoff_min: Duration,
    backoff_max: Duration,
    backoff: Duration,
    next_try: Instant,
    stats: LinkStats,
}

impl SerialLink {
    /// A link to `path`; the port is opened at the first send (inside a tokio runtime).
    pub fn new(
        path: PathBuf,
        baud: u32,
        calibration: Calibration,
        backoff_min_s: f64,
        backoff_max_s: f64,
    ) -> Self {
        let backoff_min = Duration::from_secs_f64(backoff_min_s);
        SerialLink {
            path,
            baud,
            calibration,
            port: None,
            ever_open: false,
            seq: 0,
            backoff_min,
            backoff_max: Duration::from_secs_f64(backoff_max_s),
            backoff: backoff_min,
            next_try: Instant::now(),
            stats: LinkStats::default(),
        }
    }

    /// Open the port now (at start, inside a tokio runtime): the OS's reason when it cannot
    /// be opened. Later failures back off as the module docs say.
    pub fn open_now(&mut self) -> Result<(), String> {
        self.next_try = Instant::now();
        match self.try_open() {
            Ok(()) => Ok(()),
            Err(e) => Err(e.to_string()),
        }
    }

    fn open(&mut self) -> bool {
        if Instant::now() < self.next_try {
            return false;
        }
        self.try_open().is_ok()
    }

    fn try_open(&mut self) -> Result<(), tokio_serial::Error> {
        use tokio_serial::{SerialPort, SerialPortBuilderExt};
        let now = Instant::now();
        let path = self.path.to_string_lossy();
        match tokio_serial::new(path.as_ref(), self.baud).open_native_async() {
            Ok(p) => {
                // Whatever an earlier connection left in the buffers is stale.
                let _ = p.clear(tokio_serial::ClearBuffer::All);
                if self.ever_open {
                    self.stats.reconnects += 1;
                    tracing::info!("serial link: {} reopened", self.path.display());
                } else {
                    tracing::info!("serial link: {} open", self.path.display());
                }
                self.ever_open = true;
                self.backoff = self.backoff_min;
                self.port = Some(p);
                Ok(())
            }
            Err(e) => {
                // Warned about once a second by the service (the commands it drops).
                tracing::debug!("serial link: opening {}: {e}", self.path.display());
                self.next_try = now + self.backoff;
                self.backoff = (self.backoff * 2).min(self.backoff_max);
                Err(e)
            }
        }
    }
}

impl CarLink for SerialLink {
    fn send(&mut self, cmd: &Command) -> bool {
        if self.port.is_none() && !self.open() {
            self.stats.dropped += 1;
            return false;
        }
        let (steering, throttle) = self.calibration.counts(cmd.steering, cmd.duty_cycle);
        let bytes = Frame {
            seq: self.seq,
            steering,
            throttle,
        }
        .to_bytes();
        let Some(port) = self.port.as_mut() else {
            self.stats.dropped += 1;
            return false;
        };
        match port.try_write(&bytes) {
            Ok(n) if n == bytes.len() => {
                self.seq = self.seq.wrapping_add(1);
                self.stats.sent += 1;
                true
            }
            Ok(_) | Err(_) => {
                // A torn or failed write: the port went away (or its buffer is full, which on
                // a radio link means it is gone too). Reopen from the next step on; the
                // receiver resynchronises on the next start byte.
                tracing::warn!("serial link: {} went away", self.path.display());
                self.port = None;
                self.next_try = Instant::now() + self.backoff_min;
                self.backoff = self.backoff_min;
                self.stats.dropped += 1;
                false
            }
        }
    }
    fn stats(&self) -> LinkStats {
        self.stats
    }
    fn kind(&self) -> &'static str {
        "serial"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use racecars_protocol::Timestamp;
    use racecars_protocol::carlink::FrameScanner;
    use std::os::fd::AsRawFd;

    fn limits() -> Limits {
        racecars_model::CarParams::orca().limits
    }

    fn cmd(seq: u64, steering: f64, duty: f64) -> Command {
        Command {
            seq,
            steering,
            duty_cycle: duty,
            estimate_seq: seq,
            issue_time: Timestamp(0),
        }
    }

    #[test]
    fn the_guard_stops_nonsense_and_clamps() {
        let lim = limits();
        let (c, changed) = sanitize(&cmd(1, f64::NAN, 0.5), &lim);
        assert!(changed);
        assert_eq!((c.steering, c.duty_cycle), (0.0, lim.duty_cycle.clamp(0.0)));
        let (c, changed) = sanitize(&cmd(1, 10.0, 10.0), &lim);
        assert!(changed);
        assert_eq!(
            (c.steering, c.duty_cycle),
            (lim.steering_rad.hi, lim.duty_cycle.hi)
        );
        let (c, changed) = sanitize(&cmd(1, 0.1, 0.2), &lim);
        assert!(!changed);
        assert_eq!((c.steering, c.duty_cycle), (0.1, 0.2));
    }

    /// A pty pair whose slave is reachable through a symlink (the "device path").
    fn plug(
        link_path: &std::path::Path,
    ) -> (tokio_serial::SerialStream, tokio_serial::SerialStream) {
        let (master, slave) = tokio_serial::SerialStream::pair().expect("pty pair");
        let name = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd()))
            .expect("pty slave name");
        let _ = std::fs::remove_file(link_path);
        std::os::unix::fs::symlink(&name, link_path).expect("symlink");
        (master, slave)
    }

    fn read_frames(
        master: &mut tokio_serial::SerialStream,
        scanner: &mut FrameScanner,
    ) -> Vec<Frame> {
        let mut out = Vec::new();
        let mut b = [0u8; 256];
        while let Ok(n) = master.try_read(&mut b) {
            if n == 0 {
                break;
            }
            out.extend(b[..n].iter().filter_map(|&x| scanner.push(x)));
        }
        out
    }

    /// Commands arrive as frames bit-exactly; an unplugged port is reopened once it is back and
    /// the first frame after the reconnect is the command of that step, never an old one.
    #[tokio::test(flavor = "current_thread")]
    async fn serial_frames_are_exact_and_replug_is_survived() {
        let dir = std::env::temp_dir().join(format!("vcu-serial-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let dev = dir.join("rfcomm-test");
        let cal = Calibration {
            steering_trim: 7.0,
            ..Default::default()
        };
        let (mut master, slave) = plug(&dev);
        let mut link = SerialLink::new(dev.clone(), 115_200, cal, 0.01, 0.05);
        let sent: Vec<Command> = (0..20)
            .map(|k| cmd(k, -0.3 + 0.03 * k as f64, 0.05 * k as f64))
            .collect();
        for c in &sent {
            assert!(link.send(c));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
        let mut scanner = FrameScanner::default();
        let frames = read_frames(&mut master, &mut scanner);
        assert_eq!(frames.len(), sent.len());
        for (k, (f, c)) in frames.iter().zip(&sent).enumerate() {
            let (s, t) = cal.counts(c.steering, c.duty_cycle);
            assert_eq!(
                *f,
                Frame {
                    seq: k as u8,
                    steering: s,
                    throttle: t
                }
            );
        }
        assert_eq!(scanner.skipped, 0, "no stray bytes on the wire");

        // Unplug: the pty goes away and so does its path.
        drop(master);
        drop(slave);
        std::fs::remove_file(&dev).expect("unlink");
        let mut failed = 0;
        for k in 100..110 {
            failed += u32::from(!link.send(&cmd(k, 0.1, 0.4)));
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        assert_eq!(failed, 10, "nothing can be sent while unplugged");

        // Replug on a new pty: the link reopens within its backoff and sends only what it is
        // given from then on.
        let (mut master, _slave) = plug(&dev);
        let mut first_ok = None;
        for k in 200..260 {
            if link.send(&cmd(k, 0.2, 0.25)) && first_ok.is_none() {
                first_ok = Some(k);
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
        assert!(
            first_ok.is_some(),
            "reconnected within 120 ms (backoff cap 50 ms)"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
        let frames = read_frames(&mut master, &mut FrameScanner::default());
        let current = cal.counts(0.2, 0.25);
        assert!(!frames.is_empty());
        assert!(
            frames.iter().all(|f| (f.steering, f.throttle) == current),
            "only the current command after the replug: {frames:?}"
        );
        assert_eq!(link.stats().reconnects, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
