//! `cargo xtask bench link`: one-way latency across the link on loopback, beside the same topic
//! within one host, in one run.
//!
//! Two `link` processes (release) join two iceoryx2 instances, "a" and "b", over zenoh on
//! loopback (plain tcp). This process publishes in "a" and receives in "b" (across the link)
//! and in "a" (within one host) at once, so both receivers see every sample: a pose (a
//! `RobotState`, 80 B) at 100 Hz and a cropped cloud (50 000 points, 800 kB) at 10 Hz, each
//! stamped with `CLOCK_MONOTONIC` just before its send and received by busy polling.

use softjig_shared::ServiceId;
use softjig_shared::convert;
use softjig_shared::ipc::{self, Pub, Sub};
use softjig_shared::msg::{CloudHeader, CloudPoint, FrameId, Holding, RobotState};
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{Clouds, RobotStates};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CLOUD_POINTS: usize = 50_000;

fn arg(args: &[String], key: &str) -> Option<String> {
    args.iter()
        .position(|a| a == key)
        .and_then(|i| args.get(i + 1).cloned())
}

/// A loopback port that was free a moment ago, outside the ephemeral range.
fn free_port() -> u16 {
    xtask::ports::free_loopback_port().expect("a free port")
}

/// The links' topology in `dir`: hosts "a" and "b", only their links, the two topics.
fn topology(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = format!(
        "name = \"bench-link\"\ninstance = \"benchlink\"\ncell_config = \"{}\"\nparts_dir = \"{}\"\n\
         [link]\ntopics = [\"softjig/robot/state\", \"softjig/camera/cloud\"]\n[link.endpoints]\n\
         a = \"tcp/127.0.0.1:{}\"\nb = \"tcp/127.0.0.1:{}\"\n\
         [[process]]\nname = \"link\"\nhost = \"a\"\n[[process]]\nname = \"link\"\nhost = \"b\"\n",
        root.join("config/cell.toml").display(),
        root.join("config/parts").display(),
        free_port(),
        free_port()
    );
    let path = dir.join("bench-link.toml");
    std::fs::write(&path, text).expect("write the topology");
    path
}

/// A `link` process of `host` in `instance`, stopped (SIGINT) and reaped on drop.
struct LinkProcess(Child);

impl LinkProcess {
    fn start(topology: &Path, host: &str, instance: &str) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_link"))
            .args(["--topology"])
            .arg(topology)
            .args(["--instance", instance, "--host", host])
            .env("SOFTJIG_LOG", "warn")
            .stdin(Stdio::null())
            .spawn()
            .expect("start a link");
        Self(child)
    }
}

impl Drop for LinkProcess {
    fn drop(&mut self) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
        let _ = self.0.wait();
    }
}

#[derive(Debug)]
struct Stats {
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    n: usize,
}

fn stats(mut ns: Vec<u64>) -> Stats {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3;
    Stats {
        p50_us: at(0.5),
        p99_us: at(0.99),
        max_us: at(1.0),
        n: ns.len(),
    }
}

fn json(s: &Stats) -> String {
    format!(
        "{{\"p50_us\": {:.1}, \"p99_us\": {:.1}, \"max_us\": {:.1}, \"samples\": {}}}",
        s.p50_us, s.p99_us, s.max_us, s.n
    )
}

/// Sends `samples` with `send(stamp)` every `period`, and takes what `local` and `remote`
/// receive (their stamps) until each has them all or 5 s pass after the last send; a sample
/// lost across the link counts, not hidden.
fn measure(
    samples: usize,
    period: Duration,
    mut send: impl FnMut(u64),
    mut local: impl FnMut() -> Option<u64>,
    mut remote: impl FnMut() -> Option<u64>,
) -> (Vec<u64>, Vec<u64>) {
    let (mut here, mut there) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    let mut next = Instant::now();
    let mut sent = 0;
    let mut last = Instant::now();
    while here.len() < samples || there.len() < samples {
        if sent < samples && Instant::now() >= next {
            send(monotonic_ns());
            sent += 1;
            next += period;
            last = Instant::now();
        }
        while let Some(t) = local() {
            here.push(monotonic_ns() - t);
        }
        while let Some(t) = remote() {
            there.push(monotonic_ns() - t);
        }
        if sent == samples && last.elapsed() > Duration::from_secs(5) {
            break;
        }
    }
    (here, there)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let samples: usize = arg(&args, "--samples").map_or(1000, |s| s.parse().expect("--samples"));
    let out = arg(&args, "--json").map(PathBuf::from);
    let dir = std::env::temp_dir().join(format!("sj-bench-link-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let topology = topology(&dir);
    // What an earlier run cut short (a Ctrl-C, a kill) left behind.
    ipc::sweep_dead_benchmarks();
    let (ia, ib) = (
        ipc::pid_instance(ipc::BENCH, "la"),
        ipc::pid_instance(ipc::BENCH, "lb"),
    );
    let links = [
        LinkProcess::start(&topology, "a", &ia),
        LinkProcess::start(&topology, "b", &ib),
    ];
    let na = ipc::node(&ia, ServiceId::Inspector, false).expect("node a");
    let nb = ipc::node(&ib, ServiceId::Inspector, false).expect("node b");
    let pose_pub = Pub::<RobotStates>::open(&na).expect("pose publisher");
    let pose_here = Sub::<RobotStates>::open(&na).expect("pose subscriber a");
    let pose_there = Sub::<RobotStates>::open(&nb).expect("pose subscriber b");
    let cloud_pub = Pub::<Clouds>::open_clouds(&na).expect("cloud publisher");
    let cloud_here = Sub::<Clouds>::open(&na).expect("cloud subscriber a");
    let cloud_there = Sub::<Clouds>::open(&nb).expect("cloud subscriber b");
    let state = |stamp_ns| RobotState {
        stamp_ns,
        tcp: convert::isometry_to_pose(&nalgebra::Isometry3::identity(), FrameId::World),
        gripper_width_m: 0.08,
        holding: Holding::Nothing,
    };
    // Until a pose crosses, the links have not met.
    let started = Instant::now();
    loop {
        pose_pub.send(state(monotonic_ns())).expect("send");
        std::thread::sleep(Duration::from_millis(20));
        let crossed = pose_there.take().expect("take").is_some();
        while pose_here.take().expect("take").is_some() {}
        if crossed {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the links never met"
        );
    }
    std::thread::sleep(Duration::from_millis(200));
    while pose_there.take().expect("take").is_some() {}
    let stamp_of = |s: Option<RobotState>| s.map(|s| s.stamp_ns);
    let (pose_local, pose_link) = measure(
        samples,
        Duration::from_millis(10),
        |t| {
            pose_pub.send(state(t)).expect("send");
        },
        || stamp_of(pose_here.take().expect("take")),
        || stamp_of(pose_there.take().expect("take")),
    );
    let header = |stamp_ns| CloudHeader {
        stamp_ns,
        ..CloudHeader::default()
    };
    let point = CloudPoint {
        xyz_m: [0.1, 0.2, 0.5],
    };
    let clouds = (samples / 10).max(50);
    let (cloud_local, cloud_link) = measure(
        clouds,
        Duration::from_millis(100),
        |t| {
            cloud_pub
                .publish_with(CLOUD_POINTS, |_| point, || header(t))
                .expect("publish");
        },
        || {
            cloud_here
                .take_cloud()
                .expect("take")
                .map(|s| s.user_header().stamp_ns)
        },
        || {
            cloud_there
                .take_cloud()
                .expect("take")
                .map(|s| s.user_header().stamp_ns)
        },
    );
    drop((
        pose_pub,
        pose_here,
        pose_there,
        cloud_pub,
        cloud_here,
        cloud_there,
    ));
    drop((na, nb));
    drop(links);
    let _ = std::fs::remove_dir_all(&dir);
    for i in [&ia, &ib] {
        let _ = ipc::remove_instance(i);
    }
    let rows = [
        ("pose, within one host", stats(pose_local)),
        ("pose, across the link", stats(pose_link)),
        ("cloud 50k, within one host", stats(cloud_local)),
        ("cloud 50k, across the link", stats(cloud_link)),
    ];
    println!(
        "{:<28} {:>9} {:>9} {:>9} {:>8}",
        "one-way latency", "p50 µs", "p99 µs", "max µs", "samples"
    );
    for (name, s) in &rows {
        println!(
            "{name:<28} {:>9.1} {:>9.1} {:>9.1} {:>8}",
            s.p50_us, s.p99_us, s.max_us, s.n
        );
    }
    if let Some(out) = out {
        let text = format!(
            "{{\"pose\": {{\"local\": {}, \"link\": {}, \"sent\": {samples}}}, \"cloud\": {{\"local\": {}, \"link\": {}, \"sent\": {clouds}, \"points\": {CLOUD_POINTS}}}}}\n",
            json(&rows[0].1),
            json(&rows[1].1),
            json(&rows[2].1),
            json(&rows[3].1)
        );
        std::fs::write(&out, text).expect("write the JSON");
    }
}
