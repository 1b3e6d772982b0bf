//! The zero-copy contract: point clouds of every size class from empty to one full 848x480
//! frame cross from this process to another through iceoryx2 intact, header included; a cloud
//! larger than a frame is a clear error, not a crash.

use softjig_shared::ipc::{self, IpcError, Pub};
use softjig_shared::{
    CameraIntrinsics, CloudHeader, CloudPoint, FrameId, MAX_CLOUD_POINTS, Pose, ServiceId,
};
use softjig_tests::{ChildGuard, InstanceGuard, cloud_digest, unique_instance};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn header(seq: u64, len: usize) -> CloudHeader {
    CloudHeader {
        stamp_ns: 1_000_000_007u64.wrapping_mul(seq.wrapping_add(1)),
        seq,
        frame: FrameId::Camera,
        camera_pose: Pose {
            frame: FrameId::World,
            position_m: [0.45, -0.15, 0.4 + (seq % 1000) as f64 * 1e-3],
            orientation_wxyz: [0.5, -0.5, 0.5, -0.5],
        },
        intrinsics: CameraIntrinsics {
            width: 848,
            height: 480,
            fx: 428.5,
            fy: 427.25,
            cx: 424.0 + (seq % 1000) as f64,
            cy: 240.0,
        },
        num_points: len as u32,
    }
}

fn point(i: usize, seq: u64) -> CloudPoint {
    let x = (i % 848) as f32 * 1e-3 - 0.424;
    let y = (i / 848) as f32 * 1e-3 - 0.24;
    // Mix in a NaN now and then: dropped pixels must cross intact too.
    let z = if i % 977 == 13 {
        f32::NAN
    } else {
        0.5 + ((i as u64 ^ seq) % 101) as f32 * 1e-4
    };
    CloudPoint { xyz_m: [x, y, z] }
}

#[test]
fn clouds_from_empty_to_a_full_frame_cross_processes_intact() {
    let instance = unique_instance("zc");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let publisher = Pub::open_clouds(&node).expect("cloud publisher");

    let (mut peer, mut lines) = start_echo(&instance);
    // The peer's subscriber exists now: connect to it before the first cloud.
    publisher.update_connections().expect("connect");

    // Every size class: empty, tiny, odd, powers of two and their neighbours, one row, one
    // image, and the last two sizes below the maximum.
    let mut sizes = vec![
        0, 1, 2, 3, 7, 848, 849, 4095, 4096, 4097, 65_536, 123_457, 262_144,
    ];
    sizes.extend([MAX_CLOUD_POINTS / 2, MAX_CLOUD_POINTS - 1, MAX_CLOUD_POINTS]);
    for (seq, &len) in sizes.iter().enumerate() {
        let seq = seq as u64;
        let expected: Vec<CloudPoint> = (0..len).map(|i| point(i, seq)).collect();
        let h = header(seq, len);
        let reached = publisher.publish(h, &expected).expect("publish");
        assert_eq!(
            reached, 1,
            "the cloud of {len} points reached no subscriber"
        );
        let line = lines.next().expect("peer answer").expect("read");
        let got: Vec<&str> = line.split(' ').collect();
        assert_eq!(got.len(), 3, "peer said {line:?}");
        assert_eq!(got[0], seq.to_string(), "sequence");
        assert_eq!(
            got[1],
            len.to_string(),
            "points received for a cloud of {len}"
        );
        assert_eq!(
            got[2],
            cloud_digest(&h, &expected).to_string(),
            "cloud of {len} points changed on its way"
        );
    }

    let mut end = header(u64::MAX, 0);
    end.seq = u64::MAX;
    publisher.publish(end, &[]).expect("publish end");
    assert!(peer.0.wait().expect("peer exit").success());
    drop(publisher);
    drop(node);
    drop(peer);
    ipc::remove_instance(&instance).expect("cleanup");
    assert_eq!(
        ipc::leftovers(&instance).expect("scan"),
        Vec::<std::path::PathBuf>::new()
    );
}

#[test]
fn a_cloud_larger_than_a_frame_is_an_error() {
    let instance = unique_instance("zcbig");
    let _cleanup = InstanceGuard(instance.clone());
    let node = ipc::node(&instance, ServiceId::Simcell, false).expect("node");
    let publisher = Pub::open_clouds(&node).expect("cloud publisher");
    let err = publisher
        .publish_with(
            MAX_CLOUD_POINTS + 1,
            |_| CloudPoint::default(),
            CloudHeader::default,
        )
        .expect_err("oversize must be refused");
    assert!(matches!(
        err,
        IpcError::CloudTooLarge { points, max } if points == MAX_CLOUD_POINTS + 1 && max == MAX_CLOUD_POINTS
    ));
    assert!(
        err.to_string().contains("exceeds the maximum of 407040"),
        "{err}"
    );
    // The publisher still works afterwards.
    publisher
        .publish(CloudHeader::default(), &[CloudPoint::default(); 3])
        .expect("a valid cloud after the refused one");
    drop(publisher);
    drop(node);
    ipc::remove_instance(&instance).expect("cleanup");
    assert!(ipc::leftovers(&instance).expect("scan").is_empty());
}

/// What a test binary killed mid-test leaves (its peers' nodes dead, their segments on disk)
/// goes with the next binary's sweep; an instance with a process still in it stays until that
/// process is gone too.
#[test]
fn the_sweep_removes_what_killed_test_binaries_left_and_keeps_what_still_runs() {
    // A pid that ran a moment ago and no longer does: the killed test binary's.
    let dead_pid = {
        let mut child = Command::new("true").spawn().expect("true");
        let pid = child.id();
        child.wait().expect("wait");
        pid
    };
    let start = |instance: &str| start_echo(instance).0;
    let killed = format!("t{dead_pid}_sweep_0");
    let running = format!("t{dead_pid}_sweep_1");
    let _cleanup = (
        InstanceGuard(killed.clone()),
        InstanceGuard(running.clone()),
    );
    let mut peer = start(&killed);
    peer.0.kill().expect("SIGKILL");
    peer.0.wait().expect("wait");
    let mut still_running = start(&running);
    let dir = softjig_tests::TempDir::new("sweep");
    let dead_dir = std::env::temp_dir().join(format!("softjig-t{dead_pid}_sweep_9"));
    std::fs::create_dir_all(&dead_dir).expect("a dead binary's temp dir");
    let files = |instance: &str| ipc::leftovers(instance).expect("scan");
    assert!(!files(&killed).is_empty(), "the killed peer left nothing");

    let removed = softjig_tests::sweep_dead_test_binaries();
    assert!(removed.contains(&killed), "removed {removed:?}");
    assert_eq!(files(&killed), Vec::<std::path::PathBuf>::new());
    assert!(!removed.contains(&running), "removed {removed:?}");
    assert!(!files(&running).is_empty(), "a running peer's files went");
    assert!(
        dead_dir.exists(),
        "a temp dir went while its pid's peer runs"
    );
    assert!(dir.path().exists(), "this binary's own temp dir went");

    still_running.0.kill().expect("SIGKILL");
    still_running.0.wait().expect("wait");
    let removed = softjig_tests::sweep_dead_test_binaries();
    assert!(removed.contains(&running), "removed {removed:?}");
    assert_eq!(files(&running), Vec::<std::path::PathBuf>::new());
    assert!(!dead_dir.exists(), "the dead binary's temp dir stayed");
    assert!(dir.path().exists(), "this binary's own temp dir went");
}

/// The cloud echo peer in `instance`, once its subscriber exists, and its output's lines.
fn start_echo(
    instance: &str,
) -> (
    ChildGuard,
    std::io::Lines<BufReader<std::process::ChildStdout>>,
) {
    let child = Command::new(env!("CARGO_BIN_EXE_softjig-cloud-echo"))
        .arg(instance)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the peer");
    let mut peer = ChildGuard(child);
    let mut lines = BufReader::new(peer.0.stdout.take().expect("stdout")).lines();
    assert_eq!(lines.next().expect("ready").expect("read"), "ready");
    (peer, lines)
}
