//! A read-only look into a running instance, as `ros2 node list` / `ros2 topic list|echo|hz`
//! do for a ROS graph: `cargo xtask nodes`, `cargo xtask topics list|echo|hz`.
//!
//! **Never disturbing it.** The inspector is a node of its own (`inspect`, never part of a
//! topology, so the supervisor's death watch ignores it). It lists services and nodes without
//! opening any port, and echoes or counts only state topics, whose publishers drop the oldest
//! sample for a slow subscriber; a command topic (`Block`: its publisher waits for every
//! subscriber) is refused, since a slow reader there could hold the cell up. It opens only
//! services that exist, so it creates nothing, and on its way out it removes the instance's
//! files when it was the last node (a run that ended while it watched).

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use softjig_shared::ServiceId;
use softjig_shared::ipc::{self, Sub};
use softjig_shared::topics::{self, Clouds, FixedTopicVisitor, Overflow, TOPICS, Topic, TopicInfo};
use std::time::{Duration, Instant};

/// A topic of the table that is live in the instance, with the nodes at its two ends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicRow {
    /// The iceoryx2 service name.
    pub name: &'static str,
    /// The payload type.
    pub payload: &'static str,
    /// Node names of its publishers and subscribers (`?` for a node no longer listed).
    pub publishers: Vec<String>,
    /// See `publishers`.
    pub subscribers: Vec<String>,
}

/// A topic's ends: the node ids of its publishers and of its subscribers.
type Ends = (Vec<u128>, Vec<u128>);

/// The live topics of `instance` (those of the table whose service exists), in table order.
pub fn topics(instance: &str) -> Result<Vec<TopicRow>, String> {
    let live = ipc::service_names(instance).map_err(|e| e.to_string())?;
    let nodes = ipc::nodes(instance).map_err(|e| e.to_string())?;
    let node = ipc::node(instance, ServiceId::Inspector, false).map_err(|e| e.to_string())?;
    let name_of =
        |id: u128| (nodes.iter().find(|n| n.id == id)).map_or("?".to_string(), |n| n.name.clone());
    struct Lister<'a> {
        node: &'a iceoryx2::node::Node<ipc::Ipc>,
        live: &'a [String],
        found: Vec<(&'static str, Result<Ends, String>)>,
    }
    impl FixedTopicVisitor for Lister<'_> {
        fn visit<T: Topic>(&mut self)
        where
            T::Payload: Sized + Copy + ZeroCopySend + softjig_shared::wire::WireLayout,
        {
            if self.live.iter().any(|l| l == T::INFO.name) {
                let ports = ipc::ports::<T>(self.node).map_err(|e| e.to_string());
                self.found.push((T::INFO.name, ports));
            }
        }
    }
    let mut lister = Lister {
        node: &node,
        live: &live,
        found: Vec::new(),
    };
    topics::visit_fixed(&mut lister);
    if live.iter().any(|l| l == Clouds::INFO.name) {
        let ports = ipc::ports::<Clouds>(&node).map_err(|e| e.to_string());
        lister.found.push((Clouds::INFO.name, ports));
    }
    let me = node.id().value();
    let mut rows = Vec::new();
    for info in TOPICS {
        let Some((_, ports)) = lister.found.iter().find(|(n, _)| *n == info.name) else {
            continue;
        };
        let (pubs, subs) = ports.clone()?;
        let names = |ids: &[u128]| -> Vec<String> {
            let mut v: Vec<String> = ids
                .iter()
                .filter(|&&i| i != me)
                .map(|&i| name_of(i))
                .collect();
            v.sort();
            v
        };
        rows.push(TopicRow {
            name: info.name,
            payload: info.payload,
            publishers: names(&pubs),
            subscribers: names(&subs),
        });
    }
    drop(node);
    let _ = ipc::remove_instance(instance);
    Ok(rows)
}

/// The topics as a table for the terminal.
pub fn topics_table(rows: &[TopicRow]) -> String {
    let w = rows.iter().map(|r| r.name.len()).fold(5, usize::max);
    let mut s = format!(
        "{:<w$}  {:<16}  {:<28}  subscribers\n",
        "topic", "payload", "publishers"
    );
    for r in rows {
        s += &format!(
            "{:<w$}  {:<16}  {:<28}  {}\n",
            r.name,
            r.payload,
            r.publishers.join(", "),
            r.subscribers.join(", ")
        );
    }
    s
}

/// The nodes of `instance` as a table: name, pid, state.
pub fn nodes_table(instance: &str) -> Result<String, String> {
    let nodes = ipc::nodes(instance).map_err(|e| e.to_string())?;
    let mut s = format!("{:<12} {:>8}  state\n", "node", "pid");
    for n in &nodes {
        s += &format!(
            "{:<12} {:>8}  {}\n",
            if n.name.is_empty() {
                "(unnamed)"
            } else {
                &n.name
            },
            n.pid.map_or("-".to_string(), |p| p.to_string()),
            n.state
        );
    }
    Ok(s)
}

/// How long `echo` and `hz` look.
#[derive(Debug, Clone, Copy)]
pub enum Watch {
    /// Echo: until `count` samples (None: until Ctrl-C) or `timeout`.
    Echo {
        /// Samples to print before stopping.
        count: Option<usize>,
        /// Give up after this long without the samples.
        timeout: Option<Duration>,
    },
    /// Hz: count samples for this long.
    Rate(Duration),
}

/// What `hz` measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    /// Samples received.
    pub samples: usize,
    /// Over this long, s.
    pub seconds: f64,
    /// Mean rate, Hz (samples − 1 over the span between the first and the last).
    pub hz: f64,
    /// The longest gap between two samples, s.
    pub max_gap_s: f64,
}

/// Why an echo or a count did not run: a topic that cannot be watched (bad usage), or a
/// failure on the way (the instance is not running, a port could not be opened).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WatchError {
    /// Unknown topic, or a command topic.
    Usage(String),
    /// Anything else.
    Runtime(String),
}

impl From<String> for WatchError {
    fn from(e: String) -> Self {
        WatchError::Runtime(e)
    }
}

/// Why an echo or a count could not run.
fn refuse(info: &TopicInfo) -> Result<(), WatchError> {
    if info.qos.overflow == Overflow::Block {
        return Err(WatchError::Usage(format!(
            "{} is a command topic: its publisher waits for every subscriber, so a slow reader \
             could hold the cell up; it is not echoed (the run log, run.jsonl, records what it \
             carried)",
            info.name
        )));
    }
    Ok(())
}

/// Echoes `topic` of `instance` as JSON lines to `out` (`{"topic", "t_s", "sample"}`; a cloud
/// as its header and point counts), or measures its rate, as `watch` says; a topic not live
/// yet is waited for within the same limit. Ends on Ctrl-C too.
pub fn watch(
    instance: &str,
    topic: &str,
    watch: Watch,
    out: &mut dyn FnMut(&str),
) -> Result<Option<Rate>, WatchError> {
    let Some(info) = TOPICS.iter().find(|t| t.name == topic || t.marker == topic) else {
        let names: Vec<&str> = TOPICS.iter().map(|t| t.name).collect();
        return Err(WatchError::Usage(format!(
            "no topic {topic:?} (the table has: {})",
            names.join(", ")
        )));
    };
    refuse(info)?;
    // Like `ros2 topic echo`: a topic not there yet is waited for (the cell may be starting),
    // up to the watch's own limit; its service list is looked at every 100 ms meanwhile.
    let limit = match watch {
        Watch::Echo { timeout, .. } => timeout,
        Watch::Rate(d) => Some(d),
    };
    let since = Instant::now();
    let mut told = false;
    loop {
        let live = ipc::service_names(instance).map_err(|e| e.to_string())?;
        if live.iter().any(|l| l == info.name) {
            break;
        }
        if limit.is_some_and(|l| since.elapsed() >= l) {
            return Err(WatchError::Runtime(format!(
                "{} is not live in instance {instance:?} after {:.1} s (is the cell running? \
                 `cargo xtask topics list --instance {instance}` shows what is)",
                info.name,
                since.elapsed().as_secs_f64()
            )));
        }
        if !told {
            eprintln!("waiting for {} in instance {instance:?}", info.name);
            told = true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let node = ipc::node(instance, ServiceId::Inspector, true).map_err(|e| e.to_string())?;
    let result = if info.name == Clouds::INFO.name {
        let sub = Sub::<Clouds>::open(&node).map_err(|e| e.to_string())?;
        run(&sub, info, watch, out, || {
            let Some(c) = sub.take_cloud().map_err(|e| e.to_string())? else {
                return Ok(None);
            };
            let finite = c
                .payload()
                .iter()
                .filter(|p| p.xyz_m[0].is_finite())
                .count();
            Ok(Some(serde_json::json!({
                "header": c.user_header(),
                "points": c.payload().len(),
                "finite_points": finite,
            })))
        })
    } else {
        struct Echo<'a> {
            node: &'a iceoryx2::node::Node<ipc::Ipc>,
            info: &'a TopicInfo,
            watch: Watch,
            out: &'a mut dyn FnMut(&str),
            result: Option<Result<Option<Rate>, String>>,
        }
        impl FixedTopicVisitor for Echo<'_> {
            fn visit<T: Topic>(&mut self)
            where
                T::Payload: Sized + Copy + ZeroCopySend + softjig_shared::wire::WireLayout,
            {
                if T::INFO.name != self.info.name {
                    return;
                }
                self.result = Some(
                    Sub::<T>::open(self.node)
                        .map_err(|e| e.to_string())
                        .and_then(|sub| {
                            run(&sub, self.info, self.watch, self.out, || {
                                let s = sub.take().map_err(|e| e.to_string())?;
                                s.map(|s| serde_json::to_value(s).map_err(|e| e.to_string()))
                                    .transpose()
                            })
                        }),
                );
            }
        }
        let mut echo = Echo {
            node: &node,
            info,
            watch,
            out,
            result: None,
        };
        topics::visit_fixed(&mut echo);
        echo.result
            .unwrap_or_else(|| Err(format!("{}: not a fixed-size topic", info.name)))
    };
    drop(node);
    let _ = ipc::remove_instance(instance);
    Ok(result?)
}

/// The wait loop of [`watch`] over one subscriber: `take` gives the next sample as JSON.
fn run<T: Topic>(
    sub: &Sub<T>,
    info: &TopicInfo,
    watch: Watch,
    out: &mut dyn FnMut(&str),
    mut take: impl FnMut() -> Result<Option<serde_json::Value>, String>,
) -> Result<Option<Rate>, String> {
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Ipc>()
        .map_err(|e| format!("{e:?}"))?;
    let _guard = waitset
        .attach_notification(sub.listener())
        .map_err(|e| format!("{e:?}"))?;
    let start = Instant::now();
    let (mut n, mut first, mut last, mut max_gap) =
        (0usize, None::<Instant>, None::<Instant>, 0f64);
    let deadline = match watch {
        Watch::Echo { timeout, .. } => timeout.map(|t| start + t),
        Watch::Rate(d) => Some(start + d),
    };
    loop {
        let left = deadline.map(|d| d.saturating_duration_since(Instant::now()));
        if left == Some(Duration::ZERO) {
            break;
        }
        let result = waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                left.unwrap_or(Duration::from_secs(1)),
            )
            .map_err(|e| format!("{e:?}"))?;
        if matches!(
            result,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            break;
        }
        sub.clear_events();
        while let Some(sample) = take()? {
            let now = Instant::now();
            if let Some(l) = last {
                max_gap = max_gap.max((now - l).as_secs_f64());
            }
            first.get_or_insert(now);
            last = Some(now);
            n += 1;
            if let Watch::Echo { count, .. } = watch {
                let line = serde_json::json!({
                    "topic": info.name,
                    "t_s": (now - start).as_secs_f64(),
                    "sample": sample,
                });
                out(&line.to_string());
                if count.is_some_and(|c| n >= c) {
                    return Ok(None);
                }
            }
        }
    }
    match watch {
        Watch::Echo {
            count: Some(c),
            timeout: Some(t),
        } if n < c => Err(format!(
            "{}: {n} of {c} samples in {:.1} s",
            info.name,
            t.as_secs_f64()
        )),
        Watch::Echo { .. } => Ok(None),
        Watch::Rate(d) => {
            let span = match (first, last) {
                (Some(f), Some(l)) if n > 1 => (l - f).as_secs_f64(),
                _ => 0.0,
            };
            Ok(Some(Rate {
                samples: n,
                seconds: d.as_secs_f64(),
                hz: if span > 0.0 {
                    (n - 1) as f64 / span
                } else {
                    0.0
                },
                max_gap_s: max_gap,
            }))
        }
    }
}
