//! # softjig-camera: the camera bridge
//!
//! The process between an Intel RealSense depth camera (a D455 in the paper) and the grader:
//! each depth frame becomes one organized cloud on `softjig/camera/cloud`, deprojected straight
//! into the loaned iceoryx2 sample. It is the cell topology's camera; in sim the twin publishes
//! the same topic itself.
//!
//! * [`rs2`]: librealsense2's C API, loaded at run time (`camera.realsense.library`), so the
//!   crate builds without the vendor SDK; every error names the C function that failed.
//! * [`source`]: a device by serial or a recording played back, through one pipeline and
//!   librealsense's own post-processing filters.
//! * [`cloud`]: a depth frame → points (librealsense's deprojection once per stream, a multiply
//!   per pixel), frame drops; no IPC, unit-tested.
//! * [`service`]: the process's threads; a lost camera is a `Fault` on its heartbeat and status
//!   and is reconnected when it returns.

pub mod cloud;
pub mod rs2;
pub mod service;
pub mod source;

/// Writes the valid points (NaN ones left out) as an ASCII PLY, metres, in the camera's optical
/// frame; `comment` lines go into the header.
pub fn write_ply(
    path: &std::path::Path,
    points: &[softjig_shared::msg::CloudPoint],
    comments: &[String],
) -> Result<usize, String> {
    use std::io::Write;
    let valid: Vec<_> = points
        .iter()
        .filter(|p| p.xyz_m.iter().all(|v| v.is_finite()))
        .collect();
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let io = |e: std::io::Error| format!("{}: {e}", path.display());
    writeln!(w, "ply\nformat ascii 1.0").map_err(io)?;
    for c in comments {
        writeln!(w, "comment {c}").map_err(io)?;
    }
    writeln!(
        w,
        "element vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header",
        valid.len()
    )
    .map_err(io)?;
    for p in &valid {
        writeln!(w, "{} {} {}", p.xyz_m[0], p.xyz_m[1], p.xyz_m[2]).map_err(io)?;
    }
    w.flush().map_err(io)?;
    Ok(valid.len())
}
