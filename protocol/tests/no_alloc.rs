//! Encoding, decoding and receiving allocate nothing: a counting allocator watches this
//! thread while they run.

mod common;

use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Receiver, decode};
use rand::SeedableRng;

#[global_allocator]
static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;

/// Allocations made on this thread by `f`.
fn allocations(f: impl FnOnce()) -> usize {
    racecars_testkit::allocations(f).0
}

#[test]
fn control_path_does_not_allocate() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let msgs: Vec<_> = (0..300).map(|_| common::random_message(&mut rng)).collect();
    let key = Key::from_bytes(&common::KEY_A).unwrap();
    // Everything that may allocate is built before counting starts.
    let mut crc = Encoder::new(1, None);
    let mut hmac = Encoder::new(2, Some(key.clone()));
    let mut rx_crc = Receiver::new(None, 4);
    let mut rx_hmac = Receiver::new(Some(key.clone()), 4);
    let mut out = [0u8; MAX_DATAGRAM_LEN];
    let mut decoded = 0;
    let n = allocations(|| {
        // The keyed handshake: refused, challenged, taken.
        let len = hmac.encode(&common::command(0), &mut out).unwrap();
        let refused = rx_hmac.try_receive(&out[..len]).unwrap_err();
        let c = rx_hmac.challenge_for(&refused, 0.0).unwrap();
        let len = crc.encode(&c.into(), &mut out).unwrap();
        assert!(hmac.take_challenge_datagram(&out[..len]).is_err()); // CRC: no key
        assert!(hmac.take_challenge(&c));
        for m in &msgs {
            let len = crc.encode(m, &mut out).unwrap();
            decoded += usize::from(decode(&out[..len], None).is_ok());
            decoded += usize::from(rx_crc.receive(&out[..len]).is_some());
            out[len - 1] ^= 1;
            decoded += usize::from(rx_crc.receive(&out[..len]).is_some());
            let len = hmac.encode(m, &mut out).unwrap();
            decoded += usize::from(rx_hmac.receive(&out[..len]).is_some());
        }
    });
    assert_eq!(decoded, 3 * msgs.len(), "the counted work really ran");
    assert_eq!(n, 0, "allocations on the encode/decode path");
    // The counter does count: a Vec allocates.
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 10]))) >= 1);
}
