//! The process: a streaming thread (librealsense blocks while it waits for a frame) that
//! deprojects each depth frame into a loaned cloud sample and sends it, and the main thread's
//! heartbeat and status, which report a lost camera (lifecycle `Fault`) and the frame drops.

use crate::cloud::{Drops, Rays};
use crate::rs2;
use crate::source::{Next, Source};
use softjig_shared::config::CellConfig;
use softjig_shared::ipc::{self, CloudPub};
use softjig_shared::msg::{CloudHeader, FrameId, Lifecycle, ServiceId};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::time::monotonic_ns;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Who this process is.
pub const SERVICE: ServiceId = ServiceId::Camera;

/// What the streaming thread tells the main thread, without locks.
#[derive(Debug, Default)]
pub struct Health {
    state: AtomicU8,
    /// Frames published.
    pub published: AtomicU64,
    /// Frames the camera numbered that never arrived.
    pub dropped: AtomicU64,
    /// Times the camera was lost.
    pub losses: AtomicU64,
}

/// The streaming thread's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Frames arrive.
    Streaming,
    /// No frame within `camera.realsense.frame_timeout_ms`: looked for again.
    Lost,
    /// A recording played to its end.
    Ended,
}

impl Health {
    /// The streaming thread's state.
    pub fn state(&self) -> State {
        match self.state.load(Ordering::Relaxed) {
            0 => State::Streaming,
            1 => State::Lost,
            _ => State::Ended,
        }
    }

    fn set(&self, s: State) {
        self.state.store(s as u8, Ordering::Relaxed);
    }
}

/// Runs the bridge on an opened source until SIGINT/SIGTERM, or the end of a recording.
pub fn run(args: &CommonArgs, source: Source) -> Result<Shutdown, RuntimeError> {
    let rt = Runtime::configure(SERVICE, args)?;
    let stop = Arc::new(AtomicBool::new(false));
    let health = Arc::new(Health::default());
    let playback = source.is_playback();
    let streaming = {
        let (instance, cell) = (rt.instance.clone(), rt.cell.clone());
        let (stop, health) = (stop.clone(), health.clone());
        std::thread::Builder::new()
            .name("camera-stream".into())
            .spawn(move || stream(&instance, &cell, source, &stop, &health))
            .map_err(|e| RuntimeError::Service(format!("cannot start the stream thread: {e}")))?
    };
    rt.set_detail("streaming");
    let result = rt.run_while(|| {
        let (n, dropped) = (
            health.published.load(Ordering::Relaxed),
            health.dropped.load(Ordering::Relaxed),
        );
        match health.state() {
            State::Streaming => {
                rt.set_lifecycle(Lifecycle::Running);
                rt.set_detail(&format!("streaming: {n} frames, {dropped} dropped"));
            }
            State::Lost => {
                rt.set_lifecycle(Lifecycle::Fault);
                rt.set_detail(&format!(
                    "camera lost (no frame within camera.realsense.frame_timeout_ms), \
                     reconnecting: {n} frames, {dropped} dropped"
                ));
            }
            State::Ended => rt.set_detail(&format!("recording ended: {n} frames")),
        }
        !streaming.is_finished()
    });
    stop.store(true, Ordering::Relaxed);
    let streamed = streaming
        .join()
        .map_err(|_| RuntimeError::Service("the stream thread panicked".into()))?;
    tracing::info!(
        "camera: {} frames published, {} dropped by the camera, lost {} times{}",
        health.published.load(Ordering::Relaxed),
        health.dropped.load(Ordering::Relaxed),
        health.losses.load(Ordering::Relaxed),
        if playback { " (playback)" } else { "" }
    );
    let how = result?;
    streamed.map_err(RuntimeError::Service)?;
    Ok(how)
}

/// The streaming thread: one cloud per depth frame until `stop`, the end of a recording or an
/// error librealsense will not recover from.
fn stream(
    instance: &str,
    cell: &CellConfig,
    mut source: Source,
    stop: &AtomicBool,
    health: &Health,
) -> Result<(), String> {
    let node = ipc::node(instance, SERVICE, false).map_err(|e| e.to_string())?;
    let clouds = CloudPub::open_clouds(&node).map_err(|e| e.to_string())?;
    let rs = &cell.camera.realsense;
    let range = (
        (cell.camera.min_depth_mm * 1e-3) as f32,
        (cell.camera.max_depth_mm * 1e-3) as f32,
    );
    let pose = softjig_shared::convert::isometry_to_pose(&cell.camera_frame(), FrameId::World);
    let timeout = Duration::from_millis(rs.frame_timeout_ms);
    let mut rays = Rays::default();
    let mut drops = Drops::default();
    let mut seq = 0u64;
    let mut last_frame = Instant::now();
    // Wait in short slices, so a stop request is seen within 100 ms.
    let slice_ms = 100u32.min(rs.frame_timeout_ms as u32);
    while !stop.load(Ordering::Relaxed) {
        match source.next(slice_ms) {
            Ok(Next::Frame) => {}
            Ok(Next::Ended) => {
                health.set(State::Ended);
                return Ok(());
            }
            Ok(Next::Timeout) => {
                if last_frame.elapsed() >= timeout && !source.is_playback() {
                    lost(&mut source, cell, stop, health);
                    last_frame = Instant::now();
                }
                continue;
            }
            Err(e) if !source.is_playback() => {
                tracing::warn!("camera: {e}");
                lost(&mut source, cell, stop, health);
                last_frame = Instant::now();
                continue;
            }
            Err(e) => return Err(format!("playback: {e}")),
        }
        let Some(view) = source.view() else { continue };
        let view = view.map_err(|e| e.to_string())?;
        // The header's stamp: when the frame reached the bridge (librealsense's own timestamp is
        // the camera's clock, not CLOCK_MONOTONIC).
        let received_ns = monotonic_ns();
        last_frame = Instant::now();
        if health.state() == State::Lost {
            tracing::info!("camera: frames again");
        }
        health.set(State::Streaming);
        if !rays.matches(&view.intrinsics) {
            // Once per stream configuration: librealsense's deprojection of every pixel.
            let (api, k) = (source.api(), view.intrinsics);
            rays = Rays::new(k, |u, v| rs2::deproject_ray(api, &k, u, v));
            tracing::info!(
                "camera: {}x{} depth, {:.6} m units, fx {:.1} fy {:.1} ppx {:.1} ppy {:.1}, \
                 distortion model {}",
                k.width,
                k.height,
                view.units_m,
                k.fx,
                k.fy,
                k.ppx,
                k.ppy,
                k.model
            );
        }
        if rays.len() != view.width * view.height {
            return Err(format!(
                "a {}x{} frame does not match its intrinsics ({}x{})",
                view.width,
                view.height,
                rays.header_intrinsics().width,
                rays.header_intrinsics().height
            ));
        }
        if rays.len() > softjig_shared::msg::MAX_CLOUD_POINTS {
            return Err(format!(
                "a {}x{} depth stream is larger than one 848x480 cloud: set \
                 camera.realsense.decimation to 2 or more",
                view.width, view.height
            ));
        }
        drops.frame(view.number);
        seq += 1;
        publish_frame(&clouds, &rays, &view, range, (seq, received_ns), pose)
            .map_err(|e| e.to_string())?;
        health.published.fetch_add(1, Ordering::Relaxed);
        health.dropped.store(drops.dropped, Ordering::Relaxed);
    }
    Ok(())
}

/// Publishes one depth frame as an organized cloud, each point deprojected straight into the
/// loaned sample (one pass over the frame, no buffer); `(seq, stamp_ns)` go into the header.
pub fn publish_frame(
    clouds: &CloudPub,
    rays: &Rays,
    view: &rs2::DepthView<'_>,
    range_m: (f32, f32),
    (seq, stamp_ns): (u64, u64),
    camera_pose: softjig_shared::msg::Pose,
) -> Result<usize, softjig_shared::ipc::IpcError> {
    clouds.publish_with(rays.len(), rays.points(view, range_m), || CloudHeader {
        stamp_ns,
        seq,
        frame: FrameId::Camera,
        camera_pose,
        intrinsics: rays.header_intrinsics(),
        num_points: 0,
    })
}

/// A live camera that stopped sending: reported, then its pipeline restarted every
/// `reconnect_period_ms` until it streams again (or a stop).
fn lost(source: &mut Source, cell: &CellConfig, stop: &AtomicBool, health: &Health) {
    health.set(State::Lost);
    health.losses.fetch_add(1, Ordering::Relaxed);
    tracing::warn!("camera: no frame within camera.realsense.frame_timeout_ms; reconnecting");
    let period = Duration::from_millis(cell.camera.realsense.reconnect_period_ms);
    while !stop.load(Ordering::Relaxed) {
        match source.restart() {
            Ok(()) => return,
            Err(e) => tracing::debug!("camera: reconnect: {e}"),
        }
        // The period between attempts (not a race fix): librealsense has no "device arrived"
        // wait on the pipeline, and a stop is seen within 100 ms.
        let until = Instant::now() + period;
        while Instant::now() < until && !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(100).min(period));
        }
    }
}
