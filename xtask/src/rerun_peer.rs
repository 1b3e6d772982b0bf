//! The rerun process a run can stream to: a headless recorder (`cargo xtask sim --record
//! PATH.rrd`: `rerun --save PATH.rrd`) or a viewer (`--viewer`). The `rerun` CLI is the one of
//! PyPI's `rerun-sdk` 0.36.3 (the version the services log with): `$RERUN_BIN`, else
//! `target/venv/bin/rerun` (which `cargo xtask test` installs), else `rerun` on the PATH. It
//! listens on loopback only, on a port the OS picks, and runs in its own process group; the
//! launcher stops it when the run ends (a recorder) or when Ctrl-C is pressed (a viewer).

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A running `rerun` process.
#[derive(Debug)]
pub struct RerunPeer {
    child: Child,
    /// Where the processes connect (`host:port`).
    pub addr: String,
    /// The recording file, for a recorder.
    pub save: Option<PathBuf>,
}

/// The streamed recording has no footer (the recorder is stopped, not finished), so it is
/// written beside the final file and turned into a complete one by `rerun rrd merge`.
fn partial(path: &Path) -> PathBuf {
    path.with_extension("rrd.part")
}

/// The `rerun` CLI to run.
pub fn cli() -> PathBuf {
    if let Some(p) = std::env::var_os("RERUN_BIN") {
        return PathBuf::from(p);
    }
    let venv = crate::paths::target_dir().join("venv/bin/rerun");
    if venv.exists() {
        venv
    } else {
        PathBuf::from("rerun")
    }
}

impl RerunPeer {
    /// Starts a recorder saving to `save`, or a viewer when `save` is `None`; returns once it
    /// accepts connections (within 30 s).
    pub fn start(save: Option<&Path>) -> Result<Self, String> {
        let port = crate::ports::free_loopback_port()
            .map_err(|e| format!("no free port on loopback: {e}"))?;
        let bin = cli();
        let mut cmd = Command::new(&bin);
        cmd.args(["--bind", "127.0.0.1", "--port", &port.to_string()])
            .env("RERUN_ANALYTICS", "off")
            .stdin(Stdio::null())
            .process_group(0);
        crate::launch::die_with_launcher(&mut cmd);
        if let Some(path) = save {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            }
            cmd.arg("--save").arg(partial(path));
        }
        let mut child = cmd.spawn().map_err(|e| match e.kind() {
            ErrorKind::NotFound => format!(
                "{} not found: install the viewer with `python3 -m venv target/venv && \
                 target/venv/bin/pip install rerun-sdk==0.36.3` (or set RERUN_BIN)",
                bin.display()
            ),
            _ => format!("{}: {e}", bin.display()),
        })?;
        let addr: SocketAddr = ([127, 0, 0, 1], port).into();
        let start = Instant::now();
        while TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_err() {
            if let Ok(Some(status)) = child.try_wait() {
                return Err(format!("{} exited at start: {status}", bin.display()));
            }
            if start.elapsed() > Duration::from_secs(30) {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!(
                    "{} did not listen on {addr} within 30 s",
                    bin.display()
                ));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(Self {
            child,
            addr: addr.to_string(),
            save: save.map(Path::to_path_buf),
        })
    }

    /// Waits for the process to end by itself (a viewer the user closes), or stops it once
    /// `stop_asked` says so (Ctrl-C).
    pub fn wait(mut self, stop_asked: impl Fn() -> bool) -> Result<(), String> {
        loop {
            if self.child.try_wait().map_err(|e| e.to_string())?.is_some() {
                return Ok(());
            }
            if stop_asked() {
                return self.signal_and_reap();
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Stops it (SIGINT, then SIGKILL after 10 s) once every process has flushed; a recorder's
    /// stream is then merged into the final `.rrd` (compacted, with its footer: `rerun rrd
    /// verify` passes).
    pub fn stop(mut self) -> Result<(), String> {
        self.signal_and_reap()?;
        let Some(path) = &self.save else {
            return Ok(());
        };
        let part = partial(path);
        let out = Command::new(cli())
            .args(["rrd", "merge"])
            .arg(&part)
            .arg("-o")
            .arg(path)
            .env("RERUN_ANALYTICS", "off")
            .stdin(Stdio::null())
            .output()
            .map_err(|e| format!("rerun rrd merge: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "rerun rrd merge {}: {}",
                part.display(),
                String::from_utf8_lossy(&out.stderr)
            ));
        }
        std::fs::remove_file(&part).map_err(|e| format!("{}: {e}", part.display()))
    }

    fn signal_and_reap(&mut self) -> Result<(), String> {
        let pid = self.child.id() as i32;
        // SAFETY: signalling our own child's process group.
        unsafe { libc::kill(-pid, libc::SIGINT) };
        let start = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) => return Ok(()),
                Ok(None) if start.elapsed() > Duration::from_secs(10) => {
                    // SAFETY: as above.
                    unsafe { libc::kill(-pid, libc::SIGKILL) };
                    let _ = self.child.wait();
                    return Err("rerun did not stop within 10 s of SIGINT; killed".into());
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(20)),
                Err(e) => return Err(e.to_string()),
            }
        }
    }
}
