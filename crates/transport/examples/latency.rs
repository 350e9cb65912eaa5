//! Loopback latency of the transports: ping-pong of one datagram at a time, in one process.
//!
//! A "pong" thread echoes every datagram it receives; the main thread sends one, waits for its
//! echo (blocking in `recv_timeout`, as the synchronous services do) and records the round
//! trip. The one-way figure is half the round trip: it includes both ends' system calls (or
//! zenoh's routing and its threads' hand-offs) and the waiting thread's wake-up, which is what
//! a service sees. UDP: two sockets on 127.0.0.1 (the pong answers with `reply`, a `send_to`
//! like `send`). Zenoh (feature `zenoh`): two peer sessions over tcp/127.0.0.1, scouting off;
//! the ping puts on `estimates`, the pong on `car/0/command`, each through its publisher. Both
//! sessions are in this process and share zenoh's runtime threads (two processes would each
//! have their own).
//!
//! ```text
//! cargo run --release -p racecars-transport --features zenoh --example latency -- [--n N] [--sizes 300,1250] [--transport udp|zenoh|all] [--json]
//! ```
//!
//! `--json` prints only JSON on stdout.

use std::io;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use racecars_transport::{Transport, UdpEndpoint};

/// Round trips made before measuring (caches, zenoh's first routes, the CPU's clock).
const WARMUP: usize = 500;
/// A round trip that takes longer counts as lost.
const LOST_AFTER: Duration = Duration::from_secs(1);

struct Args {
    n: usize,
    sizes: Vec<usize>,
    udp: bool,
    zenoh: bool,
    json: bool,
}

fn usage() -> ! {
    eprintln!(
        "usage: latency [--n N] [--sizes 300,1250] [--transport udp|zenoh|all] [--json]\n\
         (zenoh needs --features zenoh)"
    );
    std::process::exit(2)
}

fn parse_args() -> Args {
    let mut a = Args {
        n: 10_000,
        sizes: vec![300, 1250],
        udp: true,
        zenoh: cfg!(feature = "zenoh"),
        json: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| usage());
        match arg.as_str() {
            "--n" => a.n = value().parse().unwrap_or_else(|_| usage()),
            "--sizes" => {
                a.sizes = value()
                    .split(',')
                    .map(|s| s.trim().parse().unwrap_or_else(|_| usage()))
                    .collect()
            }
            "--transport" => match value().as_str() {
                "udp" => (a.udp, a.zenoh) = (true, false),
                "zenoh" => (a.udp, a.zenoh) = (false, true),
                "all" => (a.udp, a.zenoh) = (true, cfg!(feature = "zenoh")),
                _ => usage(),
            },
            "--json" => a.json = true,
            _ => usage(),
        }
    }
    if a.n == 0 || a.sizes.iter().any(|&s| s < 8) {
        eprintln!("--n must be positive and every size at least 8 bytes (the sequence number)");
        std::process::exit(2);
    }
    if a.zenoh && !cfg!(feature = "zenoh") {
        eprintln!("this build has no Zenoh: add --features zenoh");
        std::process::exit(2);
    }
    a
}

/// The pong side: echo until told to stop.
fn spawn_pong<T: Transport + Send + Sync + 'static>(
    pong: Arc<T>,
    use_reply: bool,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<io::Result<()>> {
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65_536];
        while !stop.load(Ordering::Relaxed) {
            if let Some((n, from)) = pong.recv_timeout(&mut buf, Duration::from_millis(50))? {
                if use_reply {
                    pong.reply(&from, &buf[..n])?;
                } else {
                    pong.send(&buf[..n])?;
                }
            }
        }
        Ok(())
    })
}

/// Round trips of `size`-byte datagrams; the first `WARMUP` are not kept. Returns the round
/// trips and how many were lost.
fn ping(ping: &dyn Transport, size: usize, n: usize) -> io::Result<(Vec<Duration>, usize)> {
    let mut out = vec![0u8; size];
    for (i, b) in out.iter_mut().enumerate().skip(8) {
        *b = i as u8;
    }
    let mut buf = vec![0u8; 65_536];
    let mut rtts = Vec::with_capacity(n);
    let mut lost = 0;
    for i in 0..(WARMUP + n) as u64 {
        out[..8].copy_from_slice(&i.to_be_bytes());
        let t0 = Instant::now();
        ping.send(&out)?;
        let got = loop {
            let left = LOST_AFTER.saturating_sub(t0.elapsed());
            match ping.recv_timeout(&mut buf, left)? {
                // A late echo of a round trip counted lost: skip it.
                Some((len, _)) if len >= 8 && buf[..8] != i.to_be_bytes() => continue,
                Some((len, _)) => break Some(len),
                None => break None,
            }
        };
        let rtt = t0.elapsed();
        match got {
            Some(len) => {
                assert_eq!(&buf[..len], &out[..], "the echo differs from the datagram");
                if i as usize >= WARMUP {
                    rtts.push(rtt);
                }
            }
            None if i as usize >= WARMUP => lost += 1,
            None => {}
        }
    }
    Ok((rtts, lost))
}

struct Row {
    transport: &'static str,
    size: usize,
    n: usize,
    lost: usize,
    /// One way (round trip / 2), µs: median, p99, max.
    one_way_us: [f64; 3],
}

fn row(
    transport: &'static str,
    size: usize,
    n: usize,
    mut rtts: Vec<Duration>,
    lost: usize,
) -> Row {
    rtts.sort();
    // To 0.01 µs: the clock and the machine are not better than that.
    let us = |d: Duration| (d.as_secs_f64() * 1e8 / 2.0).round() / 100.0;
    let q = |p: f64| -> f64 {
        if rtts.is_empty() {
            return f64::NAN;
        }
        let k = ((rtts.len() - 1) as f64 * p).round() as usize;
        us(rtts[k])
    };
    Row {
        transport,
        size,
        n,
        lost,
        one_way_us: [q(0.5), q(0.99), rtts.last().map_or(f64::NAN, |&d| us(d))],
    }
}

fn udp(size: usize, n: usize) -> io::Result<Row> {
    let lo = "127.0.0.1:0".parse().unwrap();
    let pong = Arc::new(UdpEndpoint::bind(lo, None)?);
    let pinger = UdpEndpoint::bind(lo, Some(pong.local_addr()))?;
    let stop = Arc::new(AtomicBool::new(false));
    let th = spawn_pong(pong, true, stop.clone());
    let (rtts, lost) = ping(&pinger, size, n)?;
    stop.store(true, Ordering::Relaxed);
    th.join().expect("pong thread")?;
    Ok(row("udp", size, n, rtts, lost))
}

#[cfg(feature = "zenoh")]
struct ZenohPair {
    _sessions: (
        racecars_transport::ZenohSession,
        racecars_transport::ZenohSession,
    ),
    ping: racecars_transport::ZenohEndpoint,
    pong: Arc<racecars_transport::ZenohEndpoint>,
}

#[cfg(feature = "zenoh")]
fn zenoh_pair() -> io::Result<ZenohPair> {
    use racecars_transport::{ZenohConfig, ZenohSession};
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let at = format!("tcp/127.0.0.1:{port}");
    let a = ZenohSession::open(&ZenohConfig::loopback(&[&at], &[]))?;
    let b = ZenohSession::open(&ZenohConfig::loopback(&["tcp/127.0.0.1:0"], &[&at]))?;
    let keys = a.keys("bench")?;
    let ping = a.endpoint(&keys, Some(&keys.estimates()), Some(&keys.command(0)))?;
    let pong = b.endpoint(&keys, Some(&keys.command(0)), Some(&keys.estimates()))?;
    let t0 = Instant::now();
    while !(ping.has_subscribers()? && pong.has_subscribers()?) {
        if t0.elapsed() > Duration::from_secs(10) {
            return Err(io::Error::other("the Zenoh sessions did not match in 10 s"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(ZenohPair {
        _sessions: (a, b),
        ping,
        pong: Arc::new(pong),
    })
}

#[cfg(feature = "zenoh")]
fn zenoh(pair: &ZenohPair, size: usize, n: usize) -> io::Result<Row> {
    let stop = Arc::new(AtomicBool::new(false));
    let th = spawn_pong(pair.pong.clone(), false, stop.clone());
    let (rtts, lost) = ping(&pair.ping, size, n)?;
    stop.store(true, Ordering::Relaxed);
    th.join().expect("pong thread")?;
    if pair.ping.dropped() + pair.pong.dropped() > 0 {
        eprintln!("warning: the Zenoh queues dropped datagrams");
    }
    Ok(row("zenoh", size, n, rtts, lost))
}

/// The process's thread count (Linux), to show what zenoh adds.
fn threads() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("Threads:"))
        .and_then(|v| v.trim().parse().ok())
}

fn main() -> io::Result<()> {
    let args = parse_args();
    let threads_before = threads();
    let mut rows = Vec::new();
    if args.udp {
        for &size in &args.sizes {
            rows.push(udp(size, args.n)?);
        }
    }
    #[allow(unused_mut)]
    let mut zenoh_threads: Option<u64> = None;
    #[cfg(feature = "zenoh")]
    if args.zenoh {
        let pair = zenoh_pair()?;
        zenoh_threads = threads();
        for &size in &args.sizes {
            rows.push(zenoh(&pair, size, args.n)?);
        }
    }
    if args.json {
        let results: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({
                    "transport": r.transport,
                    "bytes": r.size,
                    "n": r.n,
                    "lost": r.lost,
                    "one_way_us": {
                        "median": r.one_way_us[0],
                        "p99": r.one_way_us[1],
                        "max": r.one_way_us[2],
                    },
                })
            })
            .collect();
        let out = serde_json::json!({
            "what": "loopback ping-pong, one way = round trip / 2",
            "warmup": WARMUP,
            "results": results,
            "threads_without_zenoh": threads_before,
            "threads_with_two_zenoh_sessions": zenoh_threads,
        });
        println!("{}", serde_json::to_string_pretty(&out).expect("json"));
    } else {
        println!(
            "loopback ping-pong, one way = round trip / 2, µs ({WARMUP} warm-up round trips not counted)"
        );
        println!(
            "{:<9} {:>6} {:>7} {:>5} {:>9} {:>9} {:>9}",
            "transport", "bytes", "n", "lost", "median", "p99", "max"
        );
        for r in &rows {
            println!(
                "{:<9} {:>6} {:>7} {:>5} {:>9.1} {:>9.1} {:>9.1}",
                r.transport, r.size, r.n, r.lost, r.one_way_us[0], r.one_way_us[1], r.one_way_us[2]
            );
        }
        if let (Some(b), Some(z)) = (threads_before, zenoh_threads) {
            println!("threads: {b} before, {z} with two Zenoh sessions open");
        }
    }
    Ok(())
}
