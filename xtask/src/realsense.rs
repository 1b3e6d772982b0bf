//! librealsense without a camera, for the tests and the camera benchmark: the PyPI
//! `pyrealsense2` wheel in target/venv (its extension module exports librealsense's C API), and
//! recordings of depth frames written through librealsense's software device and recorder
//! (`tests/support/realsense_record.py`).

use crate::paths;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The venv's Python (`cargo xtask test` installs tests/requirements.txt there).
pub fn python() -> Result<PathBuf, String> {
    let python = paths::target_dir().join("venv/bin/python");
    if python.exists() {
        Ok(python)
    } else {
        Err(format!(
            "{} is missing: `cargo xtask test` installs tests/requirements.txt",
            python.display()
        ))
    }
}

/// What the camera bridge loads to use the wheel: `camera.realsense.library` and `.preload`.
#[derive(Debug, Clone)]
pub struct Wheel {
    /// pyrealsense2's extension module.
    pub library: PathBuf,
    /// libpython3.X.so.1.0 and libusb-1.0.so, loaded before it.
    pub preload: Vec<PathBuf>,
}

/// Finds the wheel's files without importing it (that would need libusb loaded first).
pub fn wheel() -> Result<Wheel, String> {
    let script = r#"
import glob, importlib.util, os, sysconfig
rs = importlib.util.find_spec("pyrealsense2").submodule_search_locations[0]
usb = importlib.util.find_spec("libusb_package").submodule_search_locations[0]
print(glob.glob(os.path.join(rs, "pyrealsense2.cpython-*.so"))[0])
print(os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")))
print(os.path.join(usb, "libusb-1.0.so"))
"#;
    let out = Command::new(python()?)
        .args(["-c", script])
        .output()
        .map_err(|e| format!("the venv's python: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "finding pyrealsense2 in target/venv: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    let paths: Vec<PathBuf> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(PathBuf::from)
        .collect();
    if let Some(p) = paths.iter().find(|p| !p.exists()) {
        return Err(format!(
            "{} is missing (a Python built without --enable-shared has no libpython.so)",
            p.display()
        ));
    }
    Ok(Wheel {
        library: paths[0].clone(),
        preload: paths[1..].to_vec(),
    })
}

impl Wheel {
    /// `cell_toml`'s `[camera.realsense]` library and preload lines pointing at the wheel.
    pub fn apply(&self, cell_toml: &str) -> String {
        let q = |p: &Path| format!("{:?}", p.display().to_string());
        let preload: Vec<String> = self.preload.iter().map(|p| q(p)).collect();
        let mut out = String::new();
        for line in cell_toml.lines() {
            if line.starts_with("library = ") {
                out += &format!("library = {}", q(&self.library));
            } else if line.starts_with("preload = ") {
                out += &format!("preload = [{}]", preload.join(", "));
            } else {
                out += line;
            }
            out.push('\n');
        }
        out
    }
}

/// The stream a recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Z16 depth (frames are u16 per pixel).
    Depth,
    /// Y8 infrared only (the high byte of each u16): a recording with no depth stream.
    Infrared,
}

/// Pinhole intrinsics of a recorded stream, px.
#[derive(Debug, Clone, Copy)]
pub struct Intrinsics {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub ppx: f64,
    /// Principal point y, px.
    pub ppy: f64,
}

impl From<softjig_shared::CameraIntrinsics> for Intrinsics {
    fn from(k: softjig_shared::CameraIntrinsics) -> Self {
        Self {
            width: k.width as usize,
            height: k.height as usize,
            fx: k.fx,
            fy: k.fy,
            ppx: k.cx,
            ppy: k.cy,
        }
    }
}

/// Records `frames` (row-major pixels) into `dir/name` (a `.db3`) through librealsense's
/// software device and recorder, at 30 Hz; `units_m` is the depth stream's depth units.
pub fn record(
    dir: &Path,
    name: &str,
    k: Intrinsics,
    units_m: f64,
    stream: Stream,
    frames: &[Vec<u16>],
) -> Result<PathBuf, String> {
    let mut files = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        if f.len() != k.width * k.height {
            return Err(format!(
                "frame {i}: {} pixels, not {}x{}",
                f.len(),
                k.width,
                k.height
            ));
        }
        let bytes: Vec<u8> = match stream {
            Stream::Depth => f.iter().flat_map(|v| v.to_le_bytes()).collect(),
            Stream::Infrared => f.iter().map(|v| (*v >> 8) as u8).collect(),
        };
        let file = format!("{name}-{i}.raw");
        std::fs::write(dir.join(&file), bytes).map_err(|e| format!("{file}: {e}"))?;
        files.push(file);
    }
    let spec = serde_json::json!({
        "width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "ppx": k.ppx, "ppy": k.ppy,
        "depth_units": units_m, "fps": 30,
        "stream": if stream == Stream::Depth { "depth" } else { "infrared" },
        "frames": files,
    });
    let spec_path = dir.join(format!("{name}.json"));
    std::fs::write(&spec_path, spec.to_string()).map_err(|e| format!("{name}.json: {e}"))?;
    let out = dir.join(name);
    let run = Command::new(python()?)
        .arg(paths::workspace_root().join("tests/support/realsense_record.py"))
        .arg(&spec_path)
        .arg(&out)
        .output()
        .map_err(|e| format!("realsense_record.py: {e}"))?;
    for f in spec["frames"].as_array().into_iter().flatten() {
        let _ = std::fs::remove_file(dir.join(f.as_str().unwrap_or_default()));
    }
    if !run.status.success() || !out.exists() {
        return Err(format!(
            "realsense_record.py: {}",
            String::from_utf8_lossy(&run.stderr)
        ));
    }
    Ok(out)
}
