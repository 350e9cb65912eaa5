//! What the endpoints allocate per datagram on the service's own thread (the services test
//! that their loops allocate nothing after start-up; the counter counts only the thread that
//! armed it, so zenoh's own threads are not counted).
//!
//! UDP allocates nothing, sending or receiving. Zenoh's receiving side allocates nothing on
//! the caller's thread (the subscriber callback copies into reused buffers on zenoh's
//! thread); its `send` allocates (zenoh copies the payload and the attachment into its own
//! buffers), which is printed, not asserted: it is zenoh's business and may change.

use std::time::Duration;

use racecars_transport::{Transport, UdpEndpoint};

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

/// Only reached on failure.
const ARRIVAL: Duration = Duration::from_secs(10);

#[test]
fn udp_sends_receives_and_replies_without_allocating() {
    let lo = "127.0.0.1:0".parse().unwrap();
    let rx = UdpEndpoint::bind(lo, None).unwrap();
    let tx = UdpEndpoint::bind(lo, Some(rx.local_addr())).unwrap();
    let d = [7u8; 1250];
    let mut buf = [0u8; 2048];
    let (n, _) = racecars_testkit::allocations(|| {
        for _ in 0..100 {
            tx.send(&d).unwrap();
            let (_, from) = rx.recv_timeout(&mut buf, ARRIVAL).unwrap().unwrap();
            rx.reply(&from, &d[..300]).unwrap();
            tx.recv_timeout(&mut buf, ARRIVAL).unwrap().unwrap();
            assert!(rx.try_recv(&mut buf).unwrap().is_none());
        }
    });
    assert_eq!(n, 0, "allocations in 100 round trips");
}

#[cfg(feature = "zenoh")]
#[test]
fn zenoh_receives_without_allocating_on_the_callers_thread() {
    use racecars_transport::{ZenohConfig, ZenohSession};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let at = format!("tcp/127.0.0.1:{port}");
    let a = ZenohSession::open(&ZenohConfig::loopback(&[&at], &[])).unwrap();
    let b = ZenohSession::open(&ZenohConfig::loopback(&["tcp/127.0.0.1:0"], &[&at])).unwrap();
    let keys = a.keys("thesis").unwrap();
    let tx = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
    let rx = b.endpoint(&keys, None, Some(&keys.estimates())).unwrap();
    let t0 = std::time::Instant::now();
    while !tx.has_subscribers().unwrap() {
        assert!(t0.elapsed() < ARRIVAL, "no match");
        std::thread::sleep(Duration::from_millis(5));
    }
    let d = [7u8; 1250];
    let mut buf = [0u8; 2048];
    // Warm up: the queue's spare buffers, zenoh's routes.
    for _ in 0..10 {
        tx.send(&d).unwrap();
        rx.recv_timeout(&mut buf, ARRIVAL).unwrap().unwrap();
    }
    const N: usize = 100;
    let (mut sent, mut received) = (0, 0);
    for _ in 0..N {
        let (s, r) = racecars_testkit::allocations(|| tx.send(&d));
        r.unwrap();
        sent += s;
        let (r, got) = racecars_testkit::allocations(|| rx.recv_timeout(&mut buf, ARRIVAL));
        assert!(got.unwrap().is_some());
        received += r;
    }
    assert_eq!(received, 0, "allocations receiving {N} datagrams");
    eprintln!(
        "zenoh send: {:.1} allocations per put on the sender's thread",
        sent as f64 / N as f64
    );
}
