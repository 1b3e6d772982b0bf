//! A bag as a rerun recording (`recorder rerun BAG OUT.rrd`, `cargo xtask bag rerun`): a bag
//! from the cell looked at in the viewer a live run streams to, on the same entity paths and
//! the same `monotonic` timeline ([`telemetry::paths`]).
//!
//! Decoded by the channels' layouts ([`wire::decode`]), not by the Rust types, so any bag of
//! this format converts. Clouds are moved into the world frame by their header's camera pose.

use crate::info;
use softjig_shared::telemetry::{self, APPLICATION_ID, paths};
use softjig_shared::wire::{self, WireType};
use std::collections::BTreeMap;
use std::path::Path;

/// What a conversion wrote.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Converted {
    /// Rerun log calls per entity path.
    pub entities: BTreeMap<String, u64>,
    /// Messages read.
    pub messages: u64,
    /// Why the bag ended early, for an unfinished one.
    pub truncated: Option<String>,
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn pose(v: &serde_json::Value) -> ([f32; 3], [f32; 4]) {
    let p = &v["position_m"];
    let q = &v["orientation_wxyz"];
    (
        [f(&p[0]) as f32, f(&p[1]) as f32, f(&p[2]) as f32],
        // rerun's quaternions are xyzw.
        [
            f(&q[1]) as f32,
            f(&q[2]) as f32,
            f(&q[3]) as f32,
            f(&q[0]) as f32,
        ],
    )
}

/// Converts `bag` into `out` (.rrd).
pub fn convert(bag: &Path, out: &Path) -> Result<Converted, String> {
    let rec = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
        .save(out)
        .map_err(|e| format!("{}: {e}", out.display()))?;
    rec.log_static(paths::WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())
        .map_err(|e| e.to_string())?;
    let mut done = Converted::default();
    let mut layouts: BTreeMap<String, Option<WireType>> = BTreeMap::new();
    let mut failure = None;
    let truncated = info::for_each_message(bag, |m| {
        done.messages += 1;
        let topic = m.channel.topic.as_str();
        let layout = layouts.entry(topic.to_string()).or_insert_with(|| {
            m.channel
                .schema
                .as_ref()
                .and_then(|s| serde_json::from_slice::<WireType>(&s.data).ok())
        });
        let Some(layout) = layout else { return };
        // A cloud's points are read straight from the bytes (3 × f32 each, after the header):
        // decoding 400 000 of them into JSON would take seconds a frame.
        let (layout, points): (&WireType, &[u8]) = match layout {
            WireType::SliceWithHeader { header, .. } => {
                (header, m.data.get(header.size()..).unwrap_or_default())
            }
            other => (other, &[]),
        };
        let Ok(v) = wire::decode(layout, &m.data) else {
            return;
        };
        telemetry::set_time(&rec, m.log_time);
        let mut log = |path: String, result: Result<(), rerun::RecordingStreamError>| {
            if let Err(e) = result {
                failure.get_or_insert(e.to_string());
            }
            *done.entities.entry(path).or_default() += 1;
        };
        match topic {
            "softjig/supervisor/state" => {
                let text = format!(
                    "cycle {} {} {}: {}",
                    v["cycle"],
                    v["part"].as_str().unwrap_or(""),
                    v["state"].as_str().unwrap_or("?"),
                    v["reason"].as_str().unwrap_or("")
                );
                let level = if v["state"] == "Safe" {
                    "ERROR"
                } else {
                    "INFO"
                };
                log(
                    paths::SUPERVISOR_STATE.into(),
                    rec.log(
                        paths::SUPERVISOR_STATE,
                        &rerun::TextLog::new(text).with_level(level),
                    ),
                );
            }
            "softjig/vacuum/state" => {
                log(
                    paths::VACUUM_PRESSURE.into(),
                    rec.log(
                        paths::VACUUM_PRESSURE,
                        &rerun::Scalars::single(f(&v["pressure_pa"])),
                    ),
                );
            }
            "softjig/robot/state" => {
                let (t, q) = pose(&v["tcp"]);
                log(
                    paths::TCP.into(),
                    rec.log(
                        paths::TCP,
                        &rerun::Transform3D::from_translation_rotation(
                            t,
                            rerun::Quaternion::from_xyzw(q),
                        ),
                    ),
                );
            }
            "softjig/robot/setpoint" => {
                let (t, _) = pose(&v["tcp"]);
                log(
                    paths::SETPOINT_POSITION.into(),
                    rec.log(
                        paths::SETPOINT_POSITION,
                        &rerun::Scalars::new(t.map(f64::from)),
                    ),
                );
            }
            "softjig/camera/cloud" => {
                let (t, q) = pose(&v["camera_pose"]);
                let rot = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[3], q[0], q[1], q[2],
                ));
                let shift = nalgebra::Vector3::from(t);
                let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                let points: Vec<[f32; 3]> = points
                    .chunks_exact(12)
                    .map(|p| nalgebra::Vector3::new(f(p), f(&p[4..]), f(&p[8..])))
                    .filter(|c| c.iter().all(|v| v.is_finite()))
                    .map(|c| (rot * c + shift).into())
                    .collect();
                log(
                    paths::CLOUD.into(),
                    rec.log(
                        paths::CLOUD,
                        &rerun::Points3D::new(points).with_radii([0.0005]),
                    ),
                );
            }
            // Everything else as a line of text: the message as JSON, under bag/<topic>.
            _ if !matches!(topic, "softjig/heartbeat" | "softjig/motion/status") => {
                let path = format!("bag/{topic}");
                let text = v.to_string();
                log(path.clone(), rec.log(path, &rerun::TextLog::new(text)));
            }
            _ => {}
        }
    })?;
    rec.flush_blocking().map_err(|e| e.to_string())?;
    if let Some(e) = failure {
        return Err(format!("{}: {e}", out.display()));
    }
    done.truncated = truncated;
    Ok(done)
}
