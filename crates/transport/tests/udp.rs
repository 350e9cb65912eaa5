//! The UDP endpoint on loopback: what is sent arrives byte for byte from the sender's address,
//! replies reach the sender, the non-blocking and bounded waits return `None` when nothing
//! comes, and the async readiness works in a current-thread tokio runtime (the VCU's).
//!
//! No test asserts how fast anything is (the latency benchmark measures that): the waits
//! below are generous upper bounds for something that should happen at once, and a timeout
//! is only checked to have waited at least its length.

use std::io::ErrorKind;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use racecars_transport::{Endpoint, Peer, Transport, UdpEndpoint, readable};

/// Long enough for a loopback datagram on a loaded machine; only reached on failure.
const ARRIVAL: Duration = Duration::from_secs(5);

fn any_port() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// A receiver, and a sender whose destination is the receiver.
fn pair() -> (UdpEndpoint, UdpEndpoint) {
    let rx = UdpEndpoint::bind(any_port(), None).unwrap();
    let tx = UdpEndpoint::bind(any_port(), Some(rx.local_addr())).unwrap();
    (tx, rx)
}

fn datagram(len: usize, seed: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u8).wrapping_mul(31) ^ seed)
        .collect()
}

#[test]
fn a_datagram_arrives_whole_from_the_senders_address() {
    let (tx, rx) = pair();
    assert_ne!(
        rx.local_addr().port(),
        0,
        "port 0 was replaced by the bound port"
    );
    let mut buf = [0u8; 2048];
    for (i, len) in [1usize, 300, 1250].into_iter().enumerate() {
        let d = datagram(len, i as u8);
        tx.send(&d).unwrap();
        let (n, from) = rx
            .recv_timeout(&mut buf, ARRIVAL)
            .unwrap()
            .expect("arrived");
        assert_eq!(&buf[..n], &d[..]);
        assert_eq!(from, Peer::Udp(tx.local_addr()));
    }
}

#[test]
fn a_reply_reaches_the_sender() {
    let (tx, rx) = pair();
    let mut buf = [0u8; 64];
    tx.send(b"estimate").unwrap();
    let (_, from) = rx
        .recv_timeout(&mut buf, ARRIVAL)
        .unwrap()
        .expect("arrived");
    rx.reply(&from, b"challenge").unwrap();
    let (n, back_from) = tx.recv_timeout(&mut buf, ARRIVAL).unwrap().expect("reply");
    assert_eq!(&buf[..n], b"challenge");
    assert_eq!(back_from, Peer::Udp(rx.local_addr()));
}

#[test]
fn nothing_queued_is_none_at_once_and_a_timeout_waits_its_length() {
    let (_tx, rx) = pair();
    let mut buf = [0u8; 64];
    assert!(rx.try_recv(&mut buf).unwrap().is_none());
    assert!(rx.recv_timeout(&mut buf, Duration::ZERO).unwrap().is_none());
    let timeout = Duration::from_millis(30);
    let t0 = Instant::now();
    assert!(rx.recv_timeout(&mut buf, timeout).unwrap().is_none());
    // A lower bound only: a loaded machine may wake us later, never earlier.
    assert!(t0.elapsed() >= timeout, "returned after {:?}", t0.elapsed());
}

#[test]
fn a_long_datagram_is_truncated_to_the_buffer() {
    let (tx, rx) = pair();
    tx.send(&datagram(100, 7)).unwrap();
    let mut small = [0u8; 10];
    let (n, _) = rx
        .recv_timeout(&mut small, ARRIVAL)
        .unwrap()
        .expect("arrived");
    assert_eq!(n, 10);
    assert_eq!(&small[..], &datagram(100, 7)[..10]);
    // The rest of that datagram is gone, not read as another one.
    assert!(rx.try_recv(&mut small).unwrap().is_none());
}

#[test]
fn a_receiver_without_destination_refuses_to_send_and_says_why() {
    let rx = UdpEndpoint::bind(any_port(), None).unwrap();
    let e = rx.send(b"x").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotConnected);
    let msg = e.to_string();
    assert!(
        msg.contains("no destination") && msg.contains(&rx.local_addr().to_string()),
        "{msg}"
    );
}

#[test]
fn sending_to_a_peer_not_up_yet_is_not_an_error() {
    // A port nobody listens on: bind one, learn its number, close it.
    let gone = UdpEndpoint::bind(any_port(), None).unwrap().local_addr();
    let tx = UdpEndpoint::bind(any_port(), Some(gone)).unwrap();
    for _ in 0..5 {
        tx.send(b"estimate").unwrap();
    }
    // And the ICMP errors those sends may cause are not reported as received datagrams.
    let mut buf = [0u8; 16];
    assert!(tx.try_recv(&mut buf).unwrap().is_none());
}

#[test]
fn a_zenoh_peer_is_refused_by_a_udp_endpoint() {
    let (tx, _rx) = pair();
    let e = tx
        .reply(&Peer::Zenoh(racecars_transport::ReplyTo(1)), b"x")
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidInput);
    assert!(e.to_string().contains("not a UDP address"), "{e}");
}

#[test]
fn a_bind_error_names_the_address() {
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap();
    // SO_REUSEADDR does not let two UDP sockets share a unicast port unless both set it:
    // the std socket above did not.
    let e = UdpEndpoint::bind(addr, None).unwrap_err();
    assert!(e.to_string().contains(&addr.to_string()), "{e}");
}

#[test]
fn poll_readable_without_a_runtime_says_it_needs_one() {
    let (_tx, rx) = pair();
    let waker = std::task::Waker::noop();
    let mut cx = std::task::Context::from_waker(waker);
    match rx.poll_readable(&mut cx) {
        std::task::Poll::Ready(Err(e)) => assert!(e.to_string().contains("tokio runtime"), "{e}"),
        other => panic!("expected an error, got {other:?}"),
    }
}

#[test]
fn readable_wakes_a_current_thread_runtime_and_only_for_a_datagram() {
    let (tx, rx) = pair();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut buf = [0u8; 64];
        // Nothing queued: readable stays pending (a wrong readiness would return at once).
        let waited = tokio::time::timeout(Duration::from_millis(50), readable(&rx)).await;
        assert!(waited.is_err(), "readable without a datagram");

        // A datagram sent while the task waits (from another thread) wakes it.
        let sender = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            tx.send(b"wake").unwrap();
            tx
        });
        tokio::select! {
            r = readable(&rx) => r.unwrap(),
            _ = tokio::time::sleep(ARRIVAL) => panic!("readable did not wake"),
        }
        let (n, _) = rx
            .try_recv(&mut buf)
            .unwrap()
            .expect("queued when readable");
        assert_eq!(&buf[..n], b"wake");
        let tx = sender.join().unwrap();

        // Taken: pending again, although tokio saw the socket readable before.
        let waited = tokio::time::timeout(Duration::from_millis(50), readable(&rx)).await;
        assert!(waited.is_err(), "readable after the datagram was taken");

        // Two queued datagrams: readable at once for each, then pending.
        tx.send(b"one").unwrap();
        tx.send(b"two").unwrap();
        for want in [&b"one"[..], b"two"] {
            tokio::time::timeout(ARRIVAL, readable(&rx))
                .await
                .expect("readable")
                .unwrap();
            let (n, _) = rx.try_recv(&mut buf).unwrap().unwrap();
            assert_eq!(&buf[..n], want);
        }
        assert!(rx.try_recv(&mut buf).unwrap().is_none());
    });
}

#[test]
fn an_endpoint_holds_either_kind_behind_one_type() {
    let (tx, rx) = pair();
    let tx: Endpoint = tx.into();
    let rx: Box<dyn Transport> = Box::new(Endpoint::from(rx));
    tx.send(b"via Endpoint").unwrap();
    let mut buf = [0u8; 64];
    let (n, _) = rx
        .recv_timeout(&mut buf, ARRIVAL)
        .unwrap()
        .expect("arrived");
    assert_eq!(&buf[..n], b"via Endpoint");
    assert_eq!(rx.dropped(), 0);
}
