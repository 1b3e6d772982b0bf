//! `cargo xtask bench trajgen`: the control loop's compute time and period jitter.
//!
//! * compute: one 6-DoF online update (`Generator::step`) per sample, with a re-target every
//!   500 cycles (so the recalculation cycles are in the tail), 100 000 samples;
//! * jitter: the real loop (`control::run`, absolute deadlines, `clock_nanosleep`) at 1 kHz for
//!   10 s, |period − 1 ms| between consecutive cycle starts, and the overruns it counted;
//! * allocations: a counting global allocator around the whole 10 s loop (target: zero).
//!
//! Writes `target/bench/trajgen.json`: `{"compute_us": {"p50", "p99"}, "jitter_us": {"p50",
//! "p99", "max"}, "overruns", "cycles", "allocations"}`.
//!
//! With `--load`: a busy-loop thread on every core, and the loop's jitter measured twice in the
//! same run, first with SCHED_OTHER, then with SCHED_FIFO priority 80 (memory locked), written to
//! `target/bench/trajgen-rt.json`: `{"other": {"p99_us", "max_us"}, "fifo": {…}, "ratio_p99"}`.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use softjig_shared::config::MotionConfig;
use softjig_shared::time::monotonic_ns;
use softjig_shared::*;
use softjig_trajgen::control::{self, LoopConfig, LoopIo, Poll};
use softjig_trajgen::limits::{Limits, Workspace};
use softjig_trajgen::motion::Generator;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn targets() -> [MotionCommand; 2] {
    let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let a = Isometry3::from_parts(Vector3::new(0.35, -0.1, 0.25).into(), down);
    let b = Isometry3::from_parts(
        Vector3::new(0.55, 0.15, 0.1).into(),
        down * UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.3, 0.8)),
    );
    [a, b].map(|iso| MotionCommand {
        command_id: 0,
        kind: MotionKind::MoveTo,
        segment: Segment::Transfer,
        target: convert::isometry_to_pose(&iso, FrameId::World),
        gripper: GripperCommand::KEEP,
        velocity_scale: 1.0,
    })
}

fn generator(m: &MotionConfig) -> Generator {
    let start = convert::pose_to_isometry(&targets()[0].target);
    Generator::new(
        start,
        Limits::from_config(m),
        Workspace::from_config(m),
        1e-3,
    )
    .expect("generator")
}

struct BenchIo {
    cycle: u64,
    targets: [MotionCommand; 2],
}

impl LoopIo for BenchIo {
    fn poll(&mut self, g: &mut Generator, _now: u64) -> Poll {
        if self.cycle.is_multiple_of(500) {
            let mut cmd = self.targets[(self.cycle / 500 % 2) as usize];
            cmd.command_id = self.cycle;
            let _ = g.command(&cmd);
        }
        self.cycle += 1;
        Poll::Continue
    }
    fn publish_setpoint(&mut self, s: &RobotSetpoint) {
        std::hint::black_box(s);
    }
    fn publish_status(&mut self, s: &MotionStatus) {
        std::hint::black_box(s);
    }
}

/// Runs the real loop for `seconds`; returns the sorted |period − 1 ms| in µs, the report and
/// the heap allocations made while the loop ran.
fn measure_jitter(m: &MotionConfig, seconds: u64) -> (Vec<f64>, softjig_shared::LoopCount, u64) {
    let mut g = generator(m);
    let mut io = BenchIo {
        cycle: 0,
        targets: targets(),
    };
    let cycles = seconds * 1000;
    let cfg = LoopConfig {
        max_cycles: cycles,
        ..LoopConfig::from_rates(1000.0, 50.0)
    };
    let mut woke = Vec::with_capacity(cycles as usize);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let report = control::run(&mut g, &mut io, &cfg, |t| woke.push(t.woke_ns));
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    let mut jitter: Vec<f64> = woke
        .windows(2)
        .map(|w| ((w[1] - w[0]) as f64 - 1e6).abs() / 1e3)
        .collect();
    jitter.sort_by(f64::total_cmp);
    (jitter, report, allocations)
}

/// `--load`: SCHED_OTHER against SCHED_FIFO, under a busy loop on every core.
fn realtime_under_load(seconds: u64, json_path: Option<String>) {
    use softjig_shared::config::{RealtimeConfig, SchedPolicy};
    use std::sync::atomic::AtomicBool;
    let m = MotionConfig::default();
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let load: Vec<_> = (0..cores)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let (other, other_report, _) = measure_jitter(&m, seconds);
    let fifo_cfg = RealtimeConfig {
        policy: SchedPolicy::Fifo,
        priority: 80,
        cpus: Vec::new(),
        lock_memory: true,
        fallback: false,
        keep_awake: false,
    };
    let applied = softjig_shared::realtime::apply_to_current_thread(&fifo_cfg);
    let fifo = applied.as_ref().ok().map(|_| {
        let (j, r, _) = measure_jitter(&m, seconds);
        (j, r)
    });
    stop.store(true, Ordering::Relaxed);
    for t in load {
        let _ = t.join();
    }
    let row = |name: &str, j: &[f64], r: &softjig_shared::LoopCount| {
        println!(
            "{name:<12} {:>10.2} {:>10.2} {:>10.2} {:>9}",
            percentile(j, 0.5),
            percentile(j, 0.99),
            j.last().copied().unwrap_or(0.0),
            r.overruns
        );
    };
    println!("1 kHz loop |period - 1 ms|, µs, {seconds} s each, busy loop on all {cores} cores");
    println!(
        "{:<12} {:>10} {:>10} {:>10} {:>9}",
        "policy", "p50", "p99", "max", "overruns"
    );
    row("SCHED_OTHER", &other, &other_report);
    let Some((fifo, fifo_report)) = fifo else {
        eprintln!(
            "error: {}",
            applied.err().map(|e| e.to_string()).unwrap_or_default()
        );
        std::process::exit(1);
    };
    row("SCHED_FIFO", &fifo, &fifo_report);
    let ratio = percentile(&other, 0.99) / percentile(&fifo, 0.99);
    println!("p99 SCHED_OTHER / SCHED_FIFO = {ratio:.1}x");
    if let Some(path) = json_path {
        let body = format!(
            "{{\"other\": {{\"p99_us\": {:.3}, \"max_us\": {:.3}}}, \"fifo\": {{\"p99_us\": {:.3}, \"max_us\": {:.3}}}, \"ratio_p99\": {ratio:.3}}}\n",
            percentile(&other, 0.99),
            other.last().copied().unwrap_or(0.0),
            percentile(&fifo, 0.99),
            fifo.last().copied().unwrap_or(0.0),
        );
        std::fs::write(&path, body).expect("write json");
        println!("wrote {path}");
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json_path = softjig_shared::bench::json_path();
    let seconds: u64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    if args.iter().any(|a| a == "--load") {
        realtime_under_load(seconds, json_path);
        return;
    }
    let m = MotionConfig::default();

    // Compute time per online update.
    let mut g = generator(&m);
    let cmds = targets();
    let n = 100_000;
    let mut compute = Vec::with_capacity(n);
    for i in 0..n {
        if i.is_multiple_of(500) {
            let _ = g.command(&cmds[i / 500 % 2]);
        }
        let t0 = monotonic_ns();
        std::hint::black_box(g.step(t0));
        compute.push((monotonic_ns() - t0) as f64 / 1e3);
    }
    compute.sort_by(f64::total_cmp);

    // The real loop at 1 kHz, with the allocations it makes.
    let (jitter, report, allocations) = measure_jitter(&m, seconds);

    let (c50, c99) = (percentile(&compute, 0.5), percentile(&compute, 0.99));
    let (j50, j99, jmax) = (
        percentile(&jitter, 0.5),
        percentile(&jitter, 0.99),
        *jitter.last().unwrap_or(&0.0),
    );
    println!("trajgen control loop (6 DoF, re-target every 500 cycles)");
    println!("{:<34} {:>10} {:>10} {:>10}", "", "p50", "p99", "max");
    println!(
        "{:<34} {:>10.2} {:>10.2} {:>10.2}",
        format!("compute per update, µs ({n})"),
        c50,
        c99,
        compute.last().copied().unwrap_or(0.0)
    );
    println!(
        "{:<34} {:>10.2} {:>10.2} {:>10.2}",
        format!("|period - 1 ms|, µs ({seconds} s)"),
        j50,
        j99,
        jmax
    );
    println!(
        "overruns: {} of {} cycles; heap allocations during the loop: {allocations}",
        report.overruns, report.cycles
    );
    if let Some(path) = json_path {
        let body = format!(
            "{{\"compute_us\": {{\"p50\": {c50:.3}, \"p99\": {c99:.3}}}, \"jitter_us\": {{\"p50\": {j50:.3}, \"p99\": {j99:.3}, \"max\": {jmax:.3}}}, \"overruns\": {}, \"cycles\": {}, \"allocations\": {allocations}}}\n",
            report.overruns, report.cycles
        );
        std::fs::write(&path, body).expect("write json");
        println!("wrote {path}");
    }
}
