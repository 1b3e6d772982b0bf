//! Live monitoring through rerun: one recording of the whole cell.
//!
//! Every process opens its rerun stream from one option, `--rerun off|save:PATH|connect[:ADDR]|spawn`
//! (or `SOFTJIG_RERUN`), with the recording id the launcher hands all processes of a run
//! (`SOFTJIG_RECORDING_ID`), so their data lands in one recording. The world frame is REP-103:
//! right-handed, z up, metres. Entity paths are named once, in [`paths`].
//!
//! Logging never runs on a real-time path: a control loop hands decimated samples to a logger
//! thread through a bounded channel (`try_send`, never blocking) and rerun's own batcher does the
//! I/O. A connection goes to loopback unless an address says otherwise: a cell PC's telemetry is
//! not for the plant network.
//!
//! [`Sink`] parsing is always compiled (the launcher validates the option); opening a stream
//! needs the `rerun` feature.

use std::path::PathBuf;

/// Environment variable with the `--rerun` value, set by the launcher for every child.
pub const RERUN_ENV: &str = "SOFTJIG_RERUN";
/// Environment variable with the run's rerun recording id, set by the launcher.
pub const RECORDING_ID_ENV: &str = "SOFTJIG_RECORDING_ID";
/// rerun's application id for softjig.
pub const APPLICATION_ID: &str = "softjig";
/// Where `connect` goes without an address: the local viewer's gRPC proxy, on loopback.
pub const DEFAULT_CONNECT: &str = "127.0.0.1:9876";

/// Entity paths, in one place.
pub mod paths {
    /// The world frame (z up, metres).
    pub const WORLD: &str = "world";
    /// The jig.
    pub const JIG: &str = "world/jig";
    /// The commanded TCP pose.
    pub const TCP: &str = "world/robot/tcp";
    /// The commanded TCP path of the current motion.
    pub const TCP_PATH: &str = "world/robot/tcp_path";
    /// The part.
    pub const PART: &str = "world/part";
    /// The jammed jig's surface as the planner models it (jig frame).
    pub const JIG_SURFACE: &str = "world/jig/surface";
    /// The twin's ground truth (jig frame): the real jammed surface (`surface`), never sent to
    /// the services.
    pub const TRUTH: &str = "world/jig/truth";
    /// What the grader saw and estimated (jig frame): `observed`, `estimate`.
    pub const GRADER: &str = "world/jig/grader";
    /// The grader's grades as text.
    pub const GRADER_LOG: &str = "grader/grades";
    /// The plan (jig frame): `part`, `contacts`, `com`, `support_polygon`, `grasps` below it.
    pub const PLAN: &str = "world/jig/plan";
    /// The camera's point cloud.
    pub const CLOUD: &str = "camera/cloud";
    /// Setpoint position x, y, z (m).
    pub const SETPOINT_POSITION: &str = "plots/trajgen/position";
    /// Setpoint linear velocity (m/s).
    pub const SETPOINT_VELOCITY: &str = "plots/trajgen/velocity";
    /// Setpoint linear acceleration (m/s²).
    pub const SETPOINT_ACCELERATION: &str = "plots/trajgen/acceleration";
    /// The jig's gauge pressure (Pa).
    pub const VACUUM_PRESSURE: &str = "plots/vacuum/pressure";
    /// The vacuum and reset valves (1 = open).
    pub const VACUUM_VALVES: &str = "plots/vacuum/valves";
    /// The supervisor's state.
    pub const SUPERVISOR_STATE: &str = "supervisor/state";
    /// Text logs of a process: `logs/<service>`.
    pub const LOGS: &str = "logs";
}

/// Where a process's rerun stream goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// No telemetry.
    Off,
    /// Write an `.rrd` file.
    Save(PathBuf),
    /// Stream to a viewer or recorder at `host:port` (gRPC proxy).
    Connect(String),
    /// Start a local viewer and stream to it.
    Spawn,
}

impl std::str::FromStr for Sink {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "" | "off" => Ok(Sink::Off),
            "spawn" => Ok(Sink::Spawn),
            "connect" => Ok(Sink::Connect(DEFAULT_CONNECT.into())),
            _ => {
                if let Some(path) = s.strip_prefix("save:").filter(|p| !p.is_empty()) {
                    Ok(Sink::Save(PathBuf::from(path)))
                } else if let Some(addr) = s.strip_prefix("connect:").filter(|a| !a.is_empty()) {
                    Ok(Sink::Connect(addr.to_string()))
                } else {
                    Err(format!(
                        "--rerun {s:?}: expected off, save:PATH, connect, connect:HOST:PORT or spawn"
                    ))
                }
            }
        }
    }
}

#[cfg(feature = "rerun")]
pub use stream::*;

#[cfg(feature = "rerun")]
mod stream {
    use super::*;
    use crate::ServiceId;

    /// The recording stream type.
    pub use rerun::RecordingStream;

    /// Opens the stream of `service` for `sink`; `None` for [`Sink::Off`]. The world's view
    /// coordinates are logged once.
    pub fn open(service: ServiceId, sink: &Sink) -> Result<Option<RecordingStream>, String> {
        if *sink == Sink::Off {
            return Ok(None);
        }
        let mut builder = rerun::RecordingStreamBuilder::new(APPLICATION_ID);
        if let Ok(id) = std::env::var(RECORDING_ID_ENV) {
            builder = builder.recording_id(id);
        }
        let err = |e: rerun::RecordingStreamError| format!("{service}: rerun: {e}");
        let rec = match sink {
            Sink::Off => return Ok(None),
            Sink::Save(path) => builder.save(path).map_err(err)?,
            Sink::Connect(addr) => builder
                .connect_grpc_opts(format!("rerun+http://{addr}/proxy"))
                .map_err(err)?,
            Sink::Spawn => builder.spawn().map_err(err)?,
        };
        rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(err)?;
        Ok(Some(rec))
    }

    /// A triangle mesh with its vertices moved by `pose` (e.g. a part's mesh, part frame → the
    /// entity's frame): the one conversion of the model's meshes for rerun.
    pub fn posed_mesh(
        vertices: &[nalgebra::Point3<f64>],
        triangles: &[[u32; 3]],
        pose: &nalgebra::Isometry3<f64>,
    ) -> rerun::Mesh3D {
        let vertices: Vec<[f32; 3]> = vertices
            .iter()
            .map(|v| {
                let p = pose * v;
                [p.x as f32, p.y as f32, p.z as f32]
            })
            .collect();
        rerun::Mesh3D::new(vertices).with_triangle_indices(triangles.to_vec())
    }

    /// Sets the shared `monotonic` timeline (s of `CLOCK_MONOTONIC`) that all processes use.
    pub fn set_time(rec: &RecordingStream, stamp_ns: u64) {
        rec.set_duration_secs("monotonic", stamp_ns as f64 * 1e-9);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sink_option_parses_every_form_and_rejects_the_rest() {
        assert_eq!("off".parse::<Sink>(), Ok(Sink::Off));
        assert_eq!("spawn".parse::<Sink>(), Ok(Sink::Spawn));
        assert_eq!(
            "save:/tmp/a.rrd".parse::<Sink>(),
            Ok(Sink::Save("/tmp/a.rrd".into()))
        );
        assert_eq!(
            "connect".parse::<Sink>(),
            Ok(Sink::Connect("127.0.0.1:9876".into()))
        );
        assert_eq!(
            "connect:10.0.0.2:9000".parse::<Sink>(),
            Ok(Sink::Connect("10.0.0.2:9000".into()))
        );
        for bad in ["save:", "connect:", "stdout", "save"] {
            assert!(bad.parse::<Sink>().is_err(), "{bad}");
        }
    }
}
