//! Where things are.

use std::path::{Path, PathBuf};

/// The workspace root (the folder of the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The cargo target folder (`CARGO_TARGET_DIR` or `<root>/target`).
pub fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"))
}

/// The folder of the service binaries for a profile (`debug` or `release`).
pub fn bin_dir(release: bool) -> PathBuf {
    target_dir().join(if release { "release" } else { "debug" })
}

/// The topology file `config/topologies/<name>.toml`.
pub fn topology_file(name: &str) -> PathBuf {
    workspace_root()
        .join("config/topologies")
        .join(format!("{name}.toml"))
}

/// Removes from `cmd`'s environment the variables `cargo run` set for xtask itself
/// (`CARGO_PKG_*`, `CARGO_MANIFEST_*`, ...): they describe xtask, not what `cmd` runs.
pub fn without_cargo_run_env(cmd: &mut std::process::Command) {
    const SET_BY_CARGO_RUN: [&str; 5] = [
        "CARGO_PKG_",
        "CARGO_MANIFEST_",
        "CARGO_CRATE_",
        "CARGO_BIN_",
        "CARGO_PRIMARY_",
    ];
    for (key, _) in std::env::vars_os() {
        if SET_BY_CARGO_RUN
            .iter()
            .any(|p| key.to_string_lossy().starts_with(p))
        {
            cmd.env_remove(&key);
        }
    }
}
