//! `config/topologies/*.toml`: which processes make up a cell, and how the launcher runs them.
//! The topology file is the single source of what runs (`cargo xtask sim|cell`, and later the
//! systemd units).

use super::{CellConfig, Check, ConfigError, load_toml};
use crate::ServiceId;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What the launcher does when a process exits on its own.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "policy", rename_all = "kebab-case", deny_unknown_fields)]
pub enum RestartPolicy {
    /// Never restart.
    #[default]
    Never,
    /// Restart after a non-zero exit or a signal, up to `max_restarts` times, waiting
    /// `backoff_ms` before the first restart and doubling it for each further one.
    OnFailure {
        /// Restarts allowed over the run.
        max_restarts: u32,
        /// Wait before the first restart, ms.
        backoff_ms: u64,
    },
}

/// A scheduling policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SchedPolicy {
    /// The normal time-sharing scheduler (SCHED_OTHER).
    #[default]
    Other,
    /// Real-time first-in-first-out (SCHED_FIFO): for the 1 kHz loop.
    Fifo,
    /// Real-time round-robin (SCHED_RR).
    Rr,
}

/// Real-time settings of a process, applied by the service itself at start (to its real-time
/// thread: trajgen's control loop; the main thread elsewhere), so the foreground launcher and
/// systemd get the same behaviour.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// Scheduling policy.
    pub policy: SchedPolicy,
    /// Priority: 1..=99 for `fifo` and `rr`, 0 for `other`.
    pub priority: u8,
    /// CPUs the real-time thread may run on (empty: any).
    pub cpus: Vec<usize>,
    /// Lock all current and future memory (mlockall) and pre-fault the thread's stack.
    pub lock_memory: bool,
    /// When the OS refuses (no privilege, rlimit), run on without the setting and say so;
    /// otherwise the service fails to start.
    pub fallback: bool,
    /// Keep `cpus` from idling while the process runs, so that the thread's timer wakes it at
    /// once: the kernel's PM QoS CPU latency held at 0 µs (`/dev/cpu_dma_latency`, as
    /// cyclictest does: no deep C-state where a cpuidle driver exists) and, where the kernel
    /// has none (a VM, whose idle is a halt the host can take milliseconds to come back from),
    /// an idle-priority thread spinning on each of `cpus` (it runs only when nothing else
    /// wants the CPU, which then shows 100 % busy). Needs `cpus`; best effort.
    pub keep_awake: bool,
}

/// One process of the topology.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// The process, by service name (`planner`, `trajgen`, `vacuum`, `grader`, `supervisor`,
    /// `simcell`); also its binary and its iceoryx2 node name.
    pub name: String,
    /// Extra command-line arguments (the launcher adds `--config`, `--topology`, `--instance`).
    #[serde(default)]
    pub args: Vec<String>,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Processes that must be ready (first heartbeat seen) before this one starts.
    #[serde(default)]
    pub after: Vec<String>,
    /// When a critical process dies, the launcher stops the whole topology and fails.
    #[serde(default = "yes")]
    pub critical: bool,
    /// When this process exits with status 0, the run is over: the launcher stops the others.
    #[serde(default)]
    pub ends_run: bool,
    /// What to do when it exits on its own.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Real-time settings (default: none).
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// The host it runs on (1 to 32 of a-z, 0-9, '_', '-'); none: the one host of a
    /// single-host topology. In a topology over several hosts every process names its host,
    /// and `cargo xtask cell --host NAME` starts that host's processes.
    #[serde(default)]
    pub host: Option<String>,
}

/// `[link]`: what crosses between the hosts of a topology over several, and how. Each host
/// runs one `link` process (iceoryx2's zenoh tunnel), which listens on its host's endpoint and
/// connects to the others'.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// The topics (their iceoryx2 service names, `softjig/plan`) that cross between hosts; an
    /// allow-list: a topic whose producer and consumer run on different hosts must be in it,
    /// and one the topic table keeps on one host may not.
    pub topics: Vec<String>,
    /// Each host's zenoh endpoint, `tcp/ADDRESS:PORT` (loopback only: no authentication) or
    /// `tls/ADDRESS:PORT` (mutual TLS, with `[link.tls]`); its link listens there.
    pub endpoints: BTreeMap<String, String>,
    /// The certificates of mutual TLS; needed by a `tls/` endpoint.
    pub tls: Option<LinkTls>,
}

/// `[link.tls]`: mutual TLS between the hosts' links, PEM files, relative to the topology
/// file; `{host}` in a path stands for the host the link runs on. A peer whose certificate the
/// CA did not sign, or whose subject alternative name is not its endpoint's address, is
/// refused; one whose common name is not its host's name gets nothing through (zenoh's access
/// control).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkTls {
    /// The certificate authority that signs every host's certificate.
    pub ca: PathBuf,
    /// This host's certificate chain (its subject alternative name: its endpoint's address;
    /// its common name: the host's name).
    pub certificate: PathBuf,
    /// This host's private key.
    pub private_key: PathBuf,
}

impl LinkTls {
    /// `path` for `host` (`{host}` replaced), relative to `dir` (the topology file's).
    pub fn path_for(dir: &Path, path: &Path, host: &str) -> PathBuf {
        dir.join(path.to_string_lossy().replace("{host}", host))
    }
}

/// A link endpoint, split: `("tcp" | "tls", address, port)`; an error says what is wrong.
pub fn parse_endpoint(text: &str) -> Result<(&str, &str, u16), String> {
    let (proto, rest) = text
        .split_once('/')
        .ok_or("must be PROTOCOL/ADDRESS:PORT (tcp/127.0.0.1:7447, tls/10.0.0.2:7447)")?;
    if proto != "tcp" && proto != "tls" {
        return Err(format!("protocol {proto:?}: use tcp or tls"));
    }
    let (addr, port) = rest
        .rsplit_once(':')
        .ok_or("must end in :PORT (tcp/127.0.0.1:7447)")?;
    let port: u16 = port
        .parse()
        .ok()
        .filter(|p| *p > 0)
        .ok_or_else(|| format!("port {port:?}: must be 1 to 65535"))?;
    let bare = addr.trim_start_matches('[').trim_end_matches(']');
    if bare.is_empty() || !(bare.parse::<std::net::IpAddr>().is_ok() || valid_dns_name(bare)) {
        return Err(format!("address {addr:?}: an IP address or a host name"));
    }
    Ok((proto, addr, port))
}

fn valid_dns_name(name: &str) -> bool {
    name.len() <= 253
        && name.split('.').all(|l| {
            (1..=63).contains(&l.len())
                && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
                && !l.starts_with('-')
        })
}

/// Whether an endpoint's address is this machine's loopback (`localhost`, 127.0.0.0/8, `::1`).
pub fn is_loopback(addr: &str) -> bool {
    let bare = addr.trim_start_matches('[').trim_end_matches(']');
    bare == "localhost"
        || bare
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

fn yes() -> bool {
    true
}

/// A topology: a named set of processes that share one iceoryx2 instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topology {
    /// The topology's name (`sim`, `cell`).
    pub name: String,
    /// The iceoryx2 isolation key: every shared-memory segment and file of this topology carries
    /// it, so separate topologies (or concurrent test runs, which override it) never see each
    /// other. 1 to 24 characters of a-z, 0-9 and '_'.
    pub instance: String,
    /// The cell config, relative to this file.
    pub cell_config: PathBuf,
    /// The part catalog folder, relative to this file.
    pub parts_dir: PathBuf,
    /// How long a process may take to send its first heartbeat, ms.
    #[serde(default = "default_ready_timeout_ms")]
    pub ready_timeout_ms: u64,
    /// How long the launcher waits after SIGINT/SIGTERM before it escalates (SIGTERM, SIGKILL), ms.
    #[serde(default = "default_stop_timeout_ms")]
    pub stop_timeout_ms: u64,
    /// Cell-config values this topology runs with instead of the cell file's, as `[section]`
    /// tables of keys (`[cell_overrides.supervisor]`, `max_overrun_fraction = 0.6`); each must
    /// be a field of the cell config and is validated with it.
    #[serde(default)]
    pub cell_overrides: toml::Table,
    /// What crosses between hosts (a topology over several hosts only).
    #[serde(default)]
    pub link: Option<LinkConfig>,
    /// The processes, in start order.
    #[serde(rename = "process")]
    pub processes: Vec<ProcessConfig>,
    /// The file it was loaded from (not a TOML field).
    #[serde(skip)]
    pub file: PathBuf,
}

fn default_ready_timeout_ms() -> u64 {
    20_000
}

fn default_stop_timeout_ms() -> u64 {
    5_000
}

/// The number of CPUs online on this machine.
pub fn online_cpus() -> usize {
    // SAFETY: sysconf has no memory effects.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 { n as usize } else { 1 }
}

/// Checks an iceoryx2 instance name (it becomes part of file names in /dev/shm).
pub fn valid_instance(name: &str) -> bool {
    (1..=24).contains(&name.len())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

impl Topology {
    /// Loads and validates a topology file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let mut t: Topology = load_toml(path)?;
        t.file = path.to_path_buf();
        t.validate()?;
        Ok(t)
    }

    /// The cell config this topology runs with: the file at `path` (default: its
    /// `cell_config`) with its `cell_overrides` applied, validated. An error in the file names
    /// the file; an error an override brings names this topology and the override.
    pub fn load_cell(&self, path: Option<&Path>) -> Result<CellConfig, ConfigError> {
        let path = self.cell_path(path);
        let cell = CellConfig::load(&path)?;
        if self.cell_overrides.is_empty() {
            return Ok(cell);
        }
        let invalid = |field: String, value: String, reason: String| ConfigError::Invalid {
            file: self.file.clone(),
            field: format!("cell_overrides.{field}"),
            value,
            reason,
        };
        let mut merged = toml::Table::try_from(&cell)
            .map_err(|e| invalid(String::new(), String::new(), e.to_string()))?;
        for (section, keys) in &self.cell_overrides {
            let (Some(toml::Value::Table(into)), toml::Value::Table(keys)) =
                (merged.get_mut(section), keys)
            else {
                return Err(invalid(
                    section.clone(),
                    self.cell_overrides[section].to_string(),
                    "must be a table named after a section of the cell config".into(),
                ));
            };
            for (key, value) in keys {
                if !into.contains_key(key) {
                    return Err(invalid(
                        format!("{section}.{key}"),
                        value.to_string(),
                        "is not a field of the cell config".into(),
                    ));
                }
                into.insert(key.clone(), value.clone());
            }
        }
        let mut cell: CellConfig = serde_path_to_error::deserialize(toml::Value::Table(merged))
            .map_err(|e| ConfigError::Parse {
                file: self.file.clone(),
                line: None,
                field: format!("cell_overrides.{}", e.path()),
                message: e.inner().message().trim().to_string(),
            })?;
        // The file alone was valid: what fails now is an override's doing.
        cell.validate(&self.file).map_err(|e| match e {
            ConfigError::Invalid {
                field,
                value,
                reason,
                ..
            } => invalid(field, value, reason),
            e => e,
        })?;
        cell.load_calibration(&path)?;
        Ok(cell)
    }

    /// The cell config's path, resolved against this file's folder.
    pub fn cell_config_path(&self) -> PathBuf {
        self.resolve(&self.cell_config)
    }

    /// The cell config file a process of this topology runs with: `path` (a `--config`
    /// override) or the topology's own. What [`load_cell`](Self::load_cell) reads, and what a
    /// relative `[calibration] file` is resolved against.
    pub fn cell_path(&self, path: Option<&Path>) -> PathBuf {
        path.map_or_else(|| self.cell_config_path(), Path::to_path_buf)
    }

    /// The part catalog's folder, resolved against this file's folder.
    pub fn parts_dir_path(&self) -> PathBuf {
        self.resolve(&self.parts_dir)
    }

    fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.file.parent().unwrap_or(Path::new(".")).join(p)
        }
    }

    /// The process named `name`.
    pub fn process(&self, name: &str) -> Option<&ProcessConfig> {
        self.processes.iter().find(|p| p.name == name)
    }

    /// The process named `name`, to adjust a loaded topology (tests, overrides).
    pub fn process_mut(&mut self, name: &str) -> Option<&mut ProcessConfig> {
        self.processes.iter_mut().find(|p| p.name == name)
    }

    /// The hosts its processes name, in order of first appearance (empty: one host).
    pub fn hosts(&self) -> Vec<&str> {
        let mut hosts: Vec<&str> = Vec::new();
        for h in self.processes.iter().filter_map(|p| p.host.as_deref()) {
            if !hosts.contains(&h) {
                hosts.push(h);
            }
        }
        hosts
    }

    /// This topology's processes on `host` only (`cargo xtask cell --host`); an error lists
    /// the hosts when it names none of them.
    pub fn on_host(&self, host: &str) -> Result<Topology, String> {
        let hosts = self.hosts();
        if !hosts.contains(&host) {
            return Err(if hosts.is_empty() {
                format!(
                    "--host {host}: topology {} ({}) names no hosts: every process runs on this one",
                    self.name,
                    self.file.display()
                )
            } else {
                format!(
                    "--host {host}: topology {} ({}) has no process on it; its hosts: {}",
                    self.name,
                    self.file.display(),
                    hosts.join(", ")
                )
            });
        }
        let mut t = self.clone();
        t.processes.retain(|p| p.host.as_deref() == Some(host));
        Ok(t)
    }

    /// The services of this topology.
    pub fn services(&self) -> Vec<ServiceId> {
        self.processes
            .iter()
            .filter_map(|p| ServiceId::from_name(&p.name))
            .collect()
    }

    /// Checks names, order and policies; errors name the field as `process[i].field`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = Check::new(&self.file);
        c.that(
            !self.name.is_empty(),
            "name",
            "\"\"",
            "must name the topology",
        )?;
        c.that(
            valid_instance(&self.instance),
            "instance",
            format!("{:?}", self.instance),
            "must be 1 to 24 characters of a-z, 0-9 and '_'",
        )?;
        c.that(
            self.ready_timeout_ms > 0,
            "ready_timeout_ms",
            self.ready_timeout_ms,
            "must be above 0",
        )?;
        c.that(
            !self.processes.is_empty(),
            "process",
            "[]",
            "a topology needs at least one [[process]]",
        )?;
        let mut ends_run = 0;
        for (i, p) in self.processes.iter().enumerate() {
            let field = |f: &str| format!("process[{i}].{f}");
            let known = ServiceId::from_name(&p.name).filter(|s| *s != ServiceId::Launcher);
            c.that(
                known.is_some(),
                &field("name"),
                format!("{:?}", p.name),
                "must be one of planner, trajgen, vacuum, grader, supervisor, simcell, robot, camera, recorder, link",
            )?;
            c.that(
                !self.processes[..i]
                    .iter()
                    .any(|q| q.name == p.name && q.host == p.host),
                &field("name"),
                format!("{:?}", p.name),
                "appears twice in this topology (on one host)",
            )?;
            for (k, dep) in p.after.iter().enumerate() {
                c.that(
                    self.processes[..i].iter().any(|q| &q.name == dep),
                    &format!("process[{i}].after[{k}]"),
                    format!("{dep:?}"),
                    "must name a process listed before this one (processes start in file order)",
                )?;
            }
            for key in p.env.keys() {
                c.that(
                    !key.is_empty() && !key.contains('=') && !key.contains('\0'),
                    &field("env"),
                    format!("{key:?}"),
                    "is not a valid environment variable name",
                )?;
            }
            if let RestartPolicy::OnFailure { max_restarts, .. } = p.restart {
                c.that(
                    max_restarts > 0,
                    &field("restart.max_restarts"),
                    max_restarts,
                    "must be at least 1 (use policy = \"never\" for none)",
                )?;
            }
            if p.ends_run {
                ends_run += 1;
            }
            let rt = &p.realtime;
            let (lo, hi) = match rt.policy {
                SchedPolicy::Other => (0, 0),
                SchedPolicy::Fifo | SchedPolicy::Rr => (1, 99),
            };
            c.that(
                (lo..=hi).contains(&rt.priority),
                &field("realtime.priority"),
                rt.priority,
                if rt.policy == SchedPolicy::Other {
                    "must be 0 with policy \"other\""
                } else {
                    "must be in 1..=99 for a real-time policy"
                },
            )?;
            let online = online_cpus();
            for (k, cpu) in rt.cpus.iter().enumerate() {
                c.that(
                    *cpu < online,
                    &format!("process[{i}].realtime.cpus[{k}]"),
                    cpu,
                    &format!(
                        "no such CPU: this machine has CPUs 0..={}",
                        online.saturating_sub(1)
                    ),
                )?;
                c.that(
                    !rt.cpus[..k].contains(cpu),
                    &format!("process[{i}].realtime.cpus[{k}]"),
                    cpu,
                    "is listed twice",
                )?;
            }
            c.that(
                !rt.keep_awake || !rt.cpus.is_empty(),
                &field("realtime.keep_awake"),
                rt.keep_awake,
                "needs the CPUs to keep awake in realtime.cpus",
            )?;
        }
        c.that(
            ends_run <= 1,
            "process",
            ends_run,
            "at most one process may have ends_run = true",
        )?;
        self.validate_hosts(&c)
    }

    /// The link's processes and endpoints: one `link` process on each host of a `[link]` (none
    /// without one), an endpoint for each host and none for a host the topology lacks, and
    /// plain TCP only on loopback.
    fn validate_link(&self, c: &Check, hosts: &[&str]) -> Result<(), ConfigError> {
        let link = ServiceId::Link.name();
        for (i, p) in self.processes.iter().enumerate() {
            if p.name != link {
                continue;
            }
            let field = format!("process[{i}].name");
            c.that(
                self.link.is_some(),
                &field,
                "\"link\"",
                "a link process needs a [link] (the topics that cross, the hosts' endpoints)",
            )?;
            let twin = self.processes[..i]
                .iter()
                .any(|q| q.name == link && q.host == p.host);
            c.that(
                !twin,
                &field,
                "\"link\"",
                &format!(
                    "host {:?} runs two link processes: one per host",
                    p.host.as_deref().unwrap_or_default()
                ),
            )?;
        }
        let Some(l) = &self.link else {
            return Ok(());
        };
        for h in hosts {
            c.that(
                self.processes
                    .iter()
                    .any(|p| p.name == link && p.host.as_deref() == Some(*h)),
                "process",
                format!("{h:?}"),
                &format!(
                    "host {h:?} runs no link process: add [[process]] name = \"link\", host = \"{h}\""
                ),
            )?;
            c.that(
                l.endpoints.contains_key(*h),
                &format!("link.endpoints.{h}"),
                "none",
                "every host of the link needs its endpoint (tcp/ADDRESS:PORT or tls/ADDRESS:PORT)",
            )?;
        }
        for (h, e) in &l.endpoints {
            let field = format!("link.endpoints.{h}");
            c.that(
                hosts.contains(&h.as_str()),
                &field,
                format!("{e:?}"),
                &format!(
                    "no process runs on host {h:?}; its hosts: {}",
                    hosts.join(", ")
                ),
            )?;
            let (proto, addr, _) = match parse_endpoint(e) {
                Ok(parts) => parts,
                Err(why) => return c.that(false, &field, format!("{e:?}"), &why),
            };
            c.that(
                proto == "tls" || is_loopback(addr),
                &field,
                format!("{e:?}"),
                "plain tcp beyond loopback would carry the cell's commands to anyone on the \
                 network: use tls/ADDRESS:PORT with [link.tls]",
            )?;
            c.that(
                proto == "tcp" || l.tls.is_some(),
                &field,
                format!("{e:?}"),
                "a tls endpoint needs [link.tls] (ca, certificate, private_key)",
            )?;
        }
        // The certificate files are the link's to check, on its own host: a host holds its own
        // key, not the others'.
        Ok(())
    }

    /// Hosts and the link: every process names its host or none does; `after` stays on a
    /// host (a launcher waits for its own host's processes); the link's topics exist and may
    /// cross; every topic whose ends run on different hosts is in the link.
    fn validate_hosts(&self, c: &Check) -> Result<(), ConfigError> {
        let hosts = self.hosts();
        let named = self.processes.iter().find(|p| p.host.is_some());
        for (i, p) in self.processes.iter().enumerate() {
            let field = format!("process[{i}].host");
            match (&p.host, named) {
                (Some(h), _) => c.that(
                    (1..=32).contains(&h.len())
                        && h.chars().all(|ch| {
                            ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_' || ch == '-'
                        }),
                    &field,
                    format!("{h:?}"),
                    "must be 1 to 32 characters of a-z, 0-9, '_' and '-'",
                )?,
                (None, Some(q)) => c.that(
                    false,
                    &field,
                    "none",
                    &format!(
                        "{} names no host while {} runs on {:?}: in a topology over several \
                         hosts every process names its host",
                        p.name,
                        q.name,
                        q.host.as_deref().unwrap_or_default()
                    ),
                )?,
                (None, None) => {}
            }
            for (k, dep) in p.after.iter().enumerate() {
                // The process of that name on this host, else the first of that name.
                let on = (self.processes.iter())
                    .find(|d| &d.name == dep && d.host == p.host)
                    .or_else(|| self.process(dep))
                    .and_then(|d| d.host.as_deref());
                c.that(
                    on == p.host.as_deref(),
                    &format!("process[{i}].after[{k}]"),
                    format!("{dep:?}"),
                    &format!(
                        "runs on host {:?}, {} on {:?}: a host's launcher waits only for its \
                         own host's processes",
                        on.unwrap_or_default(),
                        p.name,
                        p.host.as_deref().unwrap_or_default()
                    ),
                )?;
            }
        }
        let listed: &[String] = self.link.as_ref().map_or(&[], |l| &l.topics);
        if self.link.is_some() {
            c.that(
                hosts.len() >= 2,
                "link",
                format!("{listed:?}"),
                "a [link] joins hosts: name each process's host, on two or more",
            )?;
        }
        self.validate_link(c, &hosts)?;
        for (k, name) in listed.iter().enumerate() {
            let field = format!("link.topics[{k}]");
            let topic = crate::topics::TOPICS.iter().find(|t| t.name == name);
            c.that(
                topic.is_some(),
                &field,
                format!("{name:?}"),
                "is not a topic of the table (cargo xtask topics lists them)",
            )?;
            if let Some(why) = topic.and_then(|t| t.local_only) {
                c.that(
                    false,
                    &field,
                    format!("{name:?}"),
                    &format!("may not cross hosts: {why}"),
                )?;
            }
            c.that(
                !listed[..k].contains(name),
                &field,
                format!("{name:?}"),
                "is listed twice",
            )?;
        }
        if hosts.len() < 2 {
            return Ok(());
        }
        let host_of = |id: &ServiceId| self.process(id.name()).and_then(|p| p.host.as_deref());
        for t in crate::topics::TOPICS {
            for from in t.producers {
                for to in t.consumers {
                    let (Some(a), Some(b)) = (host_of(from), host_of(to)) else {
                        continue; // not in this topology (or the launcher, on every host)
                    };
                    if a == b || listed.iter().any(|n| n == t.name) {
                        continue;
                    }
                    let route = format!(
                        "{} goes from {} on host {a:?} to {} on host {b:?}",
                        t.name,
                        from.name(),
                        to.name()
                    );
                    let reason = match t.local_only {
                        Some(why) => {
                            format!("{route}, and may not cross hosts: {why}; run them on one host")
                        }
                        None => format!("{route}: list it in [link] topics"),
                    };
                    c.that(false, "link.topics", format!("{listed:?}"), &reason)?;
                }
            }
        }
        Ok(())
    }
}
