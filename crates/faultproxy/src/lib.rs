//! A fault proxy for UDP datagrams, in a thread of its own: what a sender sends to
//! [`Proxy::addr`] goes on to a destination with loss, duplication, reordering, jitter and
//! corruption drawn from a seeded generator, and what the destination sends back (a keyed
//! receiver's challenges) comes back unharmed to the last sender. Every fault is counted, and
//! every datagram the sender offered is kept (clean, with its arrival time; unless
//! [`Proxy::set_recording`] says not to) for replays and for decoding what went through.

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A small seeded generator (xorshift64*): the same seed gives the same faults.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator from `seed` (any value).
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// What the proxy does to the datagrams it forwards. Probabilities per datagram.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Faults {
    /// Dropped.
    pub loss: f64,
    /// Sent twice.
    pub duplicate: f64,
    /// Held back until the next datagram has gone (or 20 ms, when none comes).
    pub reorder: f64,
    /// Delayed by a uniform 0 to this many ms.
    pub jitter_ms: f64,
    /// One random bit flipped (each copy on its own).
    pub corrupt: f64,
}

impl Faults {
    /// No fault: a plain relay.
    pub const NONE: Faults = Faults {
        loss: 0.0,
        duplicate: 0.0,
        reorder: 0.0,
        jitter_ms: 0.0,
        corrupt: 0.0,
    };

    /// The parameters, for a table.
    pub fn describe(&self) -> String {
        format!(
            "loss {:.0} %, dup {:.0} %, reorder {:.0} %, jitter 0-{} ms, corrupt {:.0} %",
            100.0 * self.loss,
            100.0 * self.duplicate,
            100.0 * self.reorder,
            self.jitter_ms,
            100.0 * self.corrupt
        )
    }
}

/// What the proxy did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ProxyCounts {
    /// Datagrams the sender offered.
    pub offered: u64,
    /// Dropped while the proxy was cut ([`Proxy::set_pass`]).
    pub cut: u64,
    /// Dropped as loss.
    pub lost: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Held back behind the next datagram.
    pub reordered: u64,
    /// Copies delayed by jitter (more than 0 ms).
    pub delayed: u64,
    /// Copies with a bit flipped, among those delivered.
    pub corrupted: u64,
    /// Copies sent on to the destination.
    pub delivered: u64,
    /// Copies dropped because no destination was set yet ([`Proxy::start_unset`]).
    pub no_destination: u64,
    /// Datagrams from the destination sent back to the sender.
    pub back: u64,
}

struct Shared {
    to: Mutex<Option<SocketAddr>>,
    pass: AtomicBool,
    record: AtomicBool,
    stop: AtomicBool,
    counts: Mutex<ProxyCounts>,
    offered: Mutex<Vec<(Instant, Vec<u8>)>>,
}

/// A running proxy; stops (and joins its thread) when dropped or [`Proxy::stop`]ped.
pub struct Proxy {
    addr: SocketAddr,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

struct Pending {
    due: Instant,
    data: Vec<u8>,
    corrupted: bool,
}

impl Proxy {
    /// Binds `127.0.0.1:0` and forwards to `to` with `faults`, drawn from `seed`.
    pub fn start(to: SocketAddr, faults: Faults, seed: u64) -> Proxy {
        let p = Self::start_unset(faults, seed);
        p.set_to(to);
        p
    }

    /// Like [`Proxy::start`] before the destination is known: what is offered until
    /// [`Proxy::set_to`] is dropped and counted as `no_destination`.
    pub fn start_unset(faults: Faults, seed: u64) -> Proxy {
        let front = UdpSocket::bind("127.0.0.1:0").expect("proxy: bind front");
        let back = UdpSocket::bind("127.0.0.1:0").expect("proxy: bind back");
        front.set_nonblocking(true).expect("nonblocking");
        back.set_nonblocking(true).expect("nonblocking");
        let addr = front.local_addr().expect("proxy address");
        let shared = Arc::new(Shared {
            to: Mutex::new(None),
            pass: AtomicBool::new(true),
            record: AtomicBool::new(true),
            stop: AtomicBool::new(false),
            counts: Mutex::new(ProxyCounts::default()),
            offered: Mutex::new(Vec::new()),
        });
        let sh = shared.clone();
        let thread = std::thread::spawn(move || {
            // It stands in for a network: on a busy machine its own delays must not be the
            // faults measured, so it runs ahead of ordinary work where the system allows.
            let _ = racecars_transport::priority::set_this_thread_nice(
                racecars_transport::priority::SERVICE_NICE,
            );
            relay(front, back, faults, Rng::new(seed), &sh)
        });
        Proxy {
            addr,
            shared,
            thread: Some(thread),
        }
    }

    /// Where senders send to.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Forward to `to` from now on (a restarted destination on a new port).
    pub fn set_to(&self, to: SocketAddr) {
        *self.shared.to.lock().expect("to") = Some(to);
    }

    /// `false`: drop everything offered (a cut cable) until set back to `true`.
    pub fn set_pass(&self, pass: bool) {
        self.shared.pass.store(pass, Ordering::SeqCst);
    }

    /// `false`: stop keeping the offered datagrams (a long run, such as the soak, would
    /// hold every one of them in memory).
    pub fn set_recording(&self, record: bool) {
        self.shared.record.store(record, Ordering::SeqCst);
    }

    /// The counts so far.
    pub fn counts(&self) -> ProxyCounts {
        *self.shared.counts.lock().expect("counts")
    }

    /// Every datagram offered so far, clean, with its arrival time.
    pub fn offered(&self) -> Vec<(Instant, Vec<u8>)> {
        self.shared.offered.lock().expect("offered").clone()
    }

    /// Stops forwarding (what is still delayed is dropped, and not counted as delivered) and
    /// returns the final counts.
    pub fn stop(&mut self) -> ProxyCounts {
        self.halt();
        self.counts()
    }

    fn halt(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.halt();
    }
}

fn flip_bit(rng: &mut Rng, d: &mut [u8]) {
    if !d.is_empty() {
        let i = rng.below(d.len());
        d[i] ^= 1 << rng.below(8);
    }
}

fn relay(front: UdpSocket, back: UdpSocket, f: Faults, mut rng: Rng, sh: &Shared) {
    let mut buf = [0u8; 65536];
    let mut queue: VecDeque<Pending> = VecDeque::new();
    let mut held: Option<Pending> = None;
    let mut sender: Option<SocketAddr> = None;
    let count = |f: &dyn Fn(&mut ProxyCounts)| f(&mut sh.counts.lock().expect("counts"));
    while !sh.stop.load(Ordering::SeqCst) {
        let mut idle = true;
        while let Ok((n, from)) = front.recv_from(&mut buf) {
            idle = false;
            sender = Some(from);
            let now = Instant::now();
            if sh.record.load(Ordering::SeqCst) {
                sh.offered
                    .lock()
                    .expect("offered")
                    .push((now, buf[..n].to_vec()));
            }
            count(&|c| c.offered += 1);
            if !sh.pass.load(Ordering::SeqCst) {
                count(&|c| c.cut += 1);
                continue;
            }
            if rng.unit() < f.loss {
                count(&|c| c.lost += 1);
                continue;
            }
            let copies = if rng.unit() < f.duplicate { 2 } else { 1 };
            if copies == 2 {
                count(&|c| c.duplicated += 1);
            }
            for _ in 0..copies {
                let mut data = buf[..n].to_vec();
                let corrupted = rng.unit() < f.corrupt;
                if corrupted {
                    flip_bit(&mut rng, &mut data);
                }
                let delay = f.jitter_ms * rng.unit();
                if delay > 0.0 {
                    count(&|c| c.delayed += 1);
                }
                let p = Pending {
                    due: now + Duration::from_secs_f64(delay / 1000.0),
                    data,
                    corrupted,
                };
                if rng.unit() < f.reorder {
                    count(&|c| c.reordered += 1);
                    // A second hold lets the first one go behind the queue's next.
                    if let Some(prev) = held.replace(p) {
                        queue.push_back(prev);
                    }
                } else {
                    // Kept in order of arrival; a later one with a shorter delay waits.
                    queue.push_back(p);
                }
            }
        }
        let to = *sh.to.lock().expect("to");
        let now = Instant::now();
        // Jitter: each copy goes when due, so a short delay overtakes a long one.
        let mut i = 0;
        while i < queue.len() {
            if queue[i].due <= now {
                let p = queue.remove(i).expect("index in range");
                send(&back, &p, to, sh);
                if let Some(h) = held.take() {
                    send(&back, &h, to, sh);
                }
                idle = false;
            } else {
                i += 1;
            }
        }
        // A held datagram with nothing after it for 20 ms goes anyway (late, not lost).
        if held
            .as_ref()
            .is_some_and(|h| now > h.due + Duration::from_millis(20))
            && let Some(h) = held.take()
        {
            send(&back, &h, to, sh);
        }
        while let Ok((n, _)) = back.recv_from(&mut buf) {
            idle = false;
            if let Some(s) = sender
                && front.send_to(&buf[..n], s).is_ok()
            {
                count(&|c| c.back += 1);
            }
        }
        if idle {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

fn send(sock: &UdpSocket, p: &Pending, to: Option<SocketAddr>, sh: &Shared) {
    let Some(to) = to else {
        sh.counts.lock().expect("counts").no_destination += 1;
        return;
    };
    if sock.send_to(&p.data, to).is_ok() {
        let mut c = sh.counts.lock().expect("counts");
        c.delivered += 1;
        if p.corrupted {
            c.corrupted += 1;
        }
    }
}

/// Sends `datagrams` to `to` from a socket of its own, `gap` apart (an attacker's replay or a
/// flood); returns how many went out.
pub fn inject(datagrams: &[Vec<u8>], to: SocketAddr, gap: Duration) -> u64 {
    let s = UdpSocket::bind("127.0.0.1:0").expect("injector: bind");
    let mut sent = 0;
    let start = Instant::now();
    for (i, d) in datagrams.iter().enumerate() {
        let due = start + gap * i as u32;
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        if s.send_to(d, to).is_ok() {
            sent += 1;
        }
    }
    sent
}

/// Datagrams the kernel dropped at the UDP socket bound to `127.0.0.1:port` because its
/// receive buffer was full (the `drops` column of `/proc/net/udp`); `None` when no such socket
/// is listed (or not on Linux).
pub fn kernel_drops(port: u16) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/net/udp").ok()?;
    let want = format!("0100007F:{port:04X}");
    text.lines().skip(1).find_map(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        (f.get(1) == Some(&want.as_str()))
            .then(|| f.last()?.parse().ok())
            .flatten()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(f: Faults, n: usize) -> (ProxyCounts, Vec<Vec<u8>>) {
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        sink.set_read_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        let to = sink.local_addr().unwrap();
        // Read while the proxy sends: a small default socket buffer holds only a few hundred.
        let reader = std::thread::spawn(move || {
            // It stands in for the receiving service, which runs ahead of ordinary work as
            // the proxy does: on a busy machine a starved reader would drop in the kernel.
            let _ = racecars_transport::priority::set_this_thread_nice(
                racecars_transport::priority::SERVICE_NICE,
            );
            let mut got = Vec::new();
            let mut b = [0u8; 64];
            while let Ok(k) = sink.recv(&mut b) {
                got.push(b[..k].to_vec());
            }
            got
        });
        let mut p = Proxy::start(to, f, 1);
        let d: Vec<Vec<u8>> = (0..n as u32).map(|i| i.to_le_bytes().to_vec()).collect();
        inject(&d, p.addr(), Duration::from_micros(200));
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(kernel_drops(to.port()), Some(0), "the sink lost nothing");
        let c = p.stop();
        (c, reader.join().unwrap())
    }

    #[test]
    fn a_clean_proxy_relays_everything_in_order() {
        let (c, got) = run(Faults::NONE, 500);
        assert_eq!((c.offered, c.delivered), (500, 500));
        let want: Vec<Vec<u8>> = (0..500u32).map(|i| i.to_le_bytes().to_vec()).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn every_fault_is_counted_and_delivered_matches_what_arrived() {
        let f = Faults {
            loss: 0.2,
            duplicate: 0.1,
            reorder: 0.1,
            jitter_ms: 2.0,
            corrupt: 0.05,
        };
        let (c, got) = run(f, 2000);
        assert_eq!(c.delivered, got.len() as u64);
        // Each fault near its rate: 2000 draws, 5 standard deviations.
        let near = |k: u64, p: f64, n: f64| {
            let sd = (n * p * (1.0 - p)).sqrt();
            (k as f64 - n * p).abs() < 5.0 * sd
        };
        assert!(near(c.lost, 0.2, 2000.0), "{c:?}");
        assert!(near(c.duplicated, 0.1, 1600.0), "{c:?}");
        assert!(c.corrupted > 0 && c.reordered > 0 && c.delayed > 0, "{c:?}");
        assert_eq!(c.offered - c.lost + c.duplicated, c.delivered, "{c:?}");
        let out_of_order = got
            .windows(2)
            .filter(|w| {
                u32::from_le_bytes(w[0][..4].try_into().unwrap())
                    > u32::from_le_bytes(w[1][..4].try_into().unwrap())
            })
            .count();
        assert!(out_of_order > 0);
    }
}
