//! The link's loop: the held topics, the zenoh session, the tunnel, and the `WaitSet` that
//! drives them.

use crate::{DISCOVERY_PERIOD, Plan, allowed, disputes, peer_hosts, zenoh_json};
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_backend::service_description::ServiceDescription;
use iceoryx2_link_carrier::{Carrier, PeerId};
use iceoryx2_link_tunnel::Tunnel;
use softjig_shared::ServiceId;
use softjig_shared::ipc::{self, Ipc};
use softjig_shared::service::{Runtime, RuntimeError, Shutdown};
use zenoh::Wait;

fn service_error(what: &str, e: impl core::fmt::Display) -> RuntimeError {
    RuntimeError::Service(format!("{what}: {e}"))
}

/// This host's descriptions of the listed services (those that exist: all of them, once held).
fn local_descriptions(
    config: &iceoryx2::config::Config,
    names: &std::collections::BTreeSet<String>,
) -> Result<Vec<ServiceDescription>, RuntimeError> {
    let mut out = Vec::new();
    Ipc::list(config, |details| {
        let sc = &details.static_details;
        if names.contains(sc.name().as_str())
            && let Ok(d) = ServiceDescription::try_from(sc)
        {
            out.push(d);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| service_error("list this host's services", format!("{e:?}")))?;
    Ok(out)
}

/// Runs `host`'s link until SIGINT/SIGTERM, or a peer offering a listed topic under other
/// types (an error naming them).
pub fn run(rt: &Runtime, host: &str) -> Result<Shutdown, RuntimeError> {
    let plan = Plan::new(&rt.topology, host).map_err(RuntimeError::Service)?;
    let names = allowed(&plan.topics);

    // Every listed topic exists on this host as the table makes it before the tunnel looks.
    let mut held = Vec::new();
    for t in &plan.topics {
        let h = ipc::hold(&rt.node, t)?
            .ok_or_else(|| RuntimeError::Service(format!("link.topics: no topic {t:?}")))?;
        held.push(h);
    }
    let listeners = held
        .iter()
        .map(|h| h.listener())
        .collect::<Result<Vec<_>, _>>()?;

    let zcfg = zenoh::Config::from_json5(&zenoh_json(&plan))
        .map_err(|e| service_error("the zenoh configuration", e))?;
    let session = zenoh::open(zcfg)
        .wait()
        .map_err(|e| service_error(&format!("open the zenoh session on {}", plan.listen), e))?;
    let carrier =
        ZenohCarrier::open(session.clone()).map_err(|e| service_error("the zenoh carrier", e))?;
    // A second carrier on the session, never announcing: it only lists the peers' offers, for
    // the type check the tunnel does not report.
    let observer =
        ZenohCarrier::open(session.clone()).map_err(|e| service_error("the zenoh carrier", e))?;
    let config = ipc::instance_config(&rt.instance)?;
    let node = ipc::node(&rt.instance, ServiceId::Link, false)?;
    let filter = names.clone();
    let mut link = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(move |name| filter.contains(name.as_str()));
    let wake = link
        .listener()
        .map_err(|e| service_error("the tunnel's wake-up", e))?;

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let tick = waitset
        .attach_interval(DISCOVERY_PERIOD)
        .map_err(ipc::waitset_error)?;
    let _wake_guard = waitset
        .attach_notification(&wake)
        .map_err(ipc::waitset_error)?;
    let mut guards = Vec::new();
    for l in &listeners {
        guards.push(waitset.attach_notification(l).map_err(ipc::waitset_error)?);
    }
    tracing::info!(
        "link of host {host}: listening on {}, peers {}; {} topics",
        plan.listen,
        (plan.peers.iter())
            .map(|(h, e)| format!("{h} at {e}"))
            .collect::<Vec<_>>()
            .join(", "),
        plan.topics.len()
    );
    rt.set_detail(&format!("listening on {}, no peer yet", plan.listen));
    if let Some(how) = live.start()? {
        return Ok(how);
    }
    let mut connected: Vec<String> = Vec::new();
    let mut failing = (false, false);
    let mut seen = (iceoryx2_bb_elementary::generation::Generation::Untracked, 0);
    let mut cycle = |link: &mut Link<_, _>, discover: bool| -> Result<(), RuntimeError> {
        if discover {
            let peers: Vec<(String, PeerId)> = session
                .info()
                .peers_zid()
                .wait()
                .map(|z| (z.to_string(), PeerId::new(z.to_le_bytes())))
                .collect();
            let hosts = peer_hosts(&plan, peers.iter().cloned());
            let now: Vec<String> = hosts.values().cloned().collect();
            if now != connected {
                let listed = if now.is_empty() {
                    "none".to_string()
                } else {
                    now.join(", ")
                };
                let missing: Vec<&str> = (plan.peers.keys())
                    .filter(|h| !now.contains(h))
                    .map(String::as_str)
                    .collect();
                if missing.is_empty() {
                    tracing::info!("link: connected to {listed}");
                } else {
                    tracing::warn!(
                        "link: no session with {} (connected: {listed})",
                        missing.join(", ")
                    );
                }
                rt.set_detail(&format!(
                    "listening on {}, connected to {listed}",
                    plan.listen
                ));
                connected = now;
            }
            // The peers' offers, compared when they may have changed (or the peers did).
            let generation = observer.generation();
            let mut offers = Vec::new();
            if !generation.unchanged_since(seen.0) || hosts.len() != seen.1 {
                seen = (generation, hosts.len());
                let _ = observer.offers(&mut |o| offers.push(o));
            }
            if !offers.is_empty() {
                let local = local_descriptions(&config, &names)?;
                let found = disputes(&local, &offers, &hosts);
                if !found.is_empty() {
                    return Err(RuntimeError::Service(format!(
                        "refused: {}",
                        found.join("; ")
                    )));
                }
            }
            // The tunnel keeps going after a failed cycle; say so once per change.
            let failed = link.discover().is_err();
            if failed != failing.0 {
                failing.0 = failed;
                if failed {
                    tracing::warn!(
                        "link: a discovery cycle failed (retried every {DISCOVERY_PERIOD:?})"
                    );
                }
            }
        }
        let failed = link.propagate().is_err();
        if failed != failing.1 {
            failing.1 = failed;
            if failed {
                tracing::warn!("link: relaying failed on a bridge (retried on the next wake-up)");
            }
        }
        Ok(())
    };
    cycle(&mut link, true)?;
    let result = ipc::process(&waitset, |id| {
        live.handle(&id)?;
        // Consume the wake-ups so the WaitSet does not fire again for them.
        let _ = wake.try_wait(|_| {});
        for l in &listeners {
            let _ = l.try_wait(|_| {});
        }
        cycle(&mut link, id.has_event_from(&tick))?;
        Ok::<_, RuntimeError>(true)
    })?;
    drop(guards);
    Ok(result.into())
}
