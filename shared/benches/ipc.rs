//! `cargo xtask bench ipc`: one-way latency between two processes, iceoryx2 against a Unix
//! domain socket with serialisation and copy (the baseline people would write otherwise).
//!
//! Cases: (a) a pose (a `RobotSetpoint`) at 1 kHz, (b) full 848x480 point clouds (4.9 MB) at
//! 30 Hz. The sender stamps `CLOCK_MONOTONIC` into the message right after the data is produced
//! and just before it is handed to the transport; the receiver stamps when the data is usable
//! (for the socket: read and deserialised; for iceoryx2: the sample received, in place). Both
//! receivers busy-poll, as iceoryx2's own benchmark does, so the figures are transport latency
//! and not scheduler wake-up; a third row measures iceoryx2 with the receiver asleep in a
//! `WaitSet`, the way the services actually wait.
//!
//! Runs as the parent (sender) and re-executes itself as the receiver.

use softjig_shared::ipc::{self, Pub, Sub};
use softjig_shared::time::{monotonic_ns, sleep_until_ns};
use softjig_shared::topics::{Clouds, RobotSetpoints};
use softjig_shared::*;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::net::UnixStream;
use std::process::{Command, Stdio};

const WARMUP: usize = 20;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Case {
    Pose,
    Cloud,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Transport {
    Iceoryx2,
    Iceoryx2WaitSet,
    Socket,
}

impl Case {
    fn period_ns(self) -> u64 {
        match self {
            Case::Pose => 1_000_000,
            Case::Cloud => 33_333_333,
        }
    }
}

fn arg(args: &[String], key: &str) -> Option<String> {
    args.iter()
        .position(|a| a == key)
        .and_then(|i| args.get(i + 1).cloned())
}

fn parse_case(s: &str) -> Case {
    if s == "cloud" {
        Case::Cloud
    } else {
        Case::Pose
    }
}

fn parse_transport(s: &str) -> Transport {
    match s {
        "socket" => Transport::Socket,
        "waitset" => Transport::Iceoryx2WaitSet,
        _ => Transport::Iceoryx2,
    }
}

fn setpoint(seq: u64) -> RobotSetpoint {
    RobotSetpoint {
        seq,
        stamp_ns: 0,
        tcp: Pose {
            frame: FrameId::World,
            position_m: [0.45, 0.01 * seq as f64, 0.2],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        },
        velocity: [0.0; 6],
        acceleration: [0.0; 6],
        gripper: GripperCommand::KEEP,
    }
}

fn point(i: usize, seq: u64) -> CloudPoint {
    let u = (i % DEPTH_WIDTH as usize) as f32;
    let v = (i / DEPTH_WIDTH as usize) as f32;
    CloudPoint {
        xyz_m: [u * 1e-3, v * 1e-3, 0.5 + (seq % 7) as f32 * 1e-3],
    }
}

// ---- socket (de)serialisation: little-endian, length-prefixed -------------------------------

fn serialise_setpoint(s: &RobotSetpoint, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&s.seq.to_le_bytes());
    out.extend_from_slice(&s.stamp_ns.to_le_bytes());
    for v in s.tcp.position_m.iter().chain(&s.tcp.orientation_wxyz) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in s.velocity.iter().chain(&s.acceleration) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&s.gripper.width_m.to_le_bytes());
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(b, at))
}

fn deserialise_setpoint(b: &[u8]) -> RobotSetpoint {
    let mut s = setpoint(0);
    s.seq = u64_at(b, 0);
    s.stamp_ns = u64_at(b, 8);
    for i in 0..3 {
        s.tcp.position_m[i] = f64_at(b, 16 + 8 * i);
    }
    for i in 0..4 {
        s.tcp.orientation_wxyz[i] = f64_at(b, 40 + 8 * i);
    }
    for i in 0..6 {
        s.velocity[i] = f64_at(b, 72 + 8 * i);
        s.acceleration[i] = f64_at(b, 120 + 8 * i);
    }
    s.gripper.width_m = f64_at(b, 168);
    s
}

fn serialise_cloud(seq: u64, stamp_ns: u64, points: &[CloudPoint], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&seq.to_le_bytes());
    out.extend_from_slice(&stamp_ns.to_le_bytes());
    for p in points {
        for c in p.xyz_m {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
}

fn deserialise_cloud(b: &[u8], points: &mut Vec<CloudPoint>) -> (u64, u64) {
    points.clear();
    for chunk in b[16..].chunks_exact(12) {
        let f = |k: usize| f32::from_le_bytes([chunk[k], chunk[k + 1], chunk[k + 2], chunk[k + 3]]);
        points.push(CloudPoint {
            xyz_m: [f(0), f(4), f(8)],
        });
    }
    (u64_at(b, 0), u64_at(b, 8))
}

fn write_frame(stream: &mut UnixStream, bytes: &[u8]) {
    stream
        .write_all(&(bytes.len() as u64).to_le_bytes())
        .expect("socket write");
    stream.write_all(bytes).expect("socket write");
}

/// Non-blocking exact read: spins on EAGAIN (busy-poll, like the iceoryx2 receiver).
fn spin_read_exact(stream: &mut UnixStream, buf: &mut [u8]) -> bool {
    let mut got = 0;
    let start = monotonic_ns();
    while got < buf.len() {
        match stream.read(&mut buf[got..]) {
            Ok(0) => return false,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if got == 0 && monotonic_ns() - start > 10_000_000_000 {
                    return false;
                }
                std::hint::spin_loop();
            }
            Err(_) => return false,
        }
    }
    true
}

// ---- receiver (child process) ---------------------------------------------------------------

fn receive(args: &[String]) {
    let case = parse_case(&arg(args, "--case").unwrap_or_default());
    let transport = parse_transport(&arg(args, "--transport").unwrap_or_default());
    let total: u64 = arg(args, "--total")
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let mut latencies: Vec<u64> = Vec::with_capacity(total as usize);
    let mut stdout = std::io::stdout();
    let idle_limit_ns = 10 * case.period_ns() + 5_000_000_000;

    match transport {
        Transport::Socket => {
            let fd: i32 = arg(args, "--fd")
                .and_then(|v| v.parse().ok())
                .expect("--fd");
            // SAFETY: the parent passed this end of a socketpair to us, open and not CLOEXEC.
            let mut stream = unsafe { UnixStream::from_raw_fd(fd) };
            stream.set_nonblocking(true).expect("nonblocking");
            let mut buf = vec![0u8; 16 + MAX_CLOUD_POINTS * 12];
            let mut points = Vec::with_capacity(MAX_CLOUD_POINTS);
            writeln!(stdout, "ready").expect("stdout");
            stdout.flush().expect("stdout");
            loop {
                let mut len = [0u8; 8];
                if !spin_read_exact(&mut stream, &mut len) {
                    break;
                }
                let len = u64::from_le_bytes(len) as usize;
                if !spin_read_exact(&mut stream, &mut buf[..len]) {
                    break;
                }
                let (seq, stamp) = match case {
                    Case::Pose => {
                        let s = deserialise_setpoint(&buf[..len]);
                        (s.seq, s.stamp_ns)
                    }
                    Case::Cloud => deserialise_cloud(&buf[..len], &mut points),
                };
                let now = monotonic_ns();
                if seq >= WARMUP as u64 {
                    latencies.push(now - stamp);
                }
                if seq + 1 >= total {
                    break;
                }
            }
        }
        Transport::Iceoryx2 | Transport::Iceoryx2WaitSet => {
            let instance = arg(args, "--instance").expect("--instance");
            let node = ipc::node(&instance, ServiceId::Grader, false).expect("node");
            let wait = transport == Transport::Iceoryx2WaitSet;
            let waitset = iceoryx2::prelude::WaitSetBuilder::new()
                .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
                .create::<ipc::Ipc>()
                .expect("waitset");
            let mut ready = || {
                writeln!(stdout, "ready").expect("stdout");
                stdout.flush().expect("stdout");
            };
            // `take` yields (seq, stamp) of the next sample; the loop records latencies until
            // the last sequence number or an idle timeout.
            let mut receive_loop = |take: &mut dyn FnMut() -> Option<(u64, u64)>,
                                    clear: &dyn Fn()| {
                let mut last = monotonic_ns();
                loop {
                    if wait {
                        waitset
                            .wait_and_process_once_with_timeout(
                                |_| iceoryx2::prelude::CallbackProgression::Continue,
                                std::time::Duration::from_secs(5),
                            )
                            .expect("wait");
                    }
                    let mut got = false;
                    while let Some((seq, stamp)) = take() {
                        let now = monotonic_ns();
                        got = true;
                        last = now;
                        if seq >= WARMUP as u64 {
                            latencies.push(now - stamp);
                        }
                        if seq + 1 >= total {
                            return;
                        }
                    }
                    // Only after a sample: a syscall per spin would be measured as latency.
                    if got || wait {
                        clear();
                    }
                    if monotonic_ns() - last > idle_limit_ns {
                        return;
                    }
                }
            };
            match case {
                Case::Pose => {
                    let sub = Sub::<RobotSetpoints>::open(&node).expect("subscriber");
                    let _guard = waitset.attach_notification(sub.listener()).expect("attach");
                    ready();
                    receive_loop(
                        &mut || sub.take().expect("receive").map(|s| (s.seq, s.stamp_ns)),
                        &|| sub.clear_events(),
                    );
                }
                Case::Cloud => {
                    let sub = Sub::<Clouds>::open(&node).expect("subscriber");
                    let _guard = waitset.attach_notification(sub.listener()).expect("attach");
                    ready();
                    receive_loop(
                        &mut || {
                            sub.take_cloud().expect("receive").map(|sample| {
                                assert_eq!(sample.payload().len(), MAX_CLOUD_POINTS);
                                let h = sample.user_header();
                                (h.seq, h.stamp_ns)
                            })
                        },
                        &|| sub.clear_events(),
                    );
                }
            }
        }
    }
    let line: Vec<String> = latencies.iter().map(|l| l.to_string()).collect();
    writeln!(stdout, "{}", line.join(" ")).expect("stdout");
}

// ---- sender (parent process) ----------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
struct Stats {
    n: usize,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn stats(mut ns: Vec<u64>) -> Stats {
    assert!(!ns.is_empty(), "the receiver recorded no sample");
    ns.sort_unstable();
    let at =
        |q: f64| ns[((ns.len() as f64 * q).ceil() as usize).clamp(1, ns.len()) - 1] as f64 / 1e3;
    Stats {
        n: ns.len(),
        p50_us: at(0.50),
        p99_us: at(0.99),
        max_us: *ns.last().unwrap_or(&0) as f64 / 1e3,
    }
}

fn run_case(case: Case, transport: Transport, samples: usize) -> Stats {
    let total = (samples + WARMUP) as u64;
    let exe = std::env::current_exe().expect("current_exe");
    let instance = ipc::pid_instance(ipc::BENCH, "ipc");
    let mut cmd = Command::new(exe);
    cmd.args(["--role", "receiver", "--total", &total.to_string()])
        .args(["--case", if case == Case::Cloud { "cloud" } else { "pose" }])
        .args([
            "--transport",
            match transport {
                Transport::Socket => "socket",
                Transport::Iceoryx2 => "iceoryx2",
                Transport::Iceoryx2WaitSet => "waitset",
            },
        ])
        .args(["--instance", &instance])
        .stdout(Stdio::piped());

    let (mut parent_end, child_end) = if transport == Transport::Socket {
        let (a, b) = UnixStream::pair().expect("socketpair");
        // SAFETY: clearing FD_CLOEXEC on a descriptor we own, so the child inherits it.
        unsafe { libc::fcntl(b.as_raw_fd(), libc::F_SETFD, 0) };
        cmd.args(["--fd", &b.as_raw_fd().to_string()]);
        (Some(a), Some(b))
    } else {
        (None, None)
    };

    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let pose_pub = (case == Case::Pose && transport != Transport::Socket)
        .then(|| Pub::<RobotSetpoints>::open(&node).expect("publisher"));
    let cloud_pub = (case == Case::Cloud && transport != Transport::Socket)
        .then(|| Pub::open_clouds(&node).expect("publisher"));

    let mut child = cmd.spawn().expect("spawn receiver");
    drop(child_end);
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut line = String::new();
    out.read_line(&mut line).expect("ready line");
    assert_eq!(line.trim(), "ready", "receiver did not start");

    let mut bytes = Vec::with_capacity(16 + MAX_CLOUD_POINTS * 12);
    let mut points: Vec<CloudPoint> = vec![CloudPoint::default(); MAX_CLOUD_POINTS];
    let start = monotonic_ns() + 20_000_000;
    for seq in 0..total {
        // Sleep to just before the deadline, then spin: the sender's core and caches are warm
        // when it stamps, as in iceoryx2's own benchmark, for both transports alike.
        let deadline = start + seq * case.period_ns();
        sleep_until_ns(deadline.saturating_sub(200_000));
        while monotonic_ns() < deadline {
            std::hint::spin_loop();
        }
        match (case, transport) {
            (Case::Pose, Transport::Socket) => {
                let mut s = setpoint(seq);
                s.stamp_ns = monotonic_ns();
                serialise_setpoint(&s, &mut bytes);
                write_frame(parent_end.as_mut().expect("socket"), &bytes);
            }
            (Case::Pose, _) => {
                let mut s = setpoint(seq);
                s.stamp_ns = monotonic_ns();
                pose_pub.as_ref().expect("publisher").send(s).expect("send");
            }
            (Case::Cloud, Transport::Socket) => {
                for (i, p) in points.iter_mut().enumerate() {
                    *p = point(i, seq);
                }
                let stamp = monotonic_ns();
                serialise_cloud(seq, stamp, &points, &mut bytes);
                write_frame(parent_end.as_mut().expect("socket"), &bytes);
            }
            (Case::Cloud, _) => {
                cloud_pub
                    .as_ref()
                    .expect("publisher")
                    .publish_with(
                        MAX_CLOUD_POINTS,
                        |i| point(i, seq),
                        || CloudHeader {
                            seq,
                            stamp_ns: monotonic_ns(),
                            ..CloudHeader::default()
                        },
                    )
                    .expect("send");
            }
        }
    }
    line.clear();
    out.read_to_string(&mut line).expect("latencies");
    let status = child.wait().expect("receiver");
    assert!(status.success(), "receiver failed: {status}");
    drop((pose_pub, cloud_pub, node, parent_end));
    ipc::remove_instance(&instance).expect("cleanup");
    let ns: Vec<u64> = line
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    stats(ns)
}

fn json(s: &Stats) -> String {
    format!(
        "{{\"p50_us\": {:.3}, \"p99_us\": {:.3}, \"max_us\": {:.3}}}",
        s.p50_us, s.p99_us, s.max_us
    )
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if arg(&args, "--role").as_deref() == Some("receiver") {
        receive(&args);
        return;
    }
    // What an earlier run cut short (a Ctrl-C, a kill) left behind.
    ipc::sweep_dead_benchmarks();
    let samples: usize = arg(&args, "--samples")
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    let json_path = arg(&args, "--json");

    let mut rows = Vec::new();
    for case in [Case::Pose, Case::Cloud] {
        for transport in [
            Transport::Iceoryx2,
            Transport::Socket,
            Transport::Iceoryx2WaitSet,
        ] {
            eprintln!("measuring {case:?} over {transport:?} ({samples} samples)...");
            rows.push((case, transport, run_case(case, transport, samples)));
        }
    }
    let get = |c: Case, t: Transport| {
        rows.iter()
            .find(|(rc, rt, _)| *rc == c && *rt == t)
            .map(|r| r.2)
            .expect("row")
    };
    println!("\none-way latency, µs ({samples} samples each, same run)");
    println!(
        "{:<6} {:<26} {:>6} {:>10} {:>10} {:>10}",
        "case", "transport", "n", "p50", "p99", "max"
    );
    for (case, transport, s) in &rows {
        let name = match transport {
            Transport::Iceoryx2 => "iceoryx2 (busy-poll)",
            Transport::Socket => "unix socket (busy-poll)",
            Transport::Iceoryx2WaitSet => "iceoryx2 + WaitSet wake-up",
        };
        println!(
            "{:<6} {:<26} {:>6} {:>10.2} {:>10.2} {:>10.2}",
            format!("{case:?}").to_lowercase(),
            name,
            s.n,
            s.p50_us,
            s.p99_us,
            s.max_us
        );
    }
    for case in [Case::Pose, Case::Cloud] {
        let (i, s) = (get(case, Transport::Iceoryx2), get(case, Transport::Socket));
        println!(
            "{:<6} socket p99 / iceoryx2 p99 = {:.1}x",
            format!("{case:?}").to_lowercase(),
            s.p99_us / i.p99_us
        );
    }
    if let Some(path) = json_path {
        let body = format!(
            "{{\"pose\": {{\"iceoryx2\": {}, \"socket\": {}}}, \"cloud\": {{\"iceoryx2\": {}, \"socket\": {}}}}}\n",
            json(&get(Case::Pose, Transport::Iceoryx2)),
            json(&get(Case::Pose, Transport::Socket)),
            json(&get(Case::Cloud, Transport::Iceoryx2)),
            json(&get(Case::Cloud, Transport::Socket)),
        );
        std::fs::write(&path, body).expect("write json");
        let wake = format!(
            "{{\"pose\": {}, \"cloud\": {}}}\n",
            json(&get(Case::Pose, Transport::Iceoryx2WaitSet)),
            json(&get(Case::Cloud, Transport::Iceoryx2WaitSet)),
        );
        let wake_path = std::path::Path::new(&path).with_file_name("ipc-waitset.json");
        std::fs::write(&wake_path, wake).expect("write json");
        println!("wrote {path} and {}", wake_path.display());
    }
}
