//! Two hosts on one machine: `config/topologies/sim-two-hosts.toml` launched twice, host
//! "cell" (the twin, the real-time set, the supervisor) and host "lab" (planner, grader) as two
//! iceoryx2 instances that share nothing but the links' zenoh sessions on loopback. The runs
//! take turns: each is two launchers and nine processes on a two-core machine.

use softjig_shared::config::Topology;
use softjig_shared::runlog::{self, Record};
use softjig_tests::{TempDir, bin_dir, cell_config_with_port, free_port, process_exists};
use softjig_tests::{dump_log_tails, topology_text_with_cell};
use softjig_tests::{unique_instance, wait_for_state, workspace_root};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use xtask::launch::{self, Event, LaunchOptions, Outcome, StopHandle};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The two-host topology rewritten into `dir`: this run's cell config, the repository's parts,
/// and both links on loopback ports that were free.
fn two_hosts(dir: &TempDir, cell: &Path) -> PathBuf {
    let text = topology_text_with_cell("sim-two-hosts.toml", cell)
        .replace("127.0.0.1:7447", &format!("127.0.0.1:{}", free_port()))
        .replace("127.0.0.1:7448", &format!("127.0.0.1:{}", free_port()));
    dir.write("sim-two-hosts.toml", &text)
}

/// One host's launch: what it started, how it ended.
struct Host {
    instance: String,
    pids: BTreeMap<String, u32>,
    outcome: Outcome,
}

/// Launches `host` of `topology` in `instance`, its logs in `dir/<host>/`; `on_event` sees the
/// launcher's events (with the pids started so far).
fn launch_host(
    topology: &Path,
    host: &str,
    instance: &str,
    dir: &Path,
    parts: &str,
    stop: &StopHandle,
    mut on_event: impl FnMut(&Event, &BTreeMap<String, u32>),
) -> Host {
    let t = Topology::load(topology)
        .expect("the two-host topology")
        .on_host(host)
        .expect("the host");
    let logs = dir.join(host);
    std::fs::create_dir_all(&logs).expect("log dir");
    let opts = LaunchOptions {
        bin_dir: bin_dir(),
        instance: Some(instance.to_string()),
        log_dir: Some(logs.clone()),
        env: vec![
            ("SOFTJIG_LOG".into(), "info".into()),
            ("SOFTJIG_PARTS".into(), parts.into()),
            ("SOFTJIG_CYCLES".into(), "1".into()),
            ("SOFTJIG_SEED".into(), "1".into()),
            (
                "SOFTJIG_RUN_DIR".into(),
                logs.join("run").display().to_string(),
            ),
        ],
        cell_config: None,
        rerun: softjig_shared::telemetry::Sink::Off,
    };
    let mut pids = BTreeMap::new();
    let outcome = launch::launch(&t, &opts, stop, &mut |e| {
        if let Event::Started { name, pid } = e {
            pids.insert(name.clone(), *pid);
        }
        on_event(e, &pids);
    })
    .expect("launch");
    Host {
        instance: instance.to_string(),
        pids,
        outcome,
    }
}

/// Nothing of `host` is left: no iceoryx2 file of its instance, no process it started.
fn assert_clean(host: &Host) {
    let left = softjig_shared::ipc::leftovers(&host.instance).expect("scan");
    assert!(left.is_empty(), "{}: left behind {left:?}", host.instance);
    for (name, pid) in &host.pids {
        assert!(
            !process_exists(*pid),
            "{name} (pid {pid}) outlived its launcher"
        );
    }
}

fn dump_logs(dir: &Path) {
    for host in ["cell", "lab"] {
        dump_log_tails(&dir.join(host), 25);
    }
}

/// Runs both hosts: "lab" in a thread (until "cell" is over, then stopped), "cell" here with
/// `on_cell_ready(lab's pids, cell's run dir)` once its processes are up.
fn run_two_hosts(
    tag: &str,
    parts: &str,
    on_cell_ready: impl FnMut(&BTreeMap<String, u32>, &Path),
) -> (Host, Host, Vec<Record>, TempDir) {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = TempDir::new(tag);
    let cell = cell_config_with_port(&dir, free_port());
    let topology = two_hosts(&dir, &cell);
    let lab_stop = StopHandle::new();
    let lab_pids: Arc<Mutex<BTreeMap<String, u32>>> = Arc::default();
    let lab = std::thread::spawn({
        let (topology, root, stop, shared) = (
            topology.clone(),
            dir.path().to_path_buf(),
            lab_stop.clone(),
            lab_pids.clone(),
        );
        let instance = unique_instance(&format!("{tag}l"));
        move || {
            launch_host(
                &topology,
                "lab",
                &instance,
                &root,
                "all",
                &stop,
                |_, pids| {
                    *shared.lock().expect("pids") = pids.clone();
                },
            )
        }
    });
    let mut on_ready = on_cell_ready;
    let cell_host = launch_host(
        &topology,
        "cell",
        &unique_instance(&format!("{tag}c")),
        dir.path(),
        parts,
        &StopHandle::new(),
        |e, _| {
            if matches!(e, Event::AllReady) {
                let pids = lab_pids.lock().expect("pids").clone();
                on_ready(&pids, &dir.path().join("cell/run"));
            }
        },
    );
    lab_stop.stop();
    let lab_host = lab.join().expect("the lab host's launcher");
    let (records, cut) = runlog::read(&dir.path().join("cell/run").join(runlog::FILE))
        .unwrap_or_else(|e| {
            dump_logs(dir.path());
            panic!(
                "no run log on the cell host ({e}): {:?}",
                cell_host.outcome.failure
            )
        });
    assert!(!cut, "every record of the log is complete");
    (cell_host, lab_host, records, dir)
}

#[test]
fn the_sim_with_its_planner_and_grader_on_another_host_cycles_as_on_one() {
    let (cell, lab, records, dir) = run_two_hosts("link2", "d,e,j", |_, _| {});
    let report = runlog::report(&records, false);
    println!("{}", runlog::table(&report));
    if !cell.outcome.success() || report.end_state != "Done" {
        dump_logs(dir.path());
    }
    assert!(cell.outcome.success(), "{:?}", cell.outcome.failure);
    assert_eq!(report.end_state, "Done", "{}", report.end_reason);
    assert_eq!(report.cycles, 3);
    // Every cycle's plan and grades came from the other host: the cell host ran neither.
    assert!(!cell.pids.contains_key("planner") && !cell.pids.contains_key("grader"));
    assert!(lab.pids.contains_key("planner") && lab.pids.contains_key("grader"));
    let grades = records
        .iter()
        .filter(|r| matches!(r, Record::Grade { what, .. } if what == "cavity"))
        .count();
    assert_eq!(grades, 3, "a cavity grade per cycle, from the lab's grader");
    // Stopped by its Ctrl-C (the test's), the lab host exits cleanly.
    assert!(lab.outcome.failure.is_none(), "{:?}", lab.outcome.failure);
    let link_log = std::fs::read_to_string(dir.path().join("lab/link.log")).expect("link.log");
    assert!(link_log.contains("link: connected to cell"), "{link_log}");
    assert_clean(&cell);
    assert_clean(&lab);
}

#[test]
fn a_killed_link_or_grader_on_the_other_host_is_the_safe_state_within_the_heartbeat_timeout_named()
{
    let timing = softjig_tests::cell().timing;
    let timeout_ms = timing.heartbeat_timeout_ms as f64;
    let period_ms = timing.heartbeat_period_ms as f64;
    for victim in ["link", "grader"] {
        let mut killed_at = 0;
        let tag = format!("kill{victim}");
        let (cell, lab, records, dir) = run_two_hosts(&tag, "d", |lab_pids, run_dir| {
            wait_for_state(run_dir, "Press");
            killed_at = softjig_shared::time::monotonic_ns();
            // SAFETY: killing a child of the lab host's launcher, in this test.
            unsafe { libc::kill(lab_pids[victim] as i32, libc::SIGKILL) };
        });
        assert!(
            !cell.outcome.success(),
            "{victim}: the cell host's run failed"
        );
        let (reason, at, _) = safe_and_after(&records).unwrap_or_else(|| {
            dump_logs(dir.path());
            panic!("{victim}: no Safe transition")
        });
        // The host first, then whichever of its services fell silent first (a killed grader's
        // launcher stops the planner and the link at once: either may time out first).
        assert!(
            reason.starts_with("link to lab lost, or ") && reason.contains("no heartbeat for"),
            "{victim}: {reason}"
        );
        // The bound is the supervisor's: from the last heartbeat it received to its safe state,
        // as its reason reports it. From the kill, the last beat may still have been crossing
        // the link (sent up to a period before the kill, relayed by a loaded host's link), so
        // the kill-to-safe time gets one heartbeat period on top. Both figures are printed.
        let silent_ms: f64 = reason
            .split("no heartbeat for ")
            .nth(1)
            .and_then(|t| t.strip_suffix(" ms"))
            .and_then(|t| t.parse().ok())
            .unwrap_or_else(|| panic!("{victim}: no silence in {reason:?}"));
        let ms = (at - killed_at) as f64 * 1e-6;
        println!("{victim}: silent {silent_ms} ms when safe, {ms:.0} ms after the kill");
        assert!(
            (timeout_ms..=timeout_ms + 100.0).contains(&silent_ms),
            "{victim}: safe state after {silent_ms} ms of silence (heartbeat timeout {timeout_ms} ms)"
        );
        assert!(
            ms <= timeout_ms + 100.0 + period_ms,
            "{victim}: safe state {ms:.0} ms after the kill (heartbeat timeout {timeout_ms} ms, \
             period {period_ms} ms)"
        );
        // The lab's launcher saw its critical process die and stopped its host.
        let failure = lab.outcome.failure.clone().unwrap_or_default();
        assert!(failure.contains(victim), "{victim}: {failure:?}");
        assert_clean(&cell);
        assert_clean(&lab);
    }
}

/// The Safe transition's reason and `mono_ns`, and the transitions after it.
fn safe_and_after(records: &[Record]) -> Option<(String, u64, usize)> {
    let transitions: Vec<(&str, &str, u64)> = records
        .iter()
        .filter_map(|r| match r {
            Record::Transition {
                state,
                reason,
                mono_ns,
                ..
            } => Some((state.as_str(), reason.as_str(), *mono_ns)),
            _ => None,
        })
        .collect();
    let k = transitions.iter().position(|t| t.0 == "Safe")?;
    let (_, reason, at) = transitions[k];
    Some((reason.to_string(), at, transitions.len() - k - 1))
}

#[test]
fn a_link_that_drops_and_returns_leaves_the_cell_safe_and_restarts_nothing() {
    // The lab's link frozen for 1 s (SIGSTOP, then SIGCONT): to the cell host the network is
    // gone, then back, with every process alive on both sides.
    let (cell, lab, records, dir) = run_two_hosts("linkdrop", "d", |lab_pids, run_dir| {
        wait_for_state(run_dir, "Press");
        let link = lab_pids["link"] as i32;
        // SAFETY: signalling a child of the lab host's launcher, in this test.
        unsafe { libc::kill(link, libc::SIGSTOP) };
        std::thread::sleep(std::time::Duration::from_millis(1000));
        // SAFETY: as above.
        unsafe { libc::kill(link, libc::SIGCONT) };
    });
    let Some((reason, _, after)) = safe_and_after(&records) else {
        dump_logs(dir.path());
        panic!("no Safe transition")
    };
    assert!(reason.starts_with("link to lab lost"), "{reason}");
    // The heartbeats came back: nothing started again, the run ended safe.
    assert_eq!(after, 0, "transitions after the safe state: {records:?}");
    assert!(!cell.outcome.success(), "the cell host's run failed");
    // The lab host ran on (its link woke and went on), until the test stopped it.
    assert!(lab.outcome.failure.is_none(), "{:?}", lab.outcome.failure);
    assert_clean(&cell);
    assert_clean(&lab);
}

/// `openssl` with `args` in `dir`; panics with its stderr.
fn openssl(dir: &Path, args: &[&str]) {
    let out = std::process::Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .output()
        .expect("openssl (.ci/run installs it)");
    assert!(
        out.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `openssl req` for a new P-256 key written to `key`, with `more` arguments (the subject,
/// where the request or certificate goes).
fn new_key_request(dir: &Path, key: &str, more: &[&str]) {
    let head = [
        "req",
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
        "-keyout",
        key,
    ];
    openssl(dir, &[&head[..], more].concat());
}

/// A CA (`<ca>.pem`, `<ca>.key`) in `dir`.
fn make_ca(dir: &Path, ca: &str) {
    let (pem, key) = (format!("{ca}.pem"), format!("{ca}.key"));
    let subject = format!("/CN={ca}");
    new_key_request(
        dir,
        &key,
        &["-x509", "-out", &pem, "-days", "2", "-subj", &subject],
    );
}

/// `host`'s certificate and key (`<host>.pem`, `<host>.key`) for 127.0.0.1, signed by `ca`,
/// its common name `cn`.
fn make_cert(dir: &Path, ca: &str, host: &str, cn: &str) {
    let (pem, key, csr) = (
        format!("{host}.pem"),
        format!("{host}.key"),
        format!("{host}.csr"),
    );
    new_key_request(dir, &key, &["-out", &csr, "-subj", &format!("/CN={cn}")]);
    std::fs::write(dir.join("san.ext"), "subjectAltName=IP:127.0.0.1\n").expect("ext");
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-out",
            &pem,
            "-days",
            "2",
            "-extfile",
            "san.ext",
        ],
    );
}

/// Both hosts' links alone over mutual TLS on loopback, with certificates from `dir`: whether
/// the cell's link got a session with the lab's, and heard the lab link's heartbeat over it,
/// within `wait`.
fn links_over_tls(dir: &TempDir, tag: &str, wait: std::time::Duration) -> bool {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (a, b) = (free_port(), free_port());
    let text = format!(
        "name = \"tls\"\ninstance = \"tls\"\ncell_config = \"{}\"\nparts_dir = \"{}\"\n\
         [link]\ntopics = [\"softjig/heartbeat\"]\n[link.endpoints]\n\
         cell = \"tls/127.0.0.1:{a}\"\nlab = \"tls/127.0.0.1:{b}\"\n\
         [link.tls]\nca = \"ca.pem\"\ncertificate = \"{{host}}.pem\"\nprivate_key = \"{{host}}.key\"\n\
         [[process]]\nname = \"link\"\nhost = \"cell\"\n[[process]]\nname = \"link\"\nhost = \"lab\"\n",
        workspace_root().join("config/cell.toml").display(),
        workspace_root().join("config/parts").display(),
    );
    let topology = dir.write("tls.toml", &text);
    let (cell_i, lab_i) = (
        unique_instance(&format!("{tag}c")),
        unique_instance(&format!("{tag}l")),
    );
    let (cell_stop, lab_stop) = (StopHandle::new(), StopHandle::new());
    let lab_pid: Arc<Mutex<Option<u32>>> = Arc::default();
    let spawn =
        |host: &'static str, instance: String, stop: StopHandle, pid: Arc<Mutex<Option<u32>>>| {
            let (topology, root) = (topology.clone(), dir.path().to_path_buf());
            std::thread::spawn(move || {
                launch_host(&topology, host, &instance, &root, "all", &stop, |e, _| {
                    if let Event::Started { pid: p, .. } = e {
                        *pid.lock().expect("pid") = Some(*p);
                    }
                })
            })
        };
    let lab = spawn("lab", lab_i, lab_stop.clone(), lab_pid.clone());
    let cell = spawn("cell", cell_i.clone(), cell_stop.clone(), Arc::default());
    // The lab link's heartbeat, heard in the cell's instance: data crossed, not only a session.
    let node = softjig_shared::ipc::node(&cell_i, softjig_shared::ServiceId::Inspector, false)
        .expect("a node in the cell's instance");
    let beats = softjig_shared::ipc::Sub::<softjig_shared::topics::Heartbeats>::open(&node)
        .expect("heartbeats");
    let started = std::time::Instant::now();
    let mut heard = false;
    while !heard && started.elapsed() < wait {
        std::thread::sleep(std::time::Duration::from_millis(20));
        let from_lab = *lab_pid.lock().expect("pid");
        while let Ok(Some(hb)) = beats.take() {
            heard |= hb.service == softjig_shared::ServiceId::Link && Some(hb.pid) == from_lab;
        }
    }
    drop(beats);
    drop(node);
    cell_stop.stop();
    lab_stop.stop();
    let (cell, lab) = (cell.join().expect("cell"), lab.join().expect("lab"));
    assert_clean(&cell);
    assert_clean(&lab);
    heard
}

#[test]
fn over_mutual_tls_the_hosts_links_connect_and_another_name_or_ca_is_refused() {
    let dir = TempDir::new("linktls");
    make_ca(dir.path(), "ca");
    make_cert(dir.path(), "ca", "cell", "cell");
    make_cert(dir.path(), "ca", "lab", "lab");
    let wait = std::time::Duration::from_secs(60);
    assert!(
        links_over_tls(&dir, "tlsok", wait),
        "no heartbeat from the lab's link over TLS: {}",
        std::fs::read_to_string(dir.path().join("cell/link.log")).unwrap_or_default()
    );
    // A certificate from the topology's CA for another name than the host's: TLS takes it,
    // zenoh's access control (the hosts' names) lets nothing of the link's through.
    make_cert(dir.path(), "ca", "lab", "intruder");
    // Ten reconnection periods (RETRY_MAX_MS) and more: the good pair took well under one.
    let wait = std::time::Duration::from_secs(12);
    assert!(
        !links_over_tls(&dir, "tlsname", wait),
        "a certificate for another name was let through"
    );
    // The lab's certificate from another CA: neither side takes the other's.
    make_ca(dir.path(), "rogue");
    make_cert(dir.path(), "rogue", "lab", "lab");
    for host in ["cell", "lab"] {
        let _ = std::fs::remove_file(dir.path().join(host).join("link.log"));
    }
    assert!(
        !links_over_tls(&dir, "tlsbad", wait),
        "a rogue certificate was taken"
    );
    let log = std::fs::read_to_string(dir.path().join("cell/link.log")).expect("cell link.log");
    // zenoh's own refusal, in the cell link's log: the lab's certificate has no known issuer.
    assert!(
        log.contains("UnknownIssuer") && !log.contains("connected to lab"),
        "{log}"
    );
}
