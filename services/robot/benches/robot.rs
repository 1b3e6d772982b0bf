//! `cargo xtask bench robot`: the bridge's RTDE loop (the library's `rtde_loop`, as the process
//! runs it) against the twin's UR controller on loopback, in one process, for 10 s: trajgen's
//! stream is a 1 kHz publisher of setpoints on absolute deadlines, the controller steps every
//! 2 ms. Writes `target/bench/robot.json`: the turnaround (a data package received → the input
//! package written), the setpoint's age when written (its publish stamp → written: the
//! turnaround plus the wait for the next controller cycle) and the package period's error, in
//! µs (p50, p99, max).

use softjig_robot::bridge::Mailbox;
use softjig_robot::service::rtde_loop;
use softjig_robot::stats::{CycleStats, Histogram};
use softjig_shared::config::CellConfig;
use softjig_shared::ipc::{self, Pub};
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::RobotSetpoints;
use softjig_shared::{FrameId, GripperCommand, Pose, RobotSetpoint, ServiceId};
use softjig_simcell::robot::Robot;
use softjig_simcell::ur_controller::{Ports, UrController};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn sleep_until(deadline_ns: u64) {
    let now = monotonic_ns();
    if deadline_ns > now {
        std::thread::sleep(Duration::from_nanos(deadline_ns - now));
    }
}

fn row(name: &str, h: &Histogram) -> serde_json::Value {
    println!(
        "{name:<34} {:>8.0} {:>8.0} {:>8.0}",
        h.quantile_us(0.5),
        h.quantile_us(0.99),
        h.max_us()
    );
    serde_json::json!({"p50_us": h.quantile_us(0.5), "p99_us": h.quantile_us(0.99), "max_us": h.max_us(), "count": h.count()})
}

fn main() {
    // What an earlier run cut short (a Ctrl-C, a kill) left behind.
    ipc::sweep_dead_benchmarks();
    let json = softjig_shared::bench::json_path();
    let seconds = 10.0;
    let any = "127.0.0.1:0".parse().expect("addr");
    let mut cell = CellConfig::default();
    let controller = UrController::start(
        &cell,
        Ports {
            rtde: any,
            script: any,
            dashboard: any,
            gripper: any,
        },
    )
    .expect("the twin's controller");
    let ports = controller.ports();
    cell.robot.rtde_port = ports.rtde.port();
    cell.robot.script_port = ports.script.port();
    cell.robot.gripper_port = ports.gripper.port();
    cell.robot.dashboard_port = ports.dashboard.port();
    let robot = Robot::with_stamp(&cell.robot, &cell.stamp);
    let twin = Arc::new(Mutex::new((controller, robot)));
    let stop = Arc::new(AtomicBool::new(false));
    let stepper = {
        let (twin, stop) = (twin.clone(), stop.clone());
        std::thread::spawn(move || {
            let period = 2_000_000;
            let (mut next, mut last) = (monotonic_ns(), monotonic_ns());
            while !stop.load(Ordering::Relaxed) {
                next += period;
                sleep_until(next);
                let now = monotonic_ns();
                let mut t = twin.lock().unwrap_or_else(|e| e.into_inner());
                let (c, r) = &mut *t;
                c.cycle(r, (now - last) as f64 * 1e-9);
                last = now;
            }
        })
    };
    let instance = ipc::pid_instance(ipc::BENCH, "robot");
    let publisher = {
        let (instance, stop) = (instance.clone(), stop.clone());
        let home = cell.robot.home_position_mm.map(|v| v * 1e-3);
        std::thread::spawn(move || {
            let node = ipc::node(&instance, ServiceId::Trajgen, false).expect("node");
            let setpoints = Pub::<RobotSetpoints>::open(&node).expect("setpoints");
            let q = nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
            let t0 = monotonic_ns();
            let mut seq = 0u64;
            while !stop.load(Ordering::Relaxed) {
                seq += 1;
                sleep_until(t0 + seq * 1_000_000);
                let t = seq as f64 * 1e-3;
                let _ = setpoints.send(RobotSetpoint {
                    seq,
                    stamp_ns: monotonic_ns(),
                    tcp: Pose {
                        frame: FrameId::World,
                        position_m: [home[0] + 0.02 * (t * 2.0).sin(), home[1], home[2]],
                        orientation_wxyz: [q.w, q.i, q.j, q.k],
                    },
                    velocity: [0.0; 6],
                    acceleration: [0.0; 6],
                    gripper: GripperCommand::KEEP,
                });
            }
        })
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let bridge = {
        let (instance, cell, stop) = (instance.clone(), cell.clone(), stop.clone());
        std::thread::spawn(move || {
            let (commands, fingers) = (Mailbox::default(), Mailbox::default());
            let mut stats = CycleStats::default();
            let r = rtde_loop(
                &instance,
                &cell,
                &stop,
                (&commands, &fingers),
                &ready_tx,
                &mut stats,
            );
            (r, stats)
        })
    };
    let ready = ready_rx
        .recv_timeout(Duration::from_secs(20))
        .expect("the bridge became ready");
    ready.expect("the control program servos");
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs_f64(seconds) {
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.store(true, Ordering::Relaxed);
    let (result, stats) = bridge.join().expect("bridge thread");
    result.expect("the bridge ran to the end");
    let _ = publisher.join();
    let _ = stepper.join();
    let _ = ipc::remove_instance(&instance);
    println!("{:<34} {:>8} {:>8} {:>8}", "µs", "p50", "p99", "max");
    let doc = serde_json::json!({
        "seconds": seconds,
        "rtde_hz": cell.robot.rtde_frequency_hz,
        "turnaround": row("turnaround (package in → out)", &stats.turnaround),
        "setpoint_age": row("setpoint age when written", &stats.setpoint_age),
        "period_error": row("package period error", &stats.period_error),
    });
    if let Some(path) = json {
        std::fs::write(
            &path,
            serde_json::to_string_pretty(&doc).expect("json") + "\n",
        )
        .expect("write");
        println!("wrote {path}");
    }
}
