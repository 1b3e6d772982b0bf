//! Deployment: the generated systemd units verify, install + uninstall leave a prefix as it
//! was, bad real-time settings are rejected with their field, and a service started with
//! SCHED_FIFO reports the policy the OS gives it.

use iceoryx2::prelude::*;
use softjig_shared::config::Topology;
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::topics::{StatusReports, StatusRequests};
use softjig_shared::*;
use softjig_tests::{
    InstanceGuard, TempDir, bin_dir, spawn_service, unique_instance, workspace_root,
};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use xtask::install;

fn topology(name: &str) -> Topology {
    Topology::load(&workspace_root().join(format!("config/topologies/{name}.toml")))
        .expect("topology")
}

/// Every path under `root`, relative, with a trailing `/` for folders.
fn tree(root: &Path) -> BTreeSet<String> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeSet<String>) {
        for e in std::fs::read_dir(dir).expect("read dir").flatten() {
            let p = e.path();
            let rel = p
                .strip_prefix(root)
                .expect("under root")
                .display()
                .to_string();
            if p.is_dir() {
                out.insert(format!("{rel}/"));
                walk(root, &p, out);
            } else {
                out.insert(rel);
            }
        }
    }
    let mut out = BTreeSet::new();
    walk(root, root, &mut out);
    out
}

#[test]
fn install_then_uninstall_leaves_the_prefix_as_it_was_and_the_units_verify() {
    let prefix = TempDir::new("prefix");
    // Something the user already had: install must not touch or remove it.
    prefix.write("etc/hosts.d/keep.conf", "mine\n");
    std::fs::create_dir_all(prefix.path().join("bin")).expect("bin");
    let before = tree(prefix.path());

    for name in ["sim", "cell"] {
        let t = topology(name);
        let plan = install::plan(
            &t,
            prefix.path(),
            &bin_dir(),
            &workspace_root().join("config"),
            true,
        )
        .expect("plan");
        install::apply(&plan).expect("install");
        let units_dir = prefix.path().join("lib/systemd/system");
        let units: Vec<PathBuf> = t
            .processes
            .iter()
            .map(|p| units_dir.join(format!("softjig-{name}-{}.service", p.name)))
            .chain([units_dir.join(format!("softjig-{name}.target"))])
            .collect();
        for u in &units {
            assert!(u.is_file(), "{} missing", u.display());
        }
        let trajgen =
            std::fs::read_to_string(units_dir.join(format!("softjig-{name}-trajgen.service")))
                .expect("unit");
        assert!(
            trajgen.contains("LimitRTPRIO=80") && trajgen.contains("LimitMEMLOCK=infinity"),
            "{trajgen}"
        );
        assert!(
            trajgen.contains("User=softjig")
                && trajgen.contains(&format!("SOFTJIG_INSTANCE={name}"))
        );
        let target = std::fs::read_to_string(units_dir.join(format!("softjig-{name}.target")))
            .expect("target");
        assert!(
            target.contains("BindsTo=") && target.contains("supervisor.service"),
            "{target}"
        );
        let supervisor =
            std::fs::read_to_string(units_dir.join(format!("softjig-{name}-supervisor.service")))
                .expect("unit");
        assert!(
            supervisor.contains("After=") && supervisor.contains("Requires="),
            "{supervisor}"
        );

        let out = Command::new("systemd-analyze")
            .arg("verify")
            .args(&units)
            .env("SYSTEMD_UNIT_PATH", format!("{}:", units_dir.display()))
            .output()
            .expect("run systemd-analyze (package systemd)");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let ours: Vec<&str> = stderr.lines().filter(|l| l.contains("softjig")).collect();
        assert!(
            out.status.success() && ours.is_empty(),
            "systemd-analyze verify: {stderr}"
        );
    }
    install::uninstall(prefix.path(), "sim").expect("uninstall sim");
    // The binaries and the config tree are shared: the cell topology still has them.
    for p in [
        "bin/vacuum",
        "etc/softjig/cell.toml",
        "lib/systemd/system/softjig-cell.target",
    ] {
        assert!(
            prefix.path().join(p).is_file(),
            "uninstalling sim removed the cell's {p}"
        );
    }
    assert!(
        !prefix.path().join("bin/simcell").exists(),
        "sim's own binary stays behind"
    );
    install::uninstall(prefix.path(), "cell").expect("uninstall cell");
    assert_eq!(
        tree(prefix.path()),
        before,
        "uninstall left the prefix different"
    );
    assert!(
        install::uninstall(prefix.path(), "sim").is_err(),
        "nothing left to uninstall"
    );
}

/// A host of a topology over several gets its own processes' units, its link's naming the host.
#[test]
fn a_host_of_a_two_host_topology_installs_its_share_with_its_link() {
    let prefix = TempDir::new("prefix2");
    let t = topology("sim-two-hosts").on_host("lab").expect("host lab");
    let plan = install::plan(
        &t,
        prefix.path(),
        &bin_dir(),
        &workspace_root().join("config"),
        false,
    )
    .expect("plan");
    let text = install::describe(&plan);
    for p in ["planner", "grader", "link"] {
        assert!(
            text.contains(&format!("softjig-sim-two-hosts-{p}.service")),
            "{text}"
        );
    }
    assert!(
        !text.contains("softjig-sim-two-hosts-supervisor.service"),
        "{text}"
    );
    let link = plan
        .files
        .iter()
        .find(|f| f.path.ends_with("softjig-sim-two-hosts-link.service"))
        .expect("the link's unit");
    let install::Contents::Text(unit) = &link.contents else {
        panic!("a unit is generated text")
    };
    assert!(unit.contains("Environment=SOFTJIG_HOST=lab"), "{unit}");
}

#[test]
fn bad_realtime_settings_are_rejected_with_their_field() {
    let dir = TempDir::new("rtbad");
    let base = "name = \"t\"\ninstance = \"t\"\ncell_config = \"c.toml\"\nparts_dir = \"p\"\n[[process]]\nname = \"trajgen\"\n";
    for (rt, field) in [
        (
            "realtime = { policy = \"fifo\", priority = 0 }",
            "process[0].realtime.priority",
        ),
        (
            "realtime = { policy = \"fifo\", priority = 120 }",
            "process[0].realtime.priority",
        ),
        (
            "realtime = { policy = \"other\", priority = 5 }",
            "process[0].realtime.priority",
        ),
        (
            "realtime = { policy = \"fifo\", priority = 80, cpus = [4096] }",
            "process[0].realtime.cpus[0]",
        ),
        (
            "realtime = { policy = \"fifo\", priority = 80, cpus = [0, 0] }",
            "process[0].realtime.cpus[1]",
        ),
        (
            "realtime = { policy = \"deadline\", priority = 80 }",
            "process[0].realtime.policy",
        ),
        (
            "realtime = { policy = \"fifo\", priority = 80, keep_awake = true }",
            "process[0].realtime.keep_awake",
        ),
    ] {
        let path = dir.write("t.toml", &format!("{base}{rt}\n"));
        let err = Topology::load(&path).expect_err(rt);
        assert_eq!(err.field(), field, "{rt}: {err}");
    }
}

/// Asks `service` for its status; returns the detail line.
fn status_detail(
    node: &iceoryx2::node::Node<Ipc>,
    service: ServiceId,
    accept: impl Fn(&str) -> bool,
) -> String {
    let requests = Pub::<StatusRequests>::open(node).expect("requests");
    let reports = Sub::<StatusReports>::open(node).expect("reports");
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("waitset");
    let _g = waitset
        .attach_notification(reports.listener())
        .expect("attach");
    let start = Instant::now();
    let mut last = String::new();
    let mut id = 0;
    while start.elapsed() < Duration::from_secs(20) {
        id += 1;
        requests
            .send(StatusRequest {
                request_id: id,
                stamp_ns: time::monotonic_ns(),
                from: ServiceId::Launcher,
            })
            .expect("ask");
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(200),
            )
            .expect("wait");
        reports.clear_events();
        while let Some(r) = reports.take().expect("receive") {
            if r.service == service {
                last = r.detail.as_str().to_string();
                if accept(&last) {
                    return last;
                }
            }
        }
    }
    panic!("no matching status from {service}; last detail: {last:?}");
}

/// Whether this process may run a thread with SCHED_FIFO at `priority` and lock its memory, as
/// the topology asks: tried on a scratch thread (and undone), not guessed from the uid (root in
/// a default container has no CAP_SYS_NICE; a user with RLIMIT_RTPRIO may have it).
fn fifo_allowed(priority: i32) -> bool {
    std::thread::spawn(move || {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: this scratch thread changes only its own policy, and ends right after; the
        // memory lock is undone at once.
        unsafe {
            let fifo =
                libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0;
            let locked = libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0;
            if locked {
                libc::munlockall();
            }
            fifo && locked
        }
    })
    .join()
    .expect("scratch thread")
}

#[test]
fn a_service_started_with_sched_fifo_reports_the_policy_read_back_from_the_os() {
    let dir = TempDir::new("rtfifo");
    let sim = std::fs::read_to_string(workspace_root().join("config/topologies/sim.toml"))
        .expect("sim.toml");
    let root = workspace_root();
    let text = sim
        .replace(
            "cell_config = \"../cell.toml\"",
            &format!(
                "cell_config = \"{}\"",
                root.join("config/cell.toml").display()
            ),
        )
        .replace(
            "parts_dir = \"../parts\"",
            &format!("parts_dir = \"{}\"", root.join("config/parts").display()),
        )
        .replace(
            "priority = 80, cpus = [1], lock_memory = true, fallback = true, keep_awake = true",
            "priority = 10, cpus = [0], lock_memory = true, fallback = false, keep_awake = true",
        );
    let topo = dir.write("sim.toml", &text);
    Topology::load(&topo).expect("valid topology");
    let instance = unique_instance("rt");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Launcher, false).expect("node");
    let mut trajgen = spawn_service("trajgen", &topo, &instance, &[]);
    if fifo_allowed(10) {
        let detail = status_detail(&node, ServiceId::Trajgen, |d| d.contains("control thread"));
        assert!(detail.contains("SCHED_FIFO/10"), "{detail}");
        // CPU 0 kept awake: the PM QoS request, or why not, and the cpuidle driver or the
        // idle-priority thread that stands in for it.
        assert!(detail.contains("SCHED_FIFO/10; kept awake ("), "{detail}");
        assert!(
            detail.contains("CPU 0 polled)") || detail.contains("cpuidle "),
            "{detail}"
        );
        // SAFETY: signalling the child we started.
        unsafe { libc::kill(trajgen.0.id() as i32, libc::SIGINT) };
        assert!(trajgen.0.wait().expect("exit").success());
    } else {
        // Without privilege and no fallback allowed, the service must refuse to run.
        let status = trajgen.0.wait().expect("exit");
        assert!(
            !status.success(),
            "trajgen ran without its real-time settings"
        );
    }
    drop(node);
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}
