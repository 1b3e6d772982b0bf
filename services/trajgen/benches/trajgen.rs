//! `cargo xtask bench trajgen`: the control loop's compute time and period jitter.
//!
//! * compute: one 6-DoF online update (`Generator::step`) per sample, with a re-target every
//!   500 cycles (so the recalculation cycles are in the tail), 100 000 samples;
//! * jitter: the real loop (`control::run`, absolute deadlines, `clock_nanosleep`) at 1 kHz for
//!   10 s, |period − 1 ms| between consecutive cycle starts, and the overruns it counted;
//! * allocations: a counting global allocator around the whole 10 s loop (target: zero).
//!
//! Writes `target/bench/trajgen.json`: `{"compute_us": {"p50", "p99"}, "jitter_us": {"p50",
//! "p99", "max"}, "overruns"}`.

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
        gripper: GripperCommand {
            action: GripperAction::Keep,
            width_m: 0.0,
        },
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

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json_path = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1).cloned());
    let seconds: u64 = args
        .iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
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

    // The real loop at 1 kHz.
    let mut g = generator(&m);
    let mut io = BenchIo {
        cycle: 0,
        targets: cmds,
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
            "{{\"compute_us\": {{\"p50\": {c50:.3}, \"p99\": {c99:.3}}}, \"jitter_us\": {{\"p50\": {j50:.3}, \"p99\": {j99:.3}, \"max\": {jmax:.3}}}, \"overruns\": {}}}\n",
            report.overruns
        );
        std::fs::write(&path, body).expect("write json");
        println!("wrote {path}");
    }
}
