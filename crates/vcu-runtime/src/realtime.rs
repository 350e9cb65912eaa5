//! Real-time flags of `vcu run`, all opt-in (`[realtime]` in the config, or `--sched-fifo`,
//! `--cpu`, `--mlockall`): SCHED_FIFO priority for the control thread, pinning it to one CPU,
//! and locking the process's memory (mlockall(MCL_CURRENT | MCL_FUTURE)) so no page fault
//! lands in a step.
//!
//! They are applied to the calling thread, the one that runs the control loop (the tokio
//! runtime is current-thread), before the loop starts. A flag that the system refuses is an
//! error that names the flag and the errno (EPERM without CAP_SYS_NICE or an RLIMIT_RTPRIO,
//! EINVAL for a priority out of 1..=99 or a CPU that is not online, ENOMEM / EPERM for
//! mlockall beyond RLIMIT_MEMLOCK): asking for real time and silently not getting it would
//! make a benchmark lie.

use serde::Deserialize;

/// `[realtime]`: every flag is off by default (the control thread's nice is asked for best
/// effort unless `nice` sets it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// SCHED_FIFO with this priority (1..=99 on Linux) for the control thread.
    pub sched_fifo_priority: Option<i32>,
    /// Pin the control thread to this CPU index.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub mlockall: bool,
    /// The control thread's nice value (-20..=19), strictly: a refusal is an error. Unset:
    /// `racecars_transport::priority::SERVICE_NICE`, best effort (a refusal is a warning).
    pub nice: Option<i32>,
}

impl RealtimeConfig {
    /// Whether any flag is on.
    pub fn any(&self) -> bool {
        self.sched_fifo_priority.is_some() || self.cpu.is_some() || self.mlockall
    }
}

/// The symbolic name of the errno values these calls return.
fn errno_name(code: i32) -> &'static str {
    match code {
        libc::EPERM => "EPERM",
        libc::EINVAL => "EINVAL",
        libc::ENOMEM => "ENOMEM",
        libc::EAGAIN => "EAGAIN",
        libc::ESRCH => "ESRCH",
        libc::EFAULT => "EFAULT",
        _ => "errno",
    }
}

/// "EPERM (Operation not permitted, os error 1)".
fn errno_text(code: i32) -> String {
    format!(
        "{} ({})",
        errno_name(code),
        std::io::Error::from_raw_os_error(code)
    )
}

/// A flag the system refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealtimeError {
    /// The flag, as the config key and the CLI option.
    pub flag: &'static str,
    /// The value asked for.
    pub value: String,
    /// The system call.
    pub call: &'static str,
    /// The errno, by name and text.
    pub reason: String,
    /// What usually causes it.
    pub hint: &'static str,
    /// The raw errno (0 when refused before the call).
    pub errno: i32,
}

impl std::fmt::Display for RealtimeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "real-time flag {} = {}: {} failed: {}{}",
            self.flag, self.value, self.call, self.reason, self.hint
        )
    }
}

impl std::error::Error for RealtimeError {}

const FIFO_FLAG: &str = "realtime.sched_fifo_priority (--sched-fifo)";
const CPU_FLAG: &str = "realtime.cpu (--cpu)";
const MLOCK_FLAG: &str = "realtime.mlockall (--mlockall)";

/// SCHED_FIFO at `priority` for the calling thread.
pub fn set_fifo(priority: i32) -> Result<(), RealtimeError> {
    // SAFETY: sched_get_priority_{min,max} take a policy constant and touch no memory.
    let (lo, hi) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread; `param` lives across the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return Ok(());
    }
    Err(RealtimeError {
        flag: FIFO_FLAG,
        value: if lo <= hi {
            format!("{priority} (SCHED_FIFO allows {lo}..={hi} here)")
        } else {
            priority.to_string()
        },
        call: "pthread_setschedparam(SCHED_FIFO)",
        reason: errno_text(rc),
        hint: match rc {
            libc::EPERM => {
                ": needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO (ulimit -r) at least this high"
            }
            libc::EINVAL => ": priority out of range",
            _ => "",
        },
        errno: rc,
    })
}

/// Pin the calling thread to `cpu`.
pub fn pin_cpu(cpu: usize) -> Result<(), RealtimeError> {
    let setsize = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= setsize {
        return Err(RealtimeError {
            flag: CPU_FLAG,
            value: cpu.to_string(),
            call: "sched_setaffinity",
            reason: errno_text(libc::EINVAL),
            hint: ": beyond CPU_SETSIZE",
            errno: libc::EINVAL,
        });
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; `cpu` is below its size (checked), and
    // sched_setaffinity reads the set we own for the calling thread (pid 0).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        return Ok(());
    }
    let code = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
    Err(RealtimeError {
        flag: CPU_FLAG,
        value: cpu.to_string(),
        call: "sched_setaffinity",
        reason: errno_text(code),
        hint: match code {
            libc::EINVAL => ": no such online CPU (or outside this process's cpuset)",
            libc::EPERM => ": not permitted (CAP_SYS_NICE)",
            _ => "",
        },
        errno: code,
    })
}

/// Lock the process's current and future pages in memory.
pub fn lock_memory() -> Result<(), RealtimeError> {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return Ok(());
    }
    let code = std::io::Error::last_os_error().raw_os_error().unwrap_or(0);
    Err(RealtimeError {
        flag: MLOCK_FLAG,
        value: "true".into(),
        call: "mlockall(MCL_CURRENT | MCL_FUTURE)",
        reason: errno_text(code),
        hint: match code {
            libc::ENOMEM | libc::EPERM => {
                ": RLIMIT_MEMLOCK (ulimit -l) too small, or no CAP_IPC_LOCK"
            }
            _ => "",
        },
        errno: code,
    })
}

/// Apply the flags that are on, to the calling thread (and process for mlockall), in the order
/// memory, CPU, priority (so the thread is where it belongs before it turns real-time).
/// Returns what was applied, one phrase per flag, for the log.
pub fn apply(cfg: &RealtimeConfig) -> Result<Vec<String>, RealtimeError> {
    let mut done = Vec::new();
    if cfg.mlockall {
        lock_memory()?;
        done.push("mlockall(MCL_CURRENT | MCL_FUTURE)".to_string());
    }
    if let Some(cpu) = cfg.cpu {
        pin_cpu(cpu)?;
        done.push(format!("control thread pinned to CPU {cpu}"));
    }
    if let Some(p) = cfg.sched_fifo_priority {
        set_fifo(p)?;
        done.push(format!("control thread SCHED_FIFO priority {p}"));
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_is_applied_by_default() {
        let c = RealtimeConfig::default();
        assert!(!c.any());
        assert_eq!(apply(&c), Ok(Vec::new()));
    }

    #[test]
    fn an_invalid_priority_fails_naming_the_flag_and_errno() {
        // Run in a thread of its own, so a success (which would be a bug) cannot leave the
        // test harness's thread real-time. 100 is above Linux's SCHED_FIFO maximum (99);
        // root or not, the kernel answers EINVAL.
        let e = std::thread::spawn(|| set_fifo(100))
            .join()
            .expect("thread")
            .expect_err("priority 100 must be refused");
        assert_eq!(e.errno, libc::EINVAL);
        let msg = e.to_string();
        assert!(msg.contains("realtime.sched_fifo_priority"), "{msg}");
        assert!(msg.contains("--sched-fifo"), "{msg}");
        assert!(msg.contains("EINVAL"), "{msg}");
        assert!(msg.contains("100"), "{msg}");
        let e = std::thread::spawn(|| set_fifo(-1))
            .join()
            .expect("thread")
            .expect_err("negative priority");
        assert_eq!(e.errno, libc::EINVAL, "{e}");
    }

    #[test]
    fn an_invalid_cpu_fails_naming_the_flag_and_errno() {
        // CPU 1000 is below CPU_SETSIZE (1024) but no machine this runs on has it online:
        // the kernel answers EINVAL. 5000 is beyond the set and refused before the call.
        for cpu in [1000, 5000] {
            let e = std::thread::spawn(move || pin_cpu(cpu))
                .join()
                .expect("thread")
                .expect_err("no such CPU");
            assert_eq!(e.errno, libc::EINVAL, "{e}");
            let msg = e.to_string();
            assert!(
                msg.contains("realtime.cpu") && msg.contains("--cpu"),
                "{msg}"
            );
            assert!(
                msg.contains("EINVAL") && msg.contains(&cpu.to_string()),
                "{msg}"
            );
        }
    }

    #[test]
    fn apply_stops_at_the_first_refused_flag() {
        let c = RealtimeConfig {
            sched_fifo_priority: Some(100),
            cpu: Some(1000),
            mlockall: false,
            nice: None,
        };
        let e = std::thread::spawn(move || apply(&c))
            .join()
            .expect("thread")
            .expect_err("cpu refused");
        // The CPU comes before the priority, so the CPU is the flag named.
        assert_eq!(e.flag, CPU_FLAG);
    }
}
