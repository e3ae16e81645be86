//! Realtime mode (`--realtime`): lock memory, SCHED_FIFO and optional CPU pinning for the
//! thread that runs the 512 Hz loop. The only module with OS calls of its own.
//!
//! Called on the main thread before any interface is opened: threads spawned later (the
//! in-process emulator of `record --iface sim`, the frame-log writer) inherit the policy,
//! and `MCL_FUTURE` covers every allocation that follows.
//!
//! Policy (docs/GUIDE.md, *Realtime mode*): a request that can never work (a priority outside
//! SCHED_FIFO's range, a CPU this process may not run on) is bad input and refused; a step the
//! OS does not permit (no CAP_SYS_NICE / RLIMIT_RTPRIO, no CAP_IPC_LOCK / RLIMIT_MEMLOCK) is
//! one warning naming what failed, why and how to grant it, and the run continues without
//! it, unless `--realtime=require`, which refuses before anything moves.

use std::io;

/// Default SCHED_FIFO priority: above every normal thread and the kernel's default threaded
/// IRQ handlers (50), below the kernel's own watchdog/migration threads (99).
pub const DEFAULT_PRIORITY: i32 = 50;

/// What `--realtime` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1..=99 on Linux).
    pub priority: i32,
    /// Pin the calling thread to this CPU.
    pub cpu: Option<usize>,
    /// Refuse to run when a step is not permitted (instead of warning and continuing).
    pub require: bool,
}

/// One step of realtime mode that failed.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("--rt-priority {priority}: SCHED_FIFO priorities are {min}..={max} on this system")]
    InvalidPriority { priority: i32, min: i32, max: i32 },
    #[error("--cpu {cpu}: this process may run on CPUs {allowed} only")]
    InvalidCpu { cpu: usize, allowed: String },
    #[error("locking memory (mlockall MCL_CURRENT|MCL_FUTURE) failed: {source}")]
    LockMemory { source: io::Error },
    #[error("SCHED_FIFO at priority {priority} (sched_setscheduler) failed: {source}")]
    Scheduler { priority: i32, source: io::Error },
    #[error("pinning to CPU {cpu} (sched_setaffinity) failed: {source}")]
    Affinity { cpu: usize, source: io::Error },
    #[error("{what} failed: {source}")]
    Query {
        what: &'static str,
        source: io::Error,
    },
}

impl RtError {
    /// A request that can never succeed (bad input), as opposed to one the OS refused.
    pub fn is_invalid_request(&self) -> bool {
        matches!(
            self,
            RtError::InvalidPriority { .. } | RtError::InvalidCpu { .. }
        )
    }

    /// How to grant what was refused (empty for invalid requests).
    pub fn hint(&self) -> String {
        let denied = |e: &io::Error| {
            matches!(e.raw_os_error(), Some(libc::EPERM) | Some(libc::ENOMEM))
                || e.kind() == io::ErrorKind::PermissionDenied
        };
        match self {
            RtError::LockMemory { source } if denied(source) => {
                "it needs CAP_IPC_LOCK or a memlock limit of at least the process size: \
                 `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v eodtune)`, or \
                 `ulimit -l unlimited` (as root), or `USER - memlock unlimited` in \
                 /etc/security/limits.conf (log in again)"
                    .into()
            }
            RtError::Scheduler { priority, source } if denied(source) => format!(
                "it needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority}: \
                 `sudo setcap cap_sys_nice,cap_ipc_lock+ep $(command -v eodtune)`, or \
                 `ulimit -r {priority}` (as root), or `USER - rtprio {priority}` in \
                 /etc/security/limits.conf (log in again); inside a container also \
                 `--cap-add SYS_NICE` and, under cgroup v1, a realtime budget \
                 (cpu.rt_runtime_us)"
            ),
            RtError::Affinity { .. } => {
                "the CPU may be outside this process's cpuset (see `taskset -p $$`)".into()
            }
            _ => String::new(),
        }
    }
}

/// What realtime mode achieved.
#[derive(Debug, Default)]
pub struct RtStatus {
    pub memory_locked: bool,
    /// SCHED_FIFO priority in force, if set.
    pub fifo_priority: Option<i32>,
    /// CPU pinned to, if any.
    pub cpu: Option<usize>,
    /// Steps the OS refused (only when not `require`).
    pub failures: Vec<RtError>,
}

impl RtStatus {
    /// One line for stderr.
    pub fn summary(&self) -> String {
        format!(
            "realtime: memory {}, {}, {}",
            if self.memory_locked {
                "locked"
            } else {
                "NOT locked"
            },
            self.fifo_priority
                .map_or("SCHED_FIFO NOT set".to_string(), |p| {
                    format!("SCHED_FIFO priority {p}")
                }),
            self.cpu
                .map_or("not pinned".to_string(), |c| format!("pinned to CPU {c}"))
        )
    }

    /// The one warning for what the OS refused, or `None` when everything held.
    pub fn warning(&self) -> Option<String> {
        if self.failures.is_empty() {
            return None;
        }
        let parts: Vec<String> = self
            .failures
            .iter()
            .map(|e| {
                let hint = e.hint();
                if hint.is_empty() {
                    e.to_string()
                } else {
                    format!("{e}; {hint}")
                }
            })
            .collect();
        Some(format!(
            "realtime mode incomplete, continuing without it ({}). {}. \
             Pass --realtime=require to refuse instead.",
            self.summary(),
            parts.join(". ")
        ))
    }
}

/// SCHED_FIFO's priority range on this system.
fn fifo_range() -> Result<(i32, i32), RtError> {
    // SAFETY: plain syscalls with an integer argument and no memory passed.
    #[allow(unsafe_code)]
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if min < 0 || max < 0 {
        return Err(RtError::Query {
            what: "sched_get_priority_min/max(SCHED_FIFO)",
            source: io::Error::last_os_error(),
        });
    }
    Ok((min, max))
}

/// The CPUs the calling thread may run on.
fn allowed_cpus() -> Result<Vec<usize>, RtError> {
    // SAFETY: `set` is a plain bit set owned by this frame; sched_getaffinity writes at most
    // `size_of::<cpu_set_t>()` bytes into it, and CPU_ISSET only reads it.
    #[allow(unsafe_code)]
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(RtError::Query {
                what: "sched_getaffinity",
                source: io::Error::last_os_error(),
            });
        }
        Ok((0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect())
    }
}

/// Check a request without changing anything: the errors that are bad input.
pub fn validate(req: &RtRequest) -> Result<(), RtError> {
    let (min, max) = fifo_range()?;
    if !(min..=max).contains(&req.priority) {
        return Err(RtError::InvalidPriority {
            priority: req.priority,
            min,
            max,
        });
    }
    if let Some(cpu) = req.cpu {
        let allowed = allowed_cpus()?;
        if !allowed.contains(&cpu) {
            return Err(RtError::InvalidCpu {
                cpu,
                allowed: format!("{allowed:?}"),
            });
        }
    }
    Ok(())
}

fn lock_memory() -> Result<(), RtError> {
    // SAFETY: mlockall takes flags only; it changes paging, not memory contents.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        return Err(RtError::LockMemory {
            source: io::Error::last_os_error(),
        });
    }
    Ok(())
}

fn set_fifo(priority: i32) -> Result<(), RtError> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param that outlives the call; pid 0 is the calling
    // thread (Linux applies the policy per thread).
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(RtError::Scheduler {
            priority,
            source: io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// The CPUs the process could run on before `--cpu` pinned the loop's thread.
static UNPINNED: std::sync::OnceLock<libc::cpu_set_t> = std::sync::OnceLock::new();

/// For a thread the 512 Hz loop starts beside it (the design, run between ticks): normal
/// scheduling, and the CPUs the process had before `--cpu`. Created from the loop's thread
/// it inherits SCHED_FIFO at the loop's priority and its one CPU, and would keep the loop
/// from answering ticks until it is done. Nothing without realtime mode; a refusal is only
/// logged (the work still runs, at worst as before).
pub fn demote_worker_thread() {
    if state().is_none() {
        return;
    }
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid sched_param that outlives the call; pid 0 is the calling
    // thread.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if rc != 0 {
        tracing::debug!(error = %io::Error::last_os_error(), "worker thread: SCHED_OTHER refused");
    }
    if let Some(set) = UNPINNED.get() {
        // SAFETY: `set` is a valid cpu_set_t read by sched_getaffinity; the kernel only
        // reads it.
        #[allow(unsafe_code)]
        let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) };
        if rc != 0 {
            tracing::debug!(error = %io::Error::last_os_error(), "worker thread: affinity refused");
        }
    }
}

/// The calling thread's CPU set.
fn current_affinity() -> Option<libc::cpu_set_t> {
    // SAFETY: `set` is a plain bit set owned by this frame; sched_getaffinity writes at most
    // its size.
    #[allow(unsafe_code)]
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        (libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0)
            .then_some(set)
    }
}

fn pin(cpu: usize) -> Result<(), RtError> {
    if let Some(set) = current_affinity() {
        let _ = UNPINNED.set(set);
    }
    // SAFETY: `set` is a zeroed cpu_set_t owned by this frame, `cpu` was checked to be below
    // CPU_SETSIZE (it is one of the allowed CPUs), and the kernel only reads the set.
    #[allow(unsafe_code)]
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(RtError::Affinity {
            cpu,
            source: io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// Enter realtime mode on the calling thread. `Err` for an invalid request, and with
/// `require` for the first step the OS refused; otherwise what held and what did not.
pub fn enter(req: &RtRequest) -> Result<RtStatus, RtError> {
    validate(req)?;
    let mut status = RtStatus::default();
    let step = |r: Result<(), RtError>, status: &mut RtStatus| -> Result<bool, RtError> {
        match r {
            Ok(()) => Ok(true),
            Err(e) if req.require => Err(e),
            Err(e) => {
                status.failures.push(e);
                Ok(false)
            }
        }
    };
    status.memory_locked = step(lock_memory(), &mut status)?;
    if step(set_fifo(req.priority), &mut status)? {
        status.fifo_priority = Some(req.priority);
    }
    if let Some(cpu) = req.cpu
        && step(pin(cpu), &mut status)?
    {
        status.cpu = Some(cpu);
    }
    Ok(status)
}

/// What realtime mode achieved in this process (for the timing summary), once entered.
static ENTERED: std::sync::OnceLock<RtState> = std::sync::OnceLock::new();

/// The part of [`RtStatus`] the timing summary reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct RtState {
    pub memory_locked: bool,
    pub fifo_priority: Option<i32>,
    pub cpu: Option<usize>,
}

/// Realtime mode as entered by [`apply`], or `None` without `--realtime`.
pub fn state() -> Option<RtState> {
    ENTERED.get().copied()
}

/// `--realtime` from the command line: nothing without it; an invalid request, or with
/// `--realtime=require` a refused step, is bad input (exit 2, before anything moved); a
/// refused step otherwise is one warning on stderr.
pub fn apply(args: &crate::cli::RtArgs) -> anyhow::Result<()> {
    let Some(mode) = args.realtime else {
        return Ok(());
    };
    let req = RtRequest {
        priority: args.rt_priority,
        cpu: args.cpu,
        require: mode == crate::cli::RealtimeArg::Require,
    };
    let status = enter(&req).map_err(|e| {
        let hint = e.hint();
        crate::BadInput::msg(if e.is_invalid_request() {
            format!("--realtime: {e}")
        } else if hint.is_empty() {
            format!("--realtime=require: {e}")
        } else {
            format!("--realtime=require: {e}; {hint}")
        })
    })?;
    match status.warning() {
        Some(w) => eprintln!("eodtune: warning: {w}"),
        None => eprintln!("eodtune: {}", status.summary()),
    }
    let _ = ENTERED.set(RtState {
        memory_locked: status.memory_locked,
        fifo_priority: status.fifo_priority,
        cpu: status.cpu,
    });
    Ok(())
}

/// This process's resident set size, kB (`VmRSS` in /proc/self/status), if readable.
pub fn vm_rss_kb() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_the_fifo_range_is_an_invalid_request() {
        for priority in [0, 100, -5] {
            let req = RtRequest {
                priority,
                cpu: None,
                require: false,
            };
            let e = enter(&req).expect_err("refused");
            assert!(
                matches!(e, RtError::InvalidPriority { priority: p, min: 1, max: 99 } if p == priority),
                "{e:?}"
            );
            assert!(e.is_invalid_request());
            assert!(e.to_string().contains("1..=99"), "{e}");
        }
    }

    #[test]
    fn a_cpu_outside_the_affinity_mask_is_an_invalid_request() {
        let req = RtRequest {
            priority: DEFAULT_PRIORITY,
            cpu: Some(100_000),
            require: true,
        };
        let e = validate(&req).expect_err("refused");
        assert!(
            matches!(e, RtError::InvalidCpu { cpu: 100_000, .. }),
            "{e:?}"
        );
        assert!(e.is_invalid_request());
    }

    #[test]
    fn a_refused_step_names_how_to_grant_it() {
        let e = RtError::Scheduler {
            priority: 50,
            source: io::Error::from_raw_os_error(libc::EPERM),
        };
        assert!(!e.is_invalid_request());
        assert!(e.hint().contains("cap_sys_nice") && e.hint().contains("rtprio 50"));
        let status = RtStatus {
            memory_locked: true,
            failures: vec![e],
            ..RtStatus::default()
        };
        let w = status.warning().expect("a warning");
        assert!(w.contains("SCHED_FIFO at priority 50") && w.contains("--realtime=require"));
        let m = RtError::LockMemory {
            source: io::Error::from_raw_os_error(libc::ENOMEM),
        };
        assert!(m.hint().contains("memlock"));
    }

    #[test]
    fn vm_rss_is_read() {
        assert!(vm_rss_kb().is_some_and(|kb| kb > 0));
    }
}
