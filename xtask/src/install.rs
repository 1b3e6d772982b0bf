//! `cargo xtask install|uninstall`: the topology as a set of systemd services on the cell PC.
//!
//! Under `--prefix` (default `/usr/local`):
//!
//! | path | what |
//! |---|---|
//! | `bin/<service>` | the binaries (release) |
//! | `etc/softjig/` | the config tree: `cell.toml`, `parts/`, `topologies/` |
//! | `lib/systemd/system/softjig-<topology>-<service>.service` | one unit per process |
//! | `lib/systemd/system/softjig-<topology>.target` | the target that groups them |
//! | `lib/sysusers.d/softjig.conf` | the one user all processes run as (iceoryx2 needs one) |
//! | `share/softjig/install.manifest` | every file install wrote (with the topologies that own it) and every folder it created |
//!
//! The topology file is the single source: start order and dependencies come from `after`
//! (`After=` + `Requires=`), restart policies from `restart` (`Restart=on-failure`,
//! `RestartSec=` the backoff, `StartLimitBurst=` the restarts), critical processes bind the target
//! (`BindsTo=`: one failing for good stops the cell, as the launcher does), and the real-time
//! settings raise the limits the services need to apply them themselves (`LimitRTPRIO=`,
//! `LimitMEMLOCK=infinity`). Uninstall removes exactly what the manifest lists: a file only
//! when no other installed topology still owns it (the binaries and the config tree are shared),
//! a folder only when install created it and it is empty.

use softjig_shared::config::{RestartPolicy, SchedPolicy, Topology};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The user every process runs as.
pub const USER: &str = "softjig";

/// One file install writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstallFile {
    /// Where, under the prefix.
    pub path: PathBuf,
    /// What: the bytes to write.
    pub contents: Contents,
    /// Unix mode.
    pub mode: u32,
}

/// A file's contents.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Contents {
    /// Generated text.
    Text(String),
    /// A copy of a file.
    Copy(PathBuf),
}

/// What install will write for a topology.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    /// The prefix.
    pub prefix: PathBuf,
    /// The topology's name.
    pub topology: String,
    /// The files, in write order.
    pub files: Vec<InstallFile>,
}

/// An install or uninstall failure.
#[derive(Debug, thiserror::Error)]
pub enum InstallError {
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A binary is missing.
    #[error("{}: no such binary (build with `cargo build --release --bins`)", .0.display())]
    MissingBinary(PathBuf),
    /// Nothing is installed there.
    #[error("{}: no install manifest: nothing of topology {} is installed under this prefix", .0.display(), .1)]
    NoManifest(PathBuf, String),
}

fn unit_name(topology: &str, process: &str) -> String {
    format!("softjig-{topology}-{process}.service")
}

fn target_name(topology: &str) -> String {
    format!("softjig-{topology}.target")
}

fn manifest_path(prefix: &Path) -> PathBuf {
    prefix.join("share/softjig/install.manifest")
}

/// What install wrote under a prefix: files with their owning topologies, folders it created.
#[derive(Debug, Default)]
struct Manifest {
    files: std::collections::BTreeMap<PathBuf, std::collections::BTreeSet<String>>,
    dirs: std::collections::BTreeSet<PathBuf>,
}

impl Manifest {
    fn read(path: &Path) -> Option<Self> {
        let text = std::fs::read_to_string(path).ok()?;
        let mut m = Manifest::default();
        for line in text.lines() {
            if let Some(d) = line.strip_prefix("dir ") {
                m.dirs.insert(PathBuf::from(d));
            } else if let Some(rest) = line.strip_prefix("file ")
                && let Some((owners, file)) = rest.split_once(' ')
            {
                m.files
                    .entry(PathBuf::from(file))
                    .or_default()
                    .extend(owners.split(',').map(str::to_string));
            }
        }
        Some(m)
    }

    fn write(&self, path: &Path) -> Result<(), InstallError> {
        let mut text = String::from(
            "# softjig install manifest: `cargo xtask uninstall` removes exactly these.\n",
        );
        for d in &self.dirs {
            let _ = writeln!(text, "dir {}", d.display());
        }
        for (f, owners) in &self.files {
            let owners: Vec<&str> = owners.iter().map(String::as_str).collect();
            let _ = writeln!(text, "file {} {}", owners.join(","), f.display());
        }
        std::fs::write(path, text).map_err(io_err(path))
    }
}

/// The unit of one process.
fn service_unit(t: &Topology, prefix: &Path, index: usize) -> String {
    let p = &t.processes[index];
    let etc = prefix.join("etc/softjig");
    let mut u = String::new();
    let _ = writeln!(
        u,
        "# Generated by `cargo xtask install` from {}.",
        t.file.display()
    );
    let _ = writeln!(u, "[Unit]");
    let _ = writeln!(u, "Description=softjig {} ({} topology)", p.name, t.name);
    let _ = writeln!(u, "PartOf={}", target_name(&t.name));
    let mut after: Vec<String> = p.after.iter().map(|d| unit_name(&t.name, d)).collect();
    if !after.is_empty() {
        let _ = writeln!(u, "After={}", after.join(" "));
        let _ = writeln!(u, "Requires={}", after.join(" "));
    }
    after.clear();
    if let RestartPolicy::OnFailure {
        max_restarts,
        backoff_ms,
    } = p.restart
    {
        // The launcher's budget over a run, as systemd's start limit over a window long enough
        // to hold every backoff.
        let window_s = (backoff_ms.saturating_mul(max_restarts as u64 + 1) / 1000).max(60);
        let _ = writeln!(u, "StartLimitIntervalSec={window_s}");
        let _ = writeln!(u, "StartLimitBurst={}", max_restarts + 1);
    }
    let _ = writeln!(u);
    let _ = writeln!(u, "[Service]");
    let _ = writeln!(u, "Type=simple");
    let _ = writeln!(u, "User={USER}");
    let _ = writeln!(u, "Group={USER}");
    let _ = writeln!(u, "WorkingDirectory={}", etc.display());
    let _ = writeln!(u, "Environment=SOFTJIG_INSTANCE={}", t.instance);
    if let Some(host) = &p.host {
        let _ = writeln!(u, "Environment={}={host}", crate::launch::HOST_ENV);
    }
    for (k, v) in &p.env {
        let _ = writeln!(u, "Environment=\"{k}={v}\"");
    }
    let mut exec = format!(
        "{} --topology {} --instance {}",
        prefix.join("bin").join(&p.name).display(),
        etc.join("topologies")
            .join(format!("{}.toml", t.name))
            .display(),
        t.instance
    );
    for a in &p.args {
        exec.push(' ');
        exec.push_str(a);
    }
    let _ = writeln!(u, "ExecStart={exec}");
    // SIGINT is the services' clean shutdown (finish the step, vent, exit 0).
    let _ = writeln!(u, "KillSignal=SIGINT");
    let _ = writeln!(u, "TimeoutStopSec={}ms", t.stop_timeout_ms);
    match p.restart {
        RestartPolicy::Never => {
            let _ = writeln!(u, "Restart=no");
        }
        RestartPolicy::OnFailure { backoff_ms, .. } => {
            let _ = writeln!(u, "Restart=on-failure");
            let _ = writeln!(u, "RestartSec={backoff_ms}ms");
        }
    }
    let rt = &p.realtime;
    if rt.policy != SchedPolicy::Other {
        let _ = writeln!(u, "LimitRTPRIO={}", rt.priority);
    }
    if rt.lock_memory {
        let _ = writeln!(u, "LimitMEMLOCK=infinity");
    }
    let _ = writeln!(u);
    let _ = writeln!(u, "[Install]");
    let _ = writeln!(u, "WantedBy={}", target_name(&t.name));
    u
}

fn target_unit(t: &Topology) -> String {
    let all: Vec<String> = t
        .processes
        .iter()
        .map(|p| unit_name(&t.name, &p.name))
        .collect();
    let critical: Vec<String> = t
        .processes
        .iter()
        .filter(|p| p.critical)
        .map(|p| unit_name(&t.name, &p.name))
        .collect();
    let mut u = String::new();
    let _ = writeln!(
        u,
        "# Generated by `cargo xtask install` from {}.",
        t.file.display()
    );
    let _ = writeln!(u, "[Unit]");
    let _ = writeln!(u, "Description=softjig cell, {} topology", t.name);
    let _ = writeln!(u, "Wants={}", all.join(" "));
    if !critical.is_empty() {
        let _ = writeln!(u, "BindsTo={}", critical.join(" "));
    }
    let _ = writeln!(u, "After=network-online.target");
    let _ = writeln!(u);
    let _ = writeln!(u, "[Install]");
    let _ = writeln!(u, "WantedBy=multi-user.target");
    u
}

fn config_files(root: &Path) -> Result<Vec<(PathBuf, PathBuf)>, InstallError> {
    let mut out = vec![(root.join("cell.toml"), PathBuf::from("cell.toml"))];
    for sub in ["parts", "topologies"] {
        let dir = root.join(sub);
        let entries = std::fs::read_dir(&dir).map_err(|source| InstallError::Io {
            path: dir.clone(),
            source,
        })?;
        let mut files: Vec<_> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        for f in files {
            let rel = Path::new(sub).join(f.file_name().unwrap_or_default());
            out.push((f, rel));
        }
    }
    Ok(out)
}

/// What install writes for `topology` under `prefix`, with binaries from `bin_dir` and the
/// config tree from `config_root`. With `require_binaries`, a missing binary is an error (a
/// dry run shows the plan without them).
pub fn plan(
    topology: &Topology,
    prefix: &Path,
    bin_dir: &Path,
    config_root: &Path,
    require_binaries: bool,
) -> Result<Plan, InstallError> {
    let mut files = Vec::new();
    for p in &topology.processes {
        let bin = bin_dir.join(&p.name);
        if require_binaries && !bin.is_file() {
            return Err(InstallError::MissingBinary(bin));
        }
        files.push(InstallFile {
            path: prefix.join("bin").join(&p.name),
            contents: Contents::Copy(bin),
            mode: 0o755,
        });
    }
    for (src, rel) in config_files(config_root)? {
        files.push(InstallFile {
            path: prefix.join("etc/softjig").join(rel),
            contents: Contents::Copy(src),
            mode: 0o644,
        });
    }
    let units = prefix.join("lib/systemd/system");
    for i in 0..topology.processes.len() {
        files.push(InstallFile {
            path: units.join(unit_name(&topology.name, &topology.processes[i].name)),
            contents: Contents::Text(service_unit(topology, prefix, i)),
            mode: 0o644,
        });
    }
    files.push(InstallFile {
        path: units.join(target_name(&topology.name)),
        contents: Contents::Text(target_unit(topology)),
        mode: 0o644,
    });
    files.push(InstallFile {
        path: prefix.join("lib/sysusers.d/softjig.conf"),
        contents: Contents::Text(format!(
            "# The user of the softjig cell services.\nu {USER} - \"softjig cell services\"\n"
        )),
        mode: 0o644,
    });
    Ok(Plan {
        prefix: prefix.to_path_buf(),
        topology: topology.name.clone(),
        files,
    })
}

/// The plan as text, for `--dry-run`.
pub fn describe(plan: &Plan) -> String {
    let mut out = String::new();
    for f in &plan.files {
        match &f.contents {
            Contents::Copy(src) => {
                let _ = writeln!(out, "copy  {} <- {}", f.path.display(), src.display());
            }
            Contents::Text(text) => {
                let _ = writeln!(out, "write {}", f.path.display());
                for line in text.lines() {
                    let _ = writeln!(out, "    | {line}");
                }
            }
        }
    }
    let _ = writeln!(out, "write {}", manifest_path(&plan.prefix).display());
    out
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> InstallError + '_ {
    move |source| InstallError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Creates `dir` and its missing parents, recording each one created.
fn create_dirs(dir: &Path, created: &mut Vec<PathBuf>) -> Result<(), InstallError> {
    let mut missing = Vec::new();
    let mut d = dir;
    while !d.exists() {
        missing.push(d.to_path_buf());
        match d.parent() {
            Some(p) => d = p,
            None => break,
        }
    }
    for m in missing.into_iter().rev() {
        std::fs::create_dir(&m).map_err(io_err(&m))?;
        created.push(m);
    }
    Ok(())
}

/// Writes the plan and records it in the prefix's manifest.
pub fn apply(plan: &Plan) -> Result<PathBuf, InstallError> {
    use std::os::unix::fs::PermissionsExt;
    let manifest_file = manifest_path(&plan.prefix);
    let mut manifest = Manifest::read(&manifest_file).unwrap_or_default();
    let mut created = Vec::new();
    for f in &plan.files {
        if let Some(parent) = f.path.parent() {
            create_dirs(parent, &mut created)?;
        }
        match &f.contents {
            Contents::Copy(src) => std::fs::copy(src, &f.path).map(|_| ()),
            Contents::Text(text) => std::fs::write(&f.path, text),
        }
        .map_err(io_err(&f.path))?;
        std::fs::set_permissions(&f.path, std::fs::Permissions::from_mode(f.mode))
            .map_err(io_err(&f.path))?;
        manifest
            .files
            .entry(f.path.clone())
            .or_default()
            .insert(plan.topology.clone());
    }
    if let Some(parent) = manifest_file.parent() {
        create_dirs(parent, &mut created)?;
    }
    manifest.dirs.extend(created);
    manifest.write(&manifest_file)?;
    Ok(manifest_file)
}

/// Removes what install wrote for `topology` under `prefix`: its files no other topology owns,
/// then the folders install created that are now empty (deepest first), then the manifest once
/// nothing is left.
pub fn uninstall(prefix: &Path, topology: &str) -> Result<Vec<PathBuf>, InstallError> {
    let manifest_file = manifest_path(prefix);
    let mut manifest = Manifest::read(&manifest_file)
        .filter(|m| m.files.values().any(|owners| owners.contains(topology)))
        .ok_or_else(|| InstallError::NoManifest(prefix.to_path_buf(), topology.to_string()))?;
    let mut removed = Vec::new();
    let mut gone = Vec::new();
    for (file, owners) in manifest.files.iter_mut() {
        if owners.remove(topology) && owners.is_empty() {
            match std::fs::remove_file(file) {
                Ok(()) => removed.push(file.clone()),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => {
                    return Err(InstallError::Io {
                        path: file.clone(),
                        source,
                    });
                }
            }
            gone.push(file.clone());
        }
    }
    for f in gone {
        manifest.files.remove(&f);
    }
    if manifest.files.is_empty() {
        std::fs::remove_file(&manifest_file).map_err(io_err(&manifest_file))?;
        removed.push(manifest_file.clone());
    }
    let mut dirs: Vec<PathBuf> = manifest.dirs.iter().cloned().collect();
    dirs.sort_by_key(|d| std::cmp::Reverse(d.components().count()));
    for d in dirs {
        // Only folders install made, and only when nothing else lives in them now.
        if std::fs::remove_dir(&d).is_ok() {
            manifest.dirs.remove(&d);
            removed.push(d);
        }
    }
    if !manifest.files.is_empty() {
        manifest.write(&manifest_file)?;
    }
    Ok(removed)
}
