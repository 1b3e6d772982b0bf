//! Another build on the other host: a link process whose peer offers a listed topic under other
//! types stops, naming the topic, the host and both types. The peer here is this test: a
//! tunnel of its own as host "lab" (the same zenoh id and endpoint the lab's link would have),
//! offering `softjig/plan` with a `u64` payload.

use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use softjig_link::{Plan, zenoh_json};
use softjig_shared::ServiceId;
use softjig_shared::config::Topology;
use softjig_shared::ipc;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A loopback port that was free a moment ago, outside the ephemeral range.
fn free_port() -> u16 {
    xtask::ports::free_loopback_port().expect("a free port")
}

#[test]
fn a_peer_offering_a_listed_topic_under_other_types_stops_the_link_named() {
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("sj-link-refusal-{pid}"));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = format!(
        "name = \"refusal\"\ninstance = \"refusal\"\ncell_config = \"{}\"\nparts_dir = \"{}\"\n\
         [link]\ntopics = [\"softjig/plan\"]\n[link.endpoints]\n\
         cell = \"tcp/127.0.0.1:{}\"\nlab = \"tcp/127.0.0.1:{}\"\n\
         [[process]]\nname = \"link\"\nhost = \"cell\"\n[[process]]\nname = \"link\"\nhost = \"lab\"\n",
        root.join("config/cell.toml").display(),
        root.join("config/parts").display(),
        free_port(),
        free_port()
    );
    let topology = dir.join("refusal.toml");
    std::fs::write(&topology, text).expect("topology");
    // What killed test binaries left (their instances are named like this one's).
    ipc::sweep_dead(ipc::TEST, |pid| !ipc::process_runs(pid));
    let (cell_i, lab_i) = (
        ipc::pid_instance(ipc::TEST, "refuse_c"),
        ipc::pid_instance(ipc::TEST, "refuse_l"),
    );

    let log = dir.join("cell-link.log");
    let mut cell = Command::new(env!("CARGO_BIN_EXE_link"))
        .arg("--topology")
        .arg(&topology)
        .args(["--instance", &cell_i, "--host", "cell"])
        .env("SOFTJIG_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("the cell's link");

    // The other build, as host "lab": softjig/plan with a u64 payload, exported by a tunnel.
    let status = {
        let config = ipc::instance_config(&lab_i).expect("config");
        let holder = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Ipc>()
            .expect("node");
        let name: ServiceName = "softjig/plan".try_into().expect("name");
        let _plan = holder
            .service_builder(&name)
            .publish_subscribe::<u64>()
            .create()
            .expect("a u64 plan");
        let t = Topology::load(&topology).expect("topology");
        let plan = Plan::new(&t, "lab").expect("lab's plan");
        let zcfg = zenoh::Config::from_json5(&zenoh_json(&plan)).expect("zenoh config");
        let carrier = ZenohCarrier::create(zcfg).expect("carrier");
        let node = ipc::node(&lab_i, ServiceId::Link, false).expect("node");
        let mut link = Link::new(node, Tunnel::new(carrier, &config));
        let started = Instant::now();
        loop {
            let _ = link.discover();
            let _ = link.propagate();
            if let Some(status) = cell.try_wait().expect("wait") {
                break Some(status);
            }
            if started.elapsed() > Duration::from_secs(60) {
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    if status.is_none() {
        // SAFETY: our own child.
        unsafe { libc::kill(cell.id() as i32, libc::SIGINT) };
        let _ = cell.wait();
    }
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    // What the link left, having stopped on its error, before the instances are removed
    // whatever happened (the lab's is this test's, removed as a launcher would).
    let left = ipc::leftovers(&cell_i).expect("scan");
    for i in [&cell_i, &lab_i] {
        let _ = ipc::remove_instance(i);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let status = status.unwrap_or_else(|| panic!("the cell's link ran on: {text}"));
    assert_eq!(status.code(), Some(1), "{text}");
    assert!(
        text.contains("refused: softjig/plan: host lab offers it as payload u64 (8 B)")
            && text.contains("CavityPlan"),
        "{text}"
    );
    assert!(left.is_empty(), "left behind: {left:?}");
}
