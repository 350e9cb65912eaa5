//! The services' time-critical threads ahead of ordinary work on a busy machine.
//!
//! A lab PC runs the VPU, the VCU, a viewer and often a build at once; under the ordinary
//! scheduler a 10 ms control step then waits behind CPU-bound processes for whole time
//! slices, and the car runs on late commands. So the thread that runs each service's loop
//! (`vcu run`'s control loop, `racecars-sim`'s real-time plant and fake VPU, `vpu run`'s frame
//! loop) asks for nice [`SERVICE_NICE`] at start: the scheduler's weights then give it its
//! step at once against nice-0 work, while it still sleeps between steps and cannot starve
//! the machine as a real-time class would. Raising a priority needs root or CAP_SYS_NICE (or
//! an RLIMIT_NICE that allows it); refused, the service says so once on stderr and runs at
//! the ordinary priority. `vcu run`'s `realtime.nice` sets another value, then strictly.
//! Threads started afterwards by that thread inherit it; the recorder's writer and the web
//! view set their own, lower, priority.

/// The nice value a service's loop thread asks for.
pub const SERVICE_NICE: i32 = -10;

/// Set this thread's nice value (Linux: per thread).
pub fn set_this_thread_nice(nice: i32) -> std::io::Result<()> {
    // SAFETY: plain system calls on this thread (its own thread id).
    let r = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, nice)
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Ask for [`SERVICE_NICE`] for this thread, best effort: `Ok` with what was done, or `Err`
/// with the sentence to print when the system refused (the service goes on).
pub fn prefer_this_thread(service: &str) -> Result<String, String> {
    match set_this_thread_nice(SERVICE_NICE) {
        Ok(()) => Ok(format!("{service}: loop thread at nice {SERVICE_NICE}")),
        Err(e) => Err(format!(
            "{service}: could not raise the loop thread to nice {SERVICE_NICE} ({e}): it runs \
             at the ordinary priority, and on a busy machine its steps wait behind other work \
             (run as root, or grant CAP_SYS_NICE or an RLIMIT_NICE of at least {})",
            20 - SERVICE_NICE
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_gets_the_nice_it_asks_for_or_a_reason() {
        // In a thread of its own: the test runner's threads keep their priority.
        std::thread::spawn(|| {
            match prefer_this_thread("test") {
                Ok(done) => {
                    assert!(done.contains("nice -10"), "{done}");
                    // SAFETY: reads this thread's own nice value.
                    let now = unsafe {
                        libc::getpriority(
                            libc::PRIO_PROCESS,
                            libc::syscall(libc::SYS_gettid) as libc::id_t,
                        )
                    };
                    assert_eq!(now, SERVICE_NICE);
                }
                Err(why) => assert!(why.contains("ordinary priority"), "{why}"),
            }
        })
        .join()
        .unwrap();
    }
}
