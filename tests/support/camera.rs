//! librealsense for the camera tests without a camera: the PyPI `pyrealsense2` wheel in
//! target/venv (its module exports librealsense's C API), and recordings of depth frames
//! written through librealsense's software device (`tests/support/realsense_record.py`).

use crate::{TempDir, cell_config_with_lines, workspace_root};
use std::path::{Path, PathBuf};

/// The venv's Python (`cargo xtask test` installs tests/requirements.txt there).
fn python() -> PathBuf {
    let python = workspace_root().join("target/venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: `cargo xtask test` installs tests/requirements.txt",
        python.display()
    );
    python
}

/// What the bridge loads to use the wheel: the module (as `camera.realsense.library`), and
/// what it needs loaded first (libpython, libusb) as `camera.realsense.preload`.
#[derive(Debug, Clone)]
pub struct Wheel {
    /// pyrealsense2's extension module.
    pub library: PathBuf,
    /// libpython3.X.so.1.0 and libusb-1.0.so.
    pub preload: Vec<PathBuf>,
}

/// Finds the wheel's files without importing it (that would need libusb loaded).
pub fn wheel() -> Wheel {
    let script = r#"
import glob, importlib.util, os, sysconfig
rs = importlib.util.find_spec("pyrealsense2").submodule_search_locations[0]
usb = importlib.util.find_spec("libusb_package").submodule_search_locations[0]
print(glob.glob(os.path.join(rs, "pyrealsense2.cpython-*.so"))[0])
print(os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")))
print(os.path.join(usb, "libusb-1.0.so"))
"#;
    let out = std::process::Command::new(python())
        .args(["-c", script])
        .output()
        .expect("run the venv's python");
    assert!(
        out.status.success(),
        "finding pyrealsense2: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let paths: Vec<PathBuf> = text.lines().map(PathBuf::from).collect();
    for p in &paths {
        assert!(
            p.exists(),
            "{} is missing (a Python built without --enable-shared has no libpython.so)",
            p.display()
        );
    }
    Wheel {
        library: paths[0].clone(),
        preload: paths[1..].to_vec(),
    }
}

/// `config/cell.toml` with `[camera.realsense]` pointing at the wheel (and `extra` lines
/// replaced too), written into `dir`.
pub fn cell_config_with_wheel(dir: &TempDir, extra: &[(&str, String)]) -> PathBuf {
    let w = wheel();
    let preload: Vec<String> = w
        .preload
        .iter()
        .map(|p| format!("{:?}", p.display().to_string()))
        .collect();
    let mut lines = vec![
        (
            "library = ",
            format!("library = {:?}", w.library.display().to_string()),
        ),
        ("preload = ", format!("preload = [{}]", preload.join(", "))),
    ];
    lines.extend(extra.iter().cloned());
    cell_config_with_lines(dir, &lines)
}

/// The stream a recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// Z16 depth (`frames` are u16 per pixel).
    Depth,
    /// Y8 infrared only: a recording with no depth stream.
    Infrared,
}

/// Pinhole intrinsics of a recorded stream, px.
#[derive(Debug, Clone, Copy)]
pub struct Intrinsics {
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Focal lengths and principal point, px.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub ppx: f64,
    /// See `fx`.
    pub ppy: f64,
}

/// Records `frames` (row-major pixels) into `dir/name` through librealsense's software device
/// and recorder; `units_m` is the depth stream's depth units.
pub fn record(
    dir: &TempDir,
    name: &str,
    k: Intrinsics,
    units_m: f64,
    stream: Stream,
    frames: &[Vec<u16>],
) -> PathBuf {
    let mut files = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.len(), k.width * k.height);
        let bytes: Vec<u8> = match stream {
            Stream::Depth => f.iter().flat_map(|v| v.to_le_bytes()).collect(),
            Stream::Infrared => f.iter().map(|v| (*v >> 8) as u8).collect(),
        };
        let file = format!("{name}-{i}.raw");
        std::fs::write(dir.path().join(&file), bytes).expect("write a frame");
        files.push(file);
    }
    let spec = serde_json::json!({
        "width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "ppx": k.ppx, "ppy": k.ppy,
        "depth_units": units_m, "fps": 30,
        "stream": if stream == Stream::Depth { "depth" } else { "infrared" },
        "frames": files,
    });
    let spec_path = dir.write(&format!("{name}.json"), &spec.to_string());
    let out = dir.path().join(name);
    let run = std::process::Command::new(python())
        .arg(workspace_root().join("tests/support/realsense_record.py"))
        .arg(&spec_path)
        .arg(&out)
        .output()
        .expect("run realsense_record.py");
    assert!(
        run.status.success() && out.exists(),
        "realsense_record.py: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    out
}

/// Compiles a shared object that claims to be librealsense `version` (only
/// `rs2_get_api_version`), for the version check.
pub fn fake_librealsense(dir: &TempDir, version: i32) -> PathBuf {
    let src = dir.write(
        "fake_rs2.c",
        &format!("int rs2_get_api_version(void **error) {{ (void)error; return {version}; }}\n"),
    );
    let out = dir.path().join("librealsense2-fake.so");
    let cc = std::process::Command::new("cc")
        .args(["-shared", "-fPIC", "-o"])
        .arg(&out)
        .arg(&src)
        .output()
        .expect("run cc");
    assert!(
        cc.status.success(),
        "cc: {}",
        String::from_utf8_lossy(&cc.stderr)
    );
    out
}

/// The path as TOML wants it in a string.
pub fn toml_path(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}
