//! The link of one host of a topology over several hosts.
//!
//! iceoryx2 is shared memory: its services end at the machine. The link extends the topology's
//! `[link] topics` (an allow-list) to the other hosts with iceoryx2's own tunnel over zenoh
//! (`iceoryx2-link`, `iceoryx2-link-tunnel`, `iceoryx2-integrations-zenoh-link-carrier`), so the
//! services on either side open their ports as on one host, with the same message contract.
//!
//! * **What crosses.** Only the listed topics and their wake-up (event) services
//!   ([`allowed`]); the topology refuses a list that misses a topic whose ends it splits, or
//!   that names one the topic table keeps on one host (the 1 kHz setpoint stream).
//! * **Held first.** The link opens every listed topic with the table's QoS before the tunnel
//!   starts ([`softjig_shared::ipc::hold`]): the tunnel then finds each one local and exports it,
//!   rather than mirroring the other side's with iceoryx2's defaults, which the services'
//!   openers would refuse (another buffer size, another overflow).
//! * **Driven by wake-ups.** One `WaitSet`: the tunnel's wake (bytes from a peer), a listener on
//!   each listed topic's event service (a local send), and a discovery tick
//!   ([`DISCOVERY_PERIOD`]).
//! * **One contract.** A peer that offers a listed topic under other types (another build of
//!   softjig) is refused: the link stops with the topic, the host and both types named
//!   ([`disputes`]), and the launcher stops the host (the link is critical).
//! * **Zenoh.** Each host's link listens on its endpoint and connects to the others', with
//!   multicast scouting and gossip off (it reaches only the listed endpoints), mutual TLS for a
//!   `tls/` endpoint ([`zenoh_json`]).

use iceoryx2_link_backend::service_description::{ServiceDescription, ServiceTypes};
use iceoryx2_link_carrier::{Offer, PeerId};
use softjig_shared::config::{LinkTls, Topology};
use softjig_shared::topics::TOPICS;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How often the link compares what both sides offer (and opens or closes bridges to match).
/// A service appears across hosts within about this; samples do not wait for it.
pub const DISCOVERY_PERIOD: Duration = Duration::from_millis(100);

/// The reconnection of a lost peer: the first retry after this, ms, then doubling.
pub const RETRY_INIT_MS: u64 = 100;
/// The longest wait between two reconnection tries, ms.
pub const RETRY_MAX_MS: u64 = 1000;

/// What one host's link does, from the topology.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// This host.
    pub host: String,
    /// Where it listens (its endpoint).
    pub listen: String,
    /// The other hosts and their endpoints, which it connects to.
    pub peers: BTreeMap<String, String>,
    /// The listed topics.
    pub topics: Vec<String>,
    /// The mutual TLS files of this host: CA, certificate, private key.
    pub tls: Option<[PathBuf; 3]>,
}

impl Plan {
    /// `host`'s link in `topology` (validated at load: every host has an endpoint). A host the
    /// link does not join, or a TLS file missing on this host, is an error naming it.
    pub fn new(topology: &Topology, host: &str) -> Result<Self, String> {
        let file = topology.file.display();
        let link = topology
            .link
            .as_ref()
            .ok_or_else(|| format!("{file}: the topology has no [link]: nothing crosses hosts"))?;
        let listen = link
            .endpoints
            .get(host)
            .ok_or_else(|| {
                format!(
                    "{file}: link.endpoints has no host {host:?}; its hosts: {}",
                    link.endpoints
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?
            .clone();
        let peers = (link.endpoints.iter())
            .filter(|(h, _)| h.as_str() != host)
            .map(|(h, e)| (h.clone(), e.clone()))
            .collect();
        let tls = match &link.tls {
            None => None,
            Some(LinkTls {
                ca,
                certificate,
                private_key,
            }) => {
                let dir = topology.file.parent().unwrap_or(Path::new("."));
                let mut files = Vec::new();
                for (field, path) in [
                    ("ca", ca),
                    ("certificate", certificate),
                    ("private_key", private_key),
                ] {
                    let f = LinkTls::path_for(dir, path, host);
                    if !f.is_file() {
                        return Err(format!(
                            "{file}: link.tls.{field} = {:?}: {} is not a file on host {host}",
                            path.display().to_string(),
                            f.display()
                        ));
                    }
                    files.push(f);
                }
                files.try_into().ok()
            }
        };
        Ok(Self {
            host: host.to_string(),
            listen,
            peers,
            topics: link.topics.clone(),
            tls,
        })
    }
}

/// The zenoh id of `host`'s link: derived from the host's name, so that a peer's offers and
/// sessions can be told by host (`peer_host`). Lowercase hex, 32 digits, the first non-zero.
pub fn zenoh_id(host: &str) -> String {
    let fnv = |seed: u64| {
        host.bytes().fold(seed, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    };
    let (a, b) = (fnv(0xcbf2_9ce4_8422_2325), fnv(0x8422_2325_cbf2_9ce4));
    format!("{:016x}{b:016x}", a | 1 << 63)
}

/// zenoh's transmit queue for data, in batches (its default 2, its most 16) ...
const TX_QUEUE_BATCHES: usize = 16;
/// ... and how long a message waits for room in it before it is dropped, µs (default 1000).
const WAIT_BEFORE_DROP_US: u64 = 50_000;

/// The zenoh session's configuration (JSON, which is JSON5) for `plan`: a peer with a fixed id,
/// listening on its endpoint and connecting to the other hosts' (retried in the background
/// while they are away), no multicast scouting or gossip (no address but the listed ones is
/// ever reached), access control that lets only the other hosts' links exchange the link's
/// keys, mutual TLS when the plan has its files, and room for a camera cloud in flight.
pub fn zenoh_json(plan: &Plan) -> String {
    let mut cfg = serde_json::json!({
        "id": zenoh_id(&plan.host),
        "mode": "peer",
        "listen": { "endpoints": [plan.listen] },
        "connect": {
            "endpoints": plan.peers.values().collect::<Vec<_>>(),
            "retry": {
                "period_init_ms": RETRY_INIT_MS,
                "period_max_ms": RETRY_MAX_MS,
                "period_increase_factor": 2
            }
        },
        "scouting": {
            "multicast": { "enabled": false },
            "gossip": { "enabled": false }
        },
        // Room for a camera cloud in flight (~5 MB): zenoh's default is 2 batches (64 kB
        // each) per priority and 1 ms before a message is dropped; 16 batches, and 50 ms
        // before a drop. (The two-host tests' lost heartbeats were the unoptimised link's CPU,
        // docs/deployment.md; this queue is for a cloud on a real link.)
        "transport": { "link": { "tx": { "queue": {
            "size": { "data": TX_QUEUE_BATCHES },
            "congestion_control": { "drop": { "wait_before_drop": WAIT_BEFORE_DROP_US } }
        } } } },
    });
    // zenoh's access control: the link's keys (`iox2/**`) only, and only with the other
    // hosts' links (their ids; over TLS also their certificates' common names, the hosts'
    // names); everything else denied.
    let mut subject = serde_json::json!({
        "id": "softjig-hosts",
        "zids": plan.peers.keys().map(|h| zenoh_id(h)).collect::<Vec<_>>(),
    });
    if plan.tls.is_some() {
        subject["cert_common_names"] = serde_json::json!(plan.peers.keys().collect::<Vec<_>>());
    }
    if !plan.peers.is_empty() {
        cfg["access_control"] = serde_json::json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": [{
                "id": "softjig-link",
                "messages": [
                    "put", "delete", "declare_subscriber", "query", "reply",
                    "declare_queryable", "liveliness_token", "liveliness_query",
                    "declare_liveliness_subscriber"
                ],
                "flows": ["egress", "ingress"],
                "permission": "allow",
                "key_exprs": ["iox2/**"]
            }],
            "subjects": [subject],
            "policies": [{ "rules": ["softjig-link"], "subjects": ["softjig-hosts"] }]
        });
    }
    if let Some([ca, cert, key]) = &plan.tls {
        let (ca, cert, key) = (
            ca.display().to_string(),
            cert.display().to_string(),
            key.display().to_string(),
        );
        cfg["transport"]["link"]["tls"] = serde_json::json!({
            "root_ca_certificate": ca,
            "listen_private_key": key,
            "listen_certificate": cert,
            "enable_mtls": true,
            "connect_private_key": key,
            "connect_certificate": cert,
            "verify_name_on_connect": true
        });
    }
    cfg.to_string()
}

/// The iceoryx2 services the link may bridge: each listed topic and its event service.
pub fn allowed(topics: &[String]) -> BTreeSet<String> {
    TOPICS
        .iter()
        .filter(|t| topics.iter().any(|n| n == t.name))
        .flat_map(|t| [t.name.to_string(), t.event.to_string()])
        .collect()
}

/// The hosts of `plan` by the peer id their links' offers carry.
pub fn peer_hosts(
    plan: &Plan,
    peers: impl Iterator<Item = (String, PeerId)>,
) -> BTreeMap<PeerId, String> {
    let ids: BTreeMap<String, &String> = plan.peers.keys().map(|h| (zenoh_id(h), h)).collect();
    peers
        .filter_map(|(zid, peer)| ids.get(&zid).map(|h| (peer, (*h).clone())))
        .collect()
}

/// One line per type of `ty`, for an error.
fn describe(ty: &ServiceTypes) -> String {
    match ty {
        ServiceTypes::PublishSubscribe(t) => format!(
            "payload {} ({} B), header {} ({} B)",
            t.payload.type_name, t.payload.size, t.user_header.type_name, t.user_header.size
        ),
        ServiceTypes::Event => "an event service".into(),
    }
}

/// The listed services a peer offers under other types than this host holds them with (other
/// builds of the contract: their samples cannot be exchanged), as one message each naming the
/// service, the peer's host and both types. `local` are this host's descriptions of the listed
/// services; `hosts` names the peers.
pub fn disputes(
    local: &[ServiceDescription],
    offers: &[Offer],
    hosts: &BTreeMap<PeerId, String>,
) -> Vec<String> {
    let mut out = Vec::new();
    for offer in offers {
        let name = offer.descriptor.name;
        let Some(mine) = local.iter().find(|d| d.name() == name) else {
            continue;
        };
        if &offer.descriptor.types == mine.types() {
            continue;
        }
        let host = hosts
            .get(&offer.peer)
            .map_or(format!("an unknown peer ({})", offer.peer), |h| {
                format!("host {h}")
            });
        out.push(format!(
            "{}: {host} offers it as {}, this host as {}: not exchanged (another build of \
             softjig's message contract on one side; run one build on every host)",
            name.as_str(),
            describe(&offer.descriptor.types),
            describe(mine.types())
        ));
    }
    out.sort();
    out.dedup();
    out
}

pub mod run;

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::config::LinkConfig;

    fn topology(tls: bool) -> Topology {
        let mut t = Topology::load(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/topologies/sim.toml"),
        )
        .expect("sim.toml");
        for p in &mut t.processes {
            p.host = Some(if p.name == "planner" { "lab" } else { "cell" }.into());
        }
        t.link = Some(LinkConfig {
            topics: vec!["softjig/heartbeat".into(), "softjig/plan".into()],
            endpoints: [
                ("cell".to_string(), "tcp/127.0.0.1:7447".to_string()),
                ("lab".to_string(), "tcp/127.0.0.1:7448".to_string()),
            ]
            .into(),
            tls: tls.then(|| LinkTls {
                ca: "ca.pem".into(),
                certificate: "{host}.pem".into(),
                private_key: "{host}.key".into(),
            }),
        });
        t
    }

    #[test]
    fn a_host_listens_on_its_endpoint_and_connects_to_the_others_and_nowhere_else() {
        let plan = Plan::new(&topology(false), "cell").expect("plan");
        let cfg: serde_json::Value = serde_json::from_str(&zenoh_json(&plan)).expect("json");
        assert_eq!(cfg["listen"]["endpoints"][0], "tcp/127.0.0.1:7447");
        assert_eq!(
            cfg["connect"]["endpoints"],
            serde_json::json!(["tcp/127.0.0.1:7448"])
        );
        assert_eq!(cfg["scouting"]["multicast"]["enabled"], false);
        assert_eq!(cfg["scouting"]["gossip"]["enabled"], false);
        assert_eq!(cfg["id"], zenoh_id("cell"));
        assert!(
            cfg["transport"]["link"].get("tls").is_none(),
            "plain tcp here"
        );
        let queue = &cfg["transport"]["link"]["tx"]["queue"];
        assert_eq!(queue["size"]["data"], TX_QUEUE_BATCHES);
        assert_eq!(
            queue["congestion_control"]["drop"]["wait_before_drop"],
            WAIT_BEFORE_DROP_US
        );
        let acl = &cfg["access_control"];
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(
            acl["subjects"][0]["zids"],
            serde_json::json!([zenoh_id("lab")])
        );
        // zenoh takes it as it is.
        zenoh::Config::from_json5(&zenoh_json(&plan)).expect("a zenoh config");
    }

    #[test]
    fn a_tls_file_missing_on_this_host_is_named() {
        let err = Plan::new(&topology(true), "lab").expect_err("no such files");
        assert!(
            err.contains("link.tls.ca") && err.contains("host lab"),
            "{err}"
        );
    }

    #[test]
    fn host_ids_differ_and_are_zenoh_ids() {
        let (a, b) = (zenoh_id("cell"), zenoh_id("lab"));
        assert_ne!(a, b);
        assert_eq!(a.len(), 32);
        assert!(!a.starts_with('0'));
        let mut c = zenoh::Config::default();
        c.insert_json5("id", &format!("{a:?}")).expect("a valid id");
    }

    /// The description `list` gives of the service `name` in `config` (process-local services:
    /// nothing on disk).
    fn described(config: &iceoryx2::config::Config, name: &str) -> ServiceDescription {
        use iceoryx2::prelude::*;
        let mut found = None;
        iceoryx2::service::local::Service::list(config, |d| {
            if d.static_details.name().as_str() == name {
                found = ServiceDescription::try_from(&d.static_details).ok();
            }
            CallbackProgression::Continue
        })
        .expect("list");
        found.expect("the service")
    }

    #[test]
    fn a_peer_offering_a_listed_topic_under_other_types_is_refused_with_both_named() {
        use iceoryx2::prelude::*;
        let name = "softjig/plan";
        let config = |prefix: &str| {
            let mut c = iceoryx2::config::Config::default();
            c.global.prefix = FileName::new(prefix.as_bytes()).expect("prefix");
            c
        };
        let (here, there) = (config("sjdispa_"), config("sjdispb_"));
        let node = |c: &iceoryx2::config::Config| {
            NodeBuilder::new()
                .config(c)
                .create::<iceoryx2::service::local::Service>()
                .expect("node")
        };
        let (a, b) = (node(&here), node(&there));
        let sn: ServiceName = name.try_into().expect("name");
        let _mine = a
            .service_builder(&sn)
            .publish_subscribe::<softjig_shared::msg::CavityPlan>()
            .create()
            .expect("this host's");
        let _theirs = b
            .service_builder(&sn)
            .publish_subscribe::<u64>()
            .create()
            .expect("the other build's");
        let (mine, theirs) = (described(&here, name), described(&there, name));
        let peer = PeerId::new([7; 16]);
        let offer = |d: &ServiceDescription| Offer {
            peer,
            descriptor: d.into(),
        };
        let hosts = [(peer, "lab".to_string())].into();
        let found = disputes(std::slice::from_ref(&mine), &[offer(&theirs)], &hosts);
        assert_eq!(found.len(), 1, "{found:?}");
        let why = &found[0];
        assert!(
            why.starts_with("softjig/plan: host lab offers it as payload u64 (8 B)"),
            "{why}"
        );
        assert!(why.contains("CavityPlan"), "{why}");
        // The same types agree; an unknown peer is named by its id.
        assert!(disputes(std::slice::from_ref(&mine), &[offer(&mine)], &hosts).is_empty());
        let stranger = disputes(&[mine], &[offer(&theirs)], &BTreeMap::new());
        assert!(
            stranger[0].contains("an unknown peer (0707"),
            "{stranger:?}"
        );
    }

    #[test]
    fn only_the_listed_topics_and_their_wake_ups_are_allowed() {
        let a = allowed(&["softjig/plan".into()]);
        assert_eq!(
            a,
            ["softjig/plan".to_string(), "softjig/plan/event".to_string()].into()
        );
    }
}
