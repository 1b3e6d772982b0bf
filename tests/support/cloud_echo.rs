//! The peer process of the zero-copy contract test: subscribes to the cloud topic in the given
//! instance, prints `ready`, then for every cloud prints `<seq> <points> <digest>` until a
//! cloud with `seq == u64::MAX` arrives, or nothing arrives for 20 s. Waits with a `WaitSet`.

use iceoryx2::prelude::*;
use softjig_shared::ServiceId;
use softjig_shared::ipc::{self, Ipc, Sub};
use softjig_shared::topics::Clouds;
use softjig_tests::cloud_digest;
use std::io::Write;
use std::time::Duration;

fn main() {
    let instance = std::env::args()
        .nth(1)
        .expect("usage: softjig-cloud-echo INSTANCE");
    let node = ipc::node(&instance, ServiceId::Grader, false).expect("node");
    let sub = Sub::<Clouds>::open(&node).expect("subscriber");
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("waitset");
    let _guard = waitset.attach_notification(sub.listener()).expect("attach");
    let mut out = std::io::stdout();
    writeln!(out, "ready").expect("stdout");
    out.flush().expect("stdout");
    loop {
        let mut woken = false;
        waitset
            .wait_and_process_once_with_timeout(
                |_| {
                    woken = true;
                    CallbackProgression::Continue
                },
                Duration::from_secs(20),
            )
            .expect("wait");
        if !woken {
            // Nothing for 20 s: the test is gone; do not outlive it.
            std::process::exit(2);
        }
        sub.clear_events();
        while let Some(sample) = sub.take_cloud().expect("receive") {
            let h = *sample.user_header();
            if h.seq == u64::MAX {
                return;
            }
            let digest = cloud_digest(&h, sample.payload());
            writeln!(out, "{} {} {digest}", h.seq, sample.payload().len()).expect("stdout");
            out.flush().expect("stdout");
        }
    }
}
