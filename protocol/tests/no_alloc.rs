//! Encoding, decoding and receiving allocate nothing: a counting allocator watches this
//! thread while they run.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use racecars_protocol::{Encoder, Key, MAX_DATAGRAM_LEN, Receiver, decode};
use rand::SeedableRng;

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(Cell::get) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made on this thread by `f`.
fn allocations(f: impl FnOnce()) -> u64 {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
    f();
    ARMED.with(|a| a.set(false));
    COUNT.with(Cell::get)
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
