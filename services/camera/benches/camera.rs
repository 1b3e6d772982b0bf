//! `cargo xtask bench camera`: what it costs to publish a full 848x480 cloud once its points
//! exist, for both producers, side by side in one run: the twin (its exposure drawn into the
//! loaned sample) and the bridge (a played-back frame deprojected into the loaned sample,
//! through librealsense's C API from the PyPI wheel in target/venv). Each frame is produced
//! twice, alternately: into a plain buffer (the points alone), and through `publish_with` (the
//! producer's real path). What publishing adds beyond writing the points is timed inside the
//! same call: the whole call less the span from the first point to the last (loan, header,
//! send, notify). Writes `target/bench/camera.json` with `--json FILE`.

use softjig_camera::cloud::Rays;
use softjig_camera::rs2::{self, Api};
use softjig_camera::service::publish_frame;
use softjig_camera::source::{Next, Origin, Source};
use softjig_shared::config::CellConfig;
use softjig_shared::ipc::{self, CloudPub, Sub};
use softjig_shared::msg::{CloudHeader, CloudPoint, FrameId, ServiceId};
use softjig_shared::topics::Clouds;
use softjig_simcell::camera::{Camera, DepthImage};
use std::time::Instant;

/// Percentiles of durations, µs.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Stats {
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn stats(mut us: Vec<f64>) -> Stats {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
    Stats {
        p50_us: at(0.5),
        p99_us: at(0.99),
        max_us: *us.last().unwrap_or(&0.0),
    }
}

#[derive(Debug, serde::Serialize)]
struct Producer {
    /// The points alone, into a buffer.
    write: Stats,
    /// The producer's path: loan, the points into it, send.
    publish: Stats,
    /// The publish call less its points: loan, header, send, notify.
    overhead: Stats,
}

/// Wraps a producer's per-point function to note when the first point and the last were
/// written, so the call's time beyond them can be told.
struct Span {
    n: usize,
    first: Option<Instant>,
    last: Option<Instant>,
}

impl Span {
    fn new(n: usize) -> Self {
        Self {
            n,
            first: None,
            last: None,
        }
    }

    fn wrap<'a>(
        &'a mut self,
        mut f: impl FnMut(usize) -> CloudPoint + 'a,
    ) -> impl FnMut(usize) -> CloudPoint + 'a {
        move |i| {
            if i == 0 {
                self.first = Some(Instant::now());
            }
            let p = f(i);
            if i + 1 == self.n {
                self.last = Some(Instant::now());
            }
            p
        }
    }

    fn points_us(&self) -> f64 {
        match (self.first, self.last) {
            (Some(a), Some(b)) => (b - a).as_secs_f64() * 1e6,
            _ => 0.0,
        }
    }
}

/// `write(i)` the frame's points alone, `publish(i, span)` the producer's path with its points
/// through `span`: per frame, the write's time, the publish's, and the publish's beyond its
/// points.
fn measure(
    frames: usize,
    n: usize,
    mut write: impl FnMut(usize),
    mut publish: impl FnMut(usize, &mut Span),
) -> Producer {
    let (mut w, mut p, mut o) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..frames {
        let t = Instant::now();
        write(i);
        w.push(t.elapsed().as_secs_f64() * 1e6);
        let mut span = Span::new(n);
        let t = Instant::now();
        publish(i, &mut span);
        let total = t.elapsed().as_secs_f64() * 1e6;
        p.push(total);
        o.push(total - span.points_us());
    }
    Producer {
        write: stats(w),
        publish: stats(p),
        overhead: stats(o),
    }
}

fn main() {
    let json = softjig_shared::bench::json_path();
    let root = xtask::paths::workspace_root();
    let cell = CellConfig::load(&root.join("config/cell.toml")).expect("cell.toml");
    // What an earlier run cut short (a Ctrl-C, a kill) left behind.
    ipc::sweep_dead_benchmarks();
    let instance = ipc::pid_instance(ipc::BENCH, "cam");
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let clouds = CloudPub::open_clouds(&node).expect("publisher");
    // A reader that takes every cloud at once, so samples cycle as in the cell.
    let reader = Sub::<Clouds>::open(&node).expect("subscriber");
    let drain = || while let Ok(Some(_)) = reader.take_cloud() {};

    // The twin: a stamped, jammed jig, still (its depth image kept), fresh noise each frame.
    let cam = Camera::new(&cell);
    let mut jig = softjig_simcell::jig::JigModel::new(&cell);
    let apex = [0.0, 0.0, jig.jig.dome_top - 0.02];
    jig.press_and_jam(apex);
    let mut image = DepthImage::default();
    cam.update(&mut image, &jig, None);
    let n = cam.width * cam.height;
    let mut rng = softjig_shared::rng::Rng::new(1);
    let mut buffer: Vec<CloudPoint> = Vec::with_capacity(n);
    let frames = 300;
    let twin = {
        let rng = std::cell::RefCell::new(&mut rng);
        let buffer = std::cell::RefCell::new(&mut buffer);
        measure(
            frames,
            n,
            |_| {
                let mut rng = rng.borrow_mut();
                let mut e = cam.exposure(&mut rng);
                let mut b = buffer.borrow_mut();
                b.clear();
                b.extend((0..n).map(|k| e.point(&image, k)));
            },
            |i, span| {
                let mut rng = rng.borrow_mut();
                let mut e = cam.exposure(&mut rng);
                clouds
                    .publish_with(n, span.wrap(|k| e.point(&image, k)), || CloudHeader {
                        seq: i as u64,
                        frame: FrameId::Camera,
                        ..CloudHeader::default()
                    })
                    .expect("publish");
                drain();
            },
        )
    };

    // The bridge: the twin's depth frames recorded through librealsense's software device and
    // played back as fast as they are taken.
    let dir = xtask::paths::target_dir().join("bench/camera-recording");
    std::fs::create_dir_all(&dir).expect("bench dir");
    let units = 1e-4;
    let recorded = 30;
    let depth: Vec<Vec<u16>> = (0..recorded)
        .map(|s| {
            let mut rng = softjig_shared::rng::Rng::new(100 + s);
            let mut e = cam.exposure(&mut rng);
            (0..n).map(|k| e.z16(&image, k, units)).collect()
        })
        .collect();
    let k = xtask::realsense::Intrinsics::from(cell.camera.intrinsics());
    let file = xtask::realsense::record(
        &dir,
        "twin.db3",
        k,
        units,
        xtask::realsense::Stream::Depth,
        &depth,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let wheel = xtask::realsense::wheel().unwrap_or_else(|e| panic!("{e}"));
    let api = Api::load(
        &wheel.library.display().to_string(),
        &wheel
            .preload
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>(),
    )
    .expect("librealsense");
    let version = api.version().expect("version");
    let range = (
        (cell.camera.min_depth_mm * 1e-3) as f32,
        (cell.camera.max_depth_mm * 1e-3) as f32,
    );
    let pose = softjig_shared::convert::isometry_to_pose(&cell.camera_frame(), FrameId::World);
    let mut rays = Rays::default();
    let (mut w, mut p, mut o) = (Vec::new(), Vec::new(), Vec::new());
    // Several passes over the recording, for enough frames.
    for _ in 0..10 {
        let mut src = Source::open(
            &api,
            &cell.camera,
            Origin::File {
                path: file.clone(),
                real_time: false,
            },
        )
        .expect("open the recording");
        loop {
            match src.next(2000).expect("frame") {
                Next::Frame => {}
                Next::Timeout => continue,
                Next::Ended => break,
            }
            let view = src.view().expect("frame").expect("view");
            if !rays.matches(&view.intrinsics) {
                let k = view.intrinsics;
                rays = Rays::new(k, |u, v| rs2::deproject_ray(&api, &k, u, v));
            }
            let t = Instant::now();
            buffer.clear();
            buffer.extend((0..rays.len()).map(rays.points(&view, range)));
            w.push(t.elapsed().as_secs_f64() * 1e6);
            // The bridge's own call (`service::publish_frame`), and its points timed apart.
            let t = Instant::now();
            publish_frame(&clouds, &rays, &view, range, (0, 0), pose).expect("publish");
            p.push(t.elapsed().as_secs_f64() * 1e6);
            let mut span = Span::new(rays.len());
            let t = Instant::now();
            clouds
                .publish_with(rays.len(), span.wrap(rays.points(&view, range)), || {
                    CloudHeader {
                        camera_pose: pose,
                        intrinsics: rays.header_intrinsics(),
                        ..CloudHeader::default()
                    }
                })
                .expect("publish");
            let total = t.elapsed().as_secs_f64() * 1e6;
            o.push(total - span.points_us());
            drain();
        }
    }
    let played = w.len();
    let bridge = Producer {
        write: stats(w),
        publish: stats(p),
        overhead: stats(o),
    };
    drop((reader, clouds, node));
    ipc::remove_instance(&instance).expect("cleanup");
    let _ = std::fs::remove_dir_all(&dir);

    println!(
        "camera: one full {}x{} cloud, µs (p50 / p99 / max)",
        cam.width, cam.height
    );
    println!(
        "{:<44} {:>26} {:>26} {:>26}",
        "producer",
        "points into a buffer",
        "publish_with (loan, points, send)",
        "publish beyond its points"
    );
    let row = |name: &str, p: &Producer| {
        let f = |s: &Stats| format!("{:.0} / {:.0} / {:.0}", s.p50_us, s.p99_us, s.max_us);
        println!(
            "{name:<44} {:>26} {:>26} {:>26}",
            f(&p.write),
            f(&p.publish),
            f(&p.overhead)
        );
    };
    row(
        &format!("twin: exposure of a still scene ({frames})"),
        &twin,
    );
    row(
        &format!(
            "bridge: playback, librealsense {} ({played})",
            rs2::version_text(version)
        ),
        &bridge,
    );
    if let Some(path) = json {
        let doc = serde_json::json!({
            "points": n,
            "twin": twin,
            "bridge": bridge,
            "bridge_frames": played,
            "librealsense": rs2::version_text(version),
        });
        std::fs::write(&path, serde_json::to_string_pretty(&doc).expect("json")).expect("write");
        println!("wrote {path}");
    }
}
