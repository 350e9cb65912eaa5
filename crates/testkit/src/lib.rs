//! Test helpers shared by the workspace: the counting allocator behind every "allocates
//! nothing after start-up" test.
//!
//! A test binary installs it once, then counts a stretch of work on its own thread:
//!
//! ```ignore
//! #[global_allocator]
//! static GLOBAL: racecars_testkit::CountingAllocator = racecars_testkit::CountingAllocator;
//!
//! let (n, _) = racecars_testkit::allocations(|| work());
//! assert_eq!(n, 0);
//! ```
//!
//! Only allocations (and reallocations) made on a thread that armed the counter count, so
//! other test threads do not disturb it; frees are not counted.
#![warn(missing_docs)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, counting the calls of armed threads.
pub struct CountingAllocator;

fn note() {
    // `try_with`: thread-local storage may be gone while a thread shuts down.
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; counting touches only
// thread-local cells, which do not allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Reset this thread's count and start counting.
pub fn start() {
    COUNT.with(|c| c.set(0));
    ARMED.with(|a| a.set(true));
}

/// Stop counting on this thread; the allocations since [`start`].
pub fn stop() -> usize {
    ARMED.with(|a| a.set(false));
    COUNT.with(Cell::get)
}

/// The allocations `f` made on this thread, and its result.
pub fn allocations<R>(f: impl FnOnce() -> R) -> (usize, R) {
    start();
    let r = f();
    (stop(), r)
}
