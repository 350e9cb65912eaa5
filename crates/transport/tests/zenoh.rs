//! The Zenoh endpoint between two sessions of this process, peer to peer over
//! tcp/127.0.0.1:<free port> with multicast scouting off (hermetic: nothing leaves loopback,
//! no other Zenoh node on the machine or the LAN is found).
//!
//! Zenoh learns of a remote subscription some time after the sessions connect, and a put made
//! before reaches nobody. So every test first waits, polling with a 10 s deadline, until the
//! sender's publisher has a matching subscriber ([`ZenohEndpoint::has_subscribers`]); replies
//! (put on a key without a declared publisher) are resent until they arrive, within the same
//! deadline. No fixed sleeps; no test asserts a speed (the benchmark measures it). The 10 s
//! are only reached on failure.
#![cfg(feature = "zenoh")]

use std::io::ErrorKind;
use std::time::{Duration, Instant};

use racecars_transport::{
    Endpoint, Keys, Peer, ReplyTo, Transport, ZenohConfig, ZenohEndpoint, ZenohSession, readable,
};

/// The bound of every wait for discovery or arrival.
const DEADLINE: Duration = Duration::from_secs(10);

/// A TCP port free a moment ago (a race with another process taking it is possible but
/// makes `open` fail loudly, not a test pass wrongly).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Two sessions: `a` listens on loopback, `b` connects to it; `queue` per endpoint.
fn sessions(queue: usize) -> (ZenohSession, ZenohSession) {
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let mut ca = ZenohConfig::loopback(&[&at], &[]);
    ca.queue = queue;
    let mut cb = ZenohConfig::loopback(&["tcp/127.0.0.1:0"], &[&at]);
    cb.queue = queue;
    let a = ZenohSession::open(&ca).unwrap();
    let b = ZenohSession::open(&cb).unwrap();
    (a, b)
}

/// Wait until `tx`'s publish key has a subscriber.
fn wait_matched(tx: &ZenohEndpoint) {
    let t0 = Instant::now();
    while !tx.has_subscribers().unwrap() {
        assert!(
            t0.elapsed() < DEADLINE,
            "no subscriber matched {:?} within {DEADLINE:?}",
            tx.publish_key()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn recv(rx: &impl Transport, buf: &mut [u8]) -> (usize, Peer) {
    rx.recv_timeout(buf, DEADLINE)
        .unwrap()
        .unwrap_or_else(|| panic!("nothing arrived within {DEADLINE:?}"))
}

/// Reply with `datagram` until `to_rx` receives it; what it received and from whom.
fn reply_until_received(
    from: &impl Transport,
    to: &Peer,
    to_rx: &impl Transport,
    datagram: &[u8],
    buf: &mut [u8],
) -> (usize, Peer) {
    let t0 = Instant::now();
    loop {
        from.reply(to, datagram).unwrap();
        if let Some(got) = to_rx.recv_timeout(buf, Duration::from_millis(20)).unwrap() {
            return got;
        }
        assert!(t0.elapsed() < DEADLINE, "no reply within {DEADLINE:?}");
    }
}

fn datagram(len: usize, seed: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31) ^ seed)
        .collect()
}

#[test]
fn an_estimate_arrives_byte_identical_and_names_its_sender() {
    let (a, b) = sessions(64);
    let keys = a.keys("thesis").unwrap();
    let vpu = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
    let vcu = b.endpoint(&keys, None, Some(&keys.estimates())).unwrap();
    assert_eq!(vpu.publish_key(), Some("racecars/thesis/estimates"));
    assert_eq!(vcu.subscribe_key(), Some("racecars/thesis/estimates"));
    wait_matched(&vpu);
    let mut buf = vec![0u8; 70_000];
    // The services' two sizes, one byte, and one larger than a batch (zenoh fragments it).
    for (i, len) in [300usize, 1250, 1, 65_536].into_iter().enumerate() {
        let d = datagram(len, i as u8);
        vpu.send(&d).unwrap();
        let (n, from) = recv(&vcu, &mut buf);
        assert_eq!(&buf[..n], &d[..], "datagram of {len} bytes");
        assert_eq!(from, Peer::Zenoh(vpu.id()));
    }
    assert!(vcu.try_recv(&mut buf).unwrap().is_none());
    assert_eq!(vcu.dropped(), 0);
}

#[test]
fn a_reply_reaches_only_the_senders_reply_key() {
    let (a, b) = sessions(64);
    let keys = a.keys("thesis").unwrap();
    let vpu = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
    // Another sender on the same key, in the same session: it must not get vpu's challenge.
    let other = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
    let vcu = b.endpoint(&keys, None, Some(&keys.estimates())).unwrap();
    assert_ne!(vpu.id(), other.id());
    assert_eq!(
        vpu.reply_key(),
        format!("racecars/thesis/reply/{:016x}", vpu.id().0)
    );
    wait_matched(&vpu);
    let mut buf = [0u8; 256];
    vpu.send(b"estimate, unknown session").unwrap();
    let (_, from) = recv(&vcu, &mut buf);
    let (n, back_from) = reply_until_received(&vcu, &from, &vpu, b"challenge", &mut buf);
    assert_eq!(&buf[..n], b"challenge");
    assert_eq!(back_from, Peer::Zenoh(vcu.id()));
    assert!(other.try_recv(&mut buf).unwrap().is_none());
    // And the sender answers back the same way (the reply named the VCU).
    let (n, _) = reply_until_received(&vpu, &back_from, &vcu, b"answer", &mut buf);
    assert_eq!(&buf[..n], b"answer");
}

#[test]
fn n_cars_commands_are_told_apart_by_their_endpoints() {
    const N: u32 = 3;
    let (sim_session, vcu_session) = sessions(64);
    let keys = sim_session.keys("oval").unwrap();
    // The simulator: one endpoint per car, all on one session.
    let sim: Vec<ZenohEndpoint> = (0..N)
        .map(|car| {
            sim_session
                .endpoint(&keys, None, Some(&keys.command(car)))
                .unwrap()
        })
        .collect();
    let vcus: Vec<ZenohEndpoint> = (0..N)
        .map(|car| {
            vcu_session
                .endpoint(&keys, Some(&keys.command(car)), Some(&keys.estimates()))
                .unwrap()
        })
        .collect();
    for v in &vcus {
        wait_matched(v);
    }
    // Sent in reverse order, so that arrival order cannot explain a right answer.
    for (car, v) in vcus.iter().enumerate().rev() {
        v.send(format!("command of car {car}").as_bytes()).unwrap();
    }
    let mut buf = [0u8; 64];
    for (car, s) in sim.iter().enumerate() {
        let (n, from) = recv(s, &mut buf);
        assert_eq!(&buf[..n], format!("command of car {car}").as_bytes());
        assert_eq!(from, Peer::Zenoh(vcus[car].id()));
        // A challenge from car `car`'s endpoint goes back to car `car`'s VCU.
        let (n, _) = reply_until_received(s, &from, &vcus[car], b"challenge", &mut buf);
        assert_eq!(&buf[..n], b"challenge");
    }
    for (s, v) in sim.iter().zip(&vcus) {
        assert!(s.try_recv(&mut buf).unwrap().is_none(), "a stray command");
        assert!(v.try_recv(&mut buf).unwrap().is_none(), "a stray reply");
    }
}

#[test]
fn a_full_queue_drops_the_oldest_and_counts_it() {
    const QUEUE: usize = 4;
    const SENT: u64 = 20;
    let (a, b) = sessions(QUEUE);
    let keys = a.keys("thesis").unwrap();
    let vpu = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
    let vcu = b.endpoint(&keys, None, Some(&keys.estimates())).unwrap();
    wait_matched(&vpu);
    // One datagram in flight at a time, so that each arrives (none lost to congestion) and
    // the count is exact; nobody reads, so the queue overflows.
    for i in 0..SENT {
        vpu.send(&i.to_be_bytes()).unwrap();
        let t0 = Instant::now();
        while vcu.received() < i + 1 {
            assert!(t0.elapsed() < DEADLINE, "datagram {i} did not arrive");
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    assert_eq!(vcu.received(), SENT);
    assert_eq!(vcu.overflowed(), SENT - QUEUE as u64);
    assert_eq!(vcu.dropped(), SENT - QUEUE as u64);
    assert_eq!(vcu.queued(), QUEUE);
    // What is left is the freshest, oldest first.
    let mut buf = [0u8; 16];
    for want in SENT - QUEUE as u64..SENT {
        let (n, _) = vcu.try_recv(&mut buf).unwrap().unwrap();
        assert_eq!(&buf[..n], &want.to_be_bytes());
    }
    assert!(vcu.try_recv(&mut buf).unwrap().is_none());
}

#[test]
fn a_put_without_an_endpoint_id_is_dropped_and_counted() {
    let (a, b) = sessions(64);
    let keys = a.keys("thesis").unwrap();
    let vcu = b.endpoint(&keys, None, Some(&keys.estimates())).unwrap();
    // A plain zenoh publisher (not this crate's): no attachment, nobody to answer.
    use zenoh::Wait;
    let foreign = a
        .session()
        .declare_publisher(keys.estimates())
        .wait()
        .unwrap();
    let t0 = Instant::now();
    while !foreign.matching_status().wait().unwrap().matching() {
        assert!(t0.elapsed() < DEADLINE, "no match");
        std::thread::sleep(Duration::from_millis(5));
    }
    foreign.put(&b"no id"[..]).wait().unwrap();
    let t0 = Instant::now();
    while vcu.foreign() == 0 {
        assert!(t0.elapsed() < DEADLINE, "the put did not arrive");
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!((vcu.foreign(), vcu.dropped(), vcu.received()), (1, 1, 0));
    assert!(vcu.try_recv(&mut [0u8; 16]).unwrap().is_none());
}

#[test]
fn invalid_track_names_are_refused_with_a_clear_error() {
    let session = ZenohSession::open(&ZenohConfig::loopback(&["tcp/127.0.0.1:0"], &[])).unwrap();
    for (track, why) in [
        ("", "empty"),
        ("a/b", "'/'"),
        ("**", "wildcard"),
        ("t$", "'$'"),
    ] {
        let e = session.keys(track).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("track name") && msg.contains(why), "{msg}");
        // As an io::Error (what a service's `?` gives), the message and kind survive.
        let io: std::io::Error = e.into();
        assert_eq!(io.kind(), ErrorKind::InvalidInput);
        assert!(io.to_string().contains("track name"), "{io}");
    }
    assert!(session.keys("thesis-2024_v3").is_ok());
}

#[test]
fn a_bad_config_names_its_key() {
    let mut c = ZenohConfig::loopback(&[], &["not an endpoint"]);
    let e = ZenohSession::open(&c).unwrap_err().to_string();
    assert!(
        e.contains("connect") && e.contains("not an endpoint"),
        "{e}"
    );
    c.connect.clear();
    c.listen = vec!["tcp/127.0.0.1:0".into()];
    c.prefix = "race*".into();
    let e = ZenohSession::open(&c).unwrap_err().to_string();
    assert!(e.contains("prefix") && e.contains("race*"), "{e}");
    c.prefix = "racecars".into();
    c.queue = 0;
    let e = ZenohSession::open(&c).unwrap_err().to_string();
    assert!(e.contains("queue"), "{e}");
}

#[test]
fn a_client_without_its_router_fails_to_open_naming_it() {
    // A port nobody listens on.
    let at = format!("tcp/127.0.0.1:{}", free_port());
    let mut c = ZenohConfig::loopback(&[], &[&at]);
    c.mode = racecars_transport::Mode::Client;
    // zenoh tries a client's router once (its default): the open fails rather than waits.
    let e = ZenohSession::open(&c).unwrap_err().to_string();
    assert!(e.contains("client") && e.contains(&at), "{e}");
}

#[test]
fn a_receive_only_endpoint_refuses_to_send_and_a_udp_peer_is_refused() {
    let session = ZenohSession::open(&ZenohConfig::loopback(&["tcp/127.0.0.1:0"], &[])).unwrap();
    let keys = session.keys("thesis").unwrap();
    let rx = session
        .endpoint(&keys, None, Some(&keys.estimates()))
        .unwrap();
    let e = rx.send(b"x").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotConnected);
    assert!(e.to_string().contains("no publish key"), "{e}");
    let e = rx
        .reply(&Peer::Udp("127.0.0.1:9".parse().unwrap()), b"x")
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidInput);
    let t0 = Instant::now();
    assert!(
        rx.recv_timeout(&mut [0u8; 8], Duration::from_millis(30))
            .unwrap()
            .is_none()
    );
    assert!(t0.elapsed() >= Duration::from_millis(30));
    assert!(
        !rx.has_subscribers().unwrap(),
        "no publisher: no subscribers"
    );
}

#[test]
fn the_vcus_current_thread_loop_opens_waits_on_and_drops_an_endpoint() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        // Opening, declaring and dropping inside the runtime (zenoh would refuse to block
        // here; the crate moves those calls off the runtime's thread).
        let (a, b) = sessions(64);
        let keys: Keys = a.keys("thesis").unwrap();
        let vpu = a.endpoint(&keys, Some(&keys.estimates()), None).unwrap();
        let vcu: Endpoint = b
            .endpoint(&keys, None, Some(&keys.estimates()))
            .unwrap()
            .into();
        wait_matched(&vpu);
        let mut buf = [0u8; 64];
        // Nothing queued: pending (a wrong readiness would return at once).
        let waited = tokio::time::timeout(Duration::from_millis(50), readable(&vcu)).await;
        assert!(waited.is_err(), "readable without a datagram");
        // A put from another thread wakes the task.
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            vpu.send(b"estimate").unwrap();
            vpu
        });
        tokio::select! {
            r = readable(&vcu) => r.unwrap(),
            _ = tokio::time::sleep(DEADLINE) => panic!("readable did not wake"),
        }
        let (n, from) = vcu
            .try_recv(&mut buf)
            .unwrap()
            .expect("queued when readable");
        assert_eq!(&buf[..n], b"estimate");
        let vpu = sender.join().unwrap();
        assert_eq!(from, Peer::Zenoh(vpu.id()));
        let waited = tokio::time::timeout(Duration::from_millis(50), readable(&vcu)).await;
        assert!(waited.is_err(), "readable after the datagram was taken");
        // Replies and the endpoints' and sessions' drops, still inside the runtime.
        vcu.reply(&from, b"challenge").unwrap();
        drop(vcu);
        drop(vpu);
        drop((a, b));
    });
}

#[test]
fn reply_to_is_printed_as_its_key_chunk() {
    assert_eq!(ReplyTo(0x1234).to_string(), "0000000000001234");
    assert_eq!(
        Peer::Zenoh(ReplyTo(u64::MAX)).to_string(),
        "zenoh endpoint ffffffffffffffff"
    );
}
