//! The fixed-rate control loop: absolute deadlines on `CLOCK_MONOTONIC`, one generator step per
//! cycle, setpoint every cycle, status every `status_every` cycles, overruns counted.
//!
//! Nothing in the cycle allocates, locks or logs (the benchmark counts allocations); the I/O
//! behind [`LoopIo`] must keep that promise too (iceoryx2 loans and copies into shared memory).

use crate::motion::Generator;
use softjig_shared::time::{Histogram, monotonic_ns, sleep_until_ns};
use softjig_shared::{LoopCount, MotionStatus, RobotSetpoint};

/// What the I/O says at the start of a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// Keep running.
    Continue,
    /// Shut down: brake to rest (jerk-limited), then end the loop.
    Shutdown,
}

/// The loop's seam to the world: inputs in, setpoints and status out.
pub trait LoopIo {
    /// Delivers pending inputs (commands, E-stops, heartbeats) to the generator.
    fn poll(&mut self, generator: &mut Generator, now_ns: u64) -> Poll;
    /// Publishes this cycle's setpoint.
    fn publish_setpoint(&mut self, setpoint: &RobotSetpoint);
    /// Publishes the motion status.
    fn publish_status(&mut self, status: &MotionStatus);
}

/// The loop's timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopConfig {
    /// Cycle period, ns (1 000 000 at 1 kHz).
    pub period_ns: u64,
    /// Publish the status every this many cycles.
    pub status_every: u64,
    /// Stop after this many cycles (benchmarks); `u64::MAX` to run until shutdown.
    pub max_cycles: u64,
}

impl LoopConfig {
    /// From rates in Hz.
    pub fn from_rates(rate_hz: f64, status_rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz).round() as u64,
            status_every: (rate_hz / status_rate_hz).round().max(1.0) as u64,
            max_cycles: u64::MAX,
        }
    }
}

/// The timing of one cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleTiming {
    /// The cycle's deadline (its planned start), ns.
    pub deadline_ns: u64,
    /// When the cycle actually started, ns.
    pub woke_ns: u64,
    /// Time spent in poll + step + publish, ns.
    pub compute_ns: u64,
}

/// The loop's timing over a run, for the log at exit: how late each cycle woke (the scheduler
/// and the host) apart from how long it ran (this code), so an overrun names its cause.
#[derive(Debug, Clone, Default)]
pub struct LoopTiming {
    /// Wake-up time − deadline.
    pub wake_late: Histogram,
    /// poll + step + publish.
    pub compute: Histogram,
}

impl LoopTiming {
    /// Records one cycle (no allocation).
    pub fn record(&mut self, t: &CycleTiming) {
        self.wake_late
            .record(t.woke_ns.saturating_sub(t.deadline_ns));
        self.compute.record(t.compute_ns);
    }

    /// One line for the log.
    pub fn summary(&self) -> String {
        format!(
            "woke late p50 {:.0} µs p99 {:.0} µs max {:.0} µs; compute p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
            self.wake_late.quantile_us(0.5),
            self.wake_late.quantile_us(0.99),
            self.wake_late.max_us(),
            self.compute.quantile_us(0.5),
            self.compute.quantile_us(0.99),
            self.compute.max_us(),
        )
    }
}

/// Sets this thread's timer slack to 1 ns (Linux's default for normal threads is 50 µs, which
/// would let every `clock_nanosleep` wake up to 50 µs late).
fn reduce_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes an unsigned long and touches no memory.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

/// Runs the loop until the I/O asks for shutdown and the TCP is at rest (or `max_cycles`).
/// `observe` sees each cycle's timing (the benchmark and the service record it).
pub fn run(
    generator: &mut Generator,
    io: &mut impl LoopIo,
    cfg: &LoopConfig,
    mut observe: impl FnMut(&CycleTiming),
) -> LoopCount {
    let mut report = LoopCount::default();
    reduce_timer_slack();
    let mut deadline = monotonic_ns() + cfg.period_ns;
    let mut shutting_down = false;
    while report.cycles < cfg.max_cycles {
        sleep_until_ns(deadline);
        let woke = monotonic_ns();
        if io.poll(generator, woke) == Poll::Shutdown && !shutting_down {
            shutting_down = true;
            if generator.is_moving() {
                generator.stop("shutdown");
            }
        }
        let setpoint = generator.step(woke);
        io.publish_setpoint(&setpoint);
        report.cycles += 1;
        let done = shutting_down && !generator.is_moving();
        if report.cycles.is_multiple_of(cfg.status_every) || done {
            io.publish_status(&generator.status(&report, woke));
        }
        let end = monotonic_ns();
        observe(&CycleTiming {
            deadline_ns: deadline,
            woke_ns: woke,
            compute_ns: end - woke,
        });
        if done {
            break;
        }
        deadline += cfg.period_ns;
        if end > deadline {
            // Missed one or more deadlines: count them and resume on the next future one, so
            // a stall does not turn into a burst of catch-up cycles.
            let missed = (end - deadline) / cfg.period_ns + 1;
            report.overruns += missed;
            report.late_cycles += 1;
            deadline += missed * cfg.period_ns;
        }
    }
    report
}
