//! Real-time settings applied by a service to its real-time thread: scheduling policy and
//! priority, CPU affinity, memory locking and a pre-faulted stack. The OS may refuse (no
//! privilege, `RLIMIT_RTPRIO`, `RLIMIT_MEMLOCK`); the error says which setting and why, and
//! the config's `fallback` decides whether the service runs on without it.

use crate::config::{RealtimeConfig, SchedPolicy};

/// What the OS refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// mlockall failed.
    #[error(
        "cannot lock memory (mlockall): {0}; raise RLIMIT_MEMLOCK (systemd: LimitMEMLOCK=infinity)"
    )]
    LockMemory(String),
    /// sched_setaffinity failed.
    #[error("cannot pin to CPUs {cpus:?}: {why}")]
    Affinity {
        /// The CPUs asked for.
        cpus: Vec<usize>,
        /// The OS's error.
        why: String,
    },
    /// pthread_setschedparam failed.
    #[error(
        "cannot set {policy:?} priority {priority}: {why}; run as root, or raise RLIMIT_RTPRIO (systemd: LimitRTPRIO={priority})"
    )]
    Policy {
        /// The policy asked for.
        policy: SchedPolicy,
        /// The priority asked for.
        priority: u8,
        /// The OS's error.
        why: String,
    },
}

/// The calling thread's policy and priority, read back from the OS.
pub fn current_policy() -> (SchedPolicy, i32) {
    let mut policy = 0;
    // SAFETY: sched_param is plain data; pthread_self is always valid.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc != 0 {
        return (SchedPolicy::Other, 0);
    }
    let p = match policy {
        libc::SCHED_FIFO => SchedPolicy::Fifo,
        libc::SCHED_RR => SchedPolicy::Rr,
        _ => SchedPolicy::Other,
    };
    (p, param.sched_priority)
}

/// Describes a policy as the OS reports it (`SCHED_FIFO/80`).
pub fn describe(policy: SchedPolicy, priority: i32) -> String {
    match policy {
        SchedPolicy::Other => "SCHED_OTHER".into(),
        SchedPolicy::Fifo => format!("SCHED_FIFO/{priority}"),
        SchedPolicy::Rr => format!("SCHED_RR/{priority}"),
    }
}

fn errno(rc: i32) -> String {
    std::io::Error::from_raw_os_error(rc).to_string()
}

/// Touches `STACK_PREFAULT` bytes of stack so the loop never page-faults on it.
const STACK_PREFAULT: usize = 256 * 1024;

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; STACK_PREFAULT];
    for i in (0..STACK_PREFAULT).step_by(4096) {
        // SAFETY: i is inside buf; a volatile write keeps the optimiser from removing it.
        unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    std::hint::black_box(&buf);
}

/// Applies `cfg` to the calling thread, in the order memory → CPUs → policy. Returns the first
/// refusal; with `cfg.fallback` the caller logs it and goes on.
pub fn apply_to_current_thread(cfg: &RealtimeConfig) -> Result<(), RtError> {
    if cfg.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            return Err(RtError::LockMemory(
                std::io::Error::last_os_error().to_string(),
            ));
        }
        prefault_stack();
    }
    if !cfg.cpus.is_empty() {
        // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET writes inside it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &cpu in &cfg.cpus {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            return Err(RtError::Affinity {
                cpus: cfg.cpus.clone(),
                why: std::io::Error::last_os_error().to_string(),
            });
        }
    }
    let policy = match cfg.policy {
        SchedPolicy::Other => libc::SCHED_OTHER,
        SchedPolicy::Fifo => libc::SCHED_FIFO,
        SchedPolicy::Rr => libc::SCHED_RR,
    };
    // SAFETY: sched_param is plain data.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    param.sched_priority = cfg.priority as i32;
    // SAFETY: pthread_self is valid; param is initialised.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) };
    if rc != 0 {
        return Err(RtError::Policy {
            policy: cfg.policy,
            priority: cfg.priority,
            why: errno(rc),
        });
    }
    Ok(())
}

/// Applies `cfg`, honouring `fallback`: returns a line for the log/status saying what is in
/// force (read back from the OS), or the refusal when no fallback is allowed. With
/// `keep_awake`, also keeps `cfg.cpus` awake for the rest of the process ([`keep_awake`]).
pub fn apply_or_fallback(service: &str, cfg: &RealtimeConfig) -> Result<String, RtError> {
    if *cfg == RealtimeConfig::default() {
        return Ok(describe(SchedPolicy::Other, 0));
    }
    let awake = || {
        if cfg.keep_awake {
            format!("; {}", keep_awake(&cfg.cpus))
        } else {
            String::new()
        }
    };
    match apply_to_current_thread(cfg) {
        Ok(()) => {
            let (p, prio) = current_policy();
            Ok(format!("{}{}", describe(p, prio), awake()))
        }
        Err(e) if cfg.fallback => {
            tracing::warn!("{service}: real-time settings refused, running without them: {e}");
            let (p, prio) = current_policy();
            Ok(format!("{} (fallback: {e}){}", describe(p, prio), awake()))
        }
        Err(e) => Err(e),
    }
}

/// Keeps `cpus` out of idle until the process exits, so a timer wakes a real-time thread
/// there at once; returns what is in force, for the log. Where a cpuidle driver exists, the
/// PM QoS CPU latency request of 0 µs keeps every CPU in its polling idle state; where none
/// does (`/sys/devices/system/cpu/cpuidle/current_driver` is `none`: a VM, whose idle halts
/// the virtual CPU), one SCHED_IDLE thread per CPU spins there instead, below every other
/// thread. Nothing is left behind: the request ends when its file closes, the threads with
/// the process. Called again in the same process, it does nothing more.
pub fn keep_awake(cpus: &[usize]) -> String {
    static STARTED: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    STARTED
        .get_or_init(|| {
            let qos = hold_cpu_latency_zero();
            let driver = std::fs::read_to_string("/sys/devices/system/cpu/cpuidle/current_driver")
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|_| "none".into());
            let spin = if driver == "none" {
                let started: Vec<String> = cpus
                    .iter()
                    .filter(|&&cpu| spin_idle_on(cpu))
                    .map(|cpu| cpu.to_string())
                    .collect();
                format!("CPU {} polled", started.join(","))
            } else {
                format!("cpuidle {driver}")
            };
            // Short: it is part of the status detail (`SCHED_FIFO/80; kept awake (PM QoS 0 µs,
            // CPU 1 polled)`).
            format!("kept awake ({qos}, {spin})")
        })
        .clone()
}

/// Opens `/dev/cpu_dma_latency` and writes 0 µs; the request holds while the file is open,
/// which is until the process exits (the file is leaked on purpose).
fn hold_cpu_latency_zero() -> String {
    use std::io::Write;
    match std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|()| f))
    {
        Ok(f) => {
            std::mem::forget(f);
            "PM QoS 0 µs".into()
        }
        Err(e) => {
            tracing::warn!("keep-awake: no PM QoS request: /dev/cpu_dma_latency: {e}");
            "no PM QoS".into()
        }
    }
}

/// Starts a thread pinned to `cpu` at SCHED_IDLE that spins until the process exits; false
/// (and a warning) when it cannot be started or placed.
fn spin_idle_on(cpu: usize) -> bool {
    let (tx, rx) = std::sync::mpsc::channel();
    let spawned = std::thread::Builder::new()
        .name(format!("keep-awake-{cpu}"))
        .stack_size(64 * 1024)
        .spawn(move || {
            // SAFETY: a zeroed cpu_set_t is an empty set; sched_param is plain data.
            let placed = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                let param: libc::sched_param = std::mem::zeroed();
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
                    && libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_IDLE, &param)
                        == 0
            };
            let _ = tx.send(placed);
            if placed {
                loop {
                    std::hint::spin_loop();
                }
            }
        });
    let placed = spawned.is_ok() && rx.recv().unwrap_or(false);
    if !placed {
        tracing::warn!("keep-awake: cannot start an idle-priority thread on CPU {cpu}");
    }
    placed
}
