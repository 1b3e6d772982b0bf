//! librealsense for the camera tests without a camera ([`xtask::realsense`]), with the tests'
//! conventions: panics with the reason, files in a [`TempDir`].

use crate::{TempDir, workspace_root};
use std::path::{Path, PathBuf};
pub use xtask::realsense::{Intrinsics, Stream};

/// `config/cell.toml` with `[camera.realsense]` pointing at the wheel in target/venv, written
/// into `dir`.
pub fn cell_config_with_wheel(dir: &TempDir) -> PathBuf {
    let wheel = xtask::realsense::wheel().unwrap_or_else(|e| panic!("{e}"));
    let text =
        std::fs::read_to_string(workspace_root().join("config/cell.toml")).expect("cell.toml");
    dir.write("cell.toml", &wheel.apply(&text))
}

/// Records `frames` into `dir/name` through librealsense's software device and recorder.
pub fn record(
    dir: &TempDir,
    name: &str,
    k: Intrinsics,
    units_m: f64,
    stream: Stream,
    frames: &[Vec<u16>],
) -> PathBuf {
    xtask::realsense::record(dir.path(), name, k, units_m, stream, frames)
        .unwrap_or_else(|e| panic!("{e}"))
}

/// Compiles a shared object that claims to be librealsense `version` (it has only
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

/// The path as a TOML string.
pub fn toml_path(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}
