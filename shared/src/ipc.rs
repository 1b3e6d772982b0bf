//! iceoryx2 plumbing: isolated instances, nodes, topic ports, and cleanup.
//!
//! * An **instance** isolates one running topology: every file and shared-memory segment it
//!   creates is prefixed `sj_<instance>_`, so `sim` and `cell`, or two test runs, never meet.
//! * [`Pub`] pairs a publisher with a notifier of the topic's event service; [`Sub`] pairs a
//!   subscriber with a listener that a `WaitSet` can wait on.
//! * [`cleanup_dead_nodes`] removes what a killed process left (iceoryx2's dead-node detection:
//!   a node's lock file is released by the OS when its process dies), and [`leftovers`] lists
//!   whatever of an instance is still on disk.
//!
//! Services are opened from the topic table ([`crate::topics`]), which is plain data: this
//! module reads it, it never reads this one.

use crate::ServiceId;
use crate::msg::{CloudHeader, CloudPoint, MAX_CLOUD_POINTS};
use crate::topics::{Clouds, Overflow, Topic, TopicInfo};
use iceoryx2::node::{Node, NodeBuilder, NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::{Builder, PublishSubscribeOpenOrCreateError};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::path::PathBuf;

/// The iceoryx2 service type of the cell: inter-process, shared memory.
pub type Ipc = ipc::Service;

/// Environment variable through which the launcher hands every child its instance.
pub const INSTANCE_ENV: &str = "SOFTJIG_INSTANCE";

/// An iceoryx2 failure, with the topic and the operation that failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The instance name cannot be part of a file name.
    #[error("invalid iceoryx2 instance {0:?}: use 1 to 24 characters of a-z, 0-9 and '_'")]
    Instance(String),
    /// Creating the node failed.
    #[error("cannot create iceoryx2 node {node}: {detail}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Opening or creating a service or a port failed.
    #[error("topic {topic}: cannot {op}: {detail}")]
    Port {
        /// The topic.
        topic: &'static str,
        /// What was attempted.
        op: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
    /// A cloud larger than one full depth frame.
    #[error("point cloud of {points} points exceeds the maximum of {max} (one 848x480 frame)")]
    CloudTooLarge {
        /// Points offered.
        points: usize,
        /// The maximum.
        max: usize,
    },
    /// Waiting failed.
    #[error("waitset: {0}")]
    WaitSet(String),
}

/// An [`IpcError::WaitSet`] from any of iceoryx2's WaitSet errors (`.map_err(waitset_error)`).
pub fn waitset_error(e: impl core::fmt::Debug) -> IpcError {
    IpcError::WaitSet(format!("{e:?}"))
}

/// Waits on `waitset` and hands every wake-up to `handle` until a signal arrives, `handle`
/// returns `Ok(false)` (done), or it fails; its error is returned as it is. The capture of the
/// callback's error, which iceoryx2's callback cannot return, lives here once.
///
/// Only a real SIGINT or SIGTERM ends the wait. iceoryx2 reports any interrupted `epoll_wait`
/// as [`WaitSetRunResult::Interrupt`](iceoryx2::waitset::WaitSetRunResult), and Linux
/// interrupts it also when a stopped process is continued (SIGSTOP, then SIGCONT: a debugger,
/// a frozen container, a host pausing the process) with no SIGINT at all; that wake-up is
/// waited through, so a service frozen for a moment runs on instead of shutting down.
pub fn process<E: From<IpcError>>(
    waitset: &WaitSet<Ipc>,
    mut handle: impl FnMut(WaitSetAttachmentId<Ipc>) -> Result<bool, E>,
) -> Result<iceoryx2::waitset::WaitSetRunResult, E> {
    use iceoryx2::waitset::WaitSetRunResult;
    use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};
    loop {
        let mut failure = None;
        let result = waitset
            .wait_and_process(|id| match handle(id) {
                Ok(true) => CallbackProgression::Continue,
                Ok(false) => CallbackProgression::Stop,
                Err(e) => {
                    failure = Some(e);
                    CallbackProgression::Stop
                }
            })
            .map_err(|e| E::from(waitset_error(e)))?;
        if let Some(e) = failure {
            return Err(e);
        }
        if result != WaitSetRunResult::Interrupt {
            return Ok(result);
        }
        // An interrupted wait: which signal, if any, interrupted it.
        match SignalHandler::last_signal() {
            Some(NonFatalFetchableSignal::Interrupt) => return Ok(WaitSetRunResult::Interrupt),
            Some(NonFatalFetchableSignal::Terminate) => {
                return Ok(WaitSetRunResult::TerminationRequest);
            }
            _ => {
                tracing::debug!("an interrupted wait without SIGINT/SIGTERM (SIGCONT?): waiting on")
            }
        }
    }
}

/// An [`IpcError::Port`] for `topic`, from iceoryx2's error.
fn port_error(topic: &TopicInfo, op: &'static str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Port {
        topic: topic.name,
        op,
        detail: format!("{e:?}"),
    }
}

/// `name` as an iceoryx2 service name.
fn service_name(topic: &TopicInfo, name: &str) -> Result<ServiceName, IpcError> {
    name.try_into()
        .map_err(|e| port_error(topic, "name the service", e))
}

/// A topic's payload as iceoryx2 opens it: its builders differ for fixed-size messages and for
/// slices (`[T]`, the point cloud), so the one opener below dispatches on this.
pub trait Payload: core::fmt::Debug + IceoryxSend + 'static {
    /// `builder.open_or_create()` for this kind of payload.
    fn open_or_create<H: core::fmt::Debug + ZeroCopySend>(
        builder: Builder<Self, H, Ipc>,
    ) -> Result<PortFactory<Ipc, Self, H>, PublishSubscribeOpenOrCreateError>;
}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Payload for T {
    fn open_or_create<H: core::fmt::Debug + ZeroCopySend>(
        builder: Builder<Self, H, Ipc>,
    ) -> Result<PortFactory<Ipc, Self, H>, PublishSubscribeOpenOrCreateError> {
        builder.open_or_create()
    }
}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Payload for [T] {
    fn open_or_create<H: core::fmt::Debug + ZeroCopySend>(
        builder: Builder<Self, H, Ipc>,
    ) -> Result<PortFactory<Ipc, Self, H>, PublishSubscribeOpenOrCreateError> {
        builder.open_or_create()
    }
}

/// Opens (or creates) topic `T`'s iceoryx2 service with the table's QoS: every opener uses the
/// same values, so the first process to create the service and every later one agree.
fn open_service<T: Topic>(
    node: &Node<Ipc>,
) -> Result<PortFactory<Ipc, T::Payload, T::Header>, IpcError>
where
    T::Payload: Payload,
{
    let info = &T::INFO;
    let q = &info.qos;
    let builder = node
        .service_builder(&service_name(info, info.name)?)
        .publish_subscribe::<T::Payload>()
        .user_header::<T::Header>()
        .history_size(q.history)
        .subscriber_max_buffer_size(q.max_buffer())
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .enable_safe_overflow(q.overflow == Overflow::DropOldest);
    <T::Payload as Payload>::open_or_create(builder)
        .map_err(|e| port_error(info, "open the service", e))
}

/// The iceoryx2 config of an instance: default settings with the instance's file prefix.
pub fn instance_config(instance: &str) -> Result<Config, IpcError> {
    if !crate::config::valid_instance(instance) {
        return Err(IpcError::Instance(instance.to_string()));
    }
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix(instance).as_bytes())
        .map_err(|_| IpcError::Instance(instance.to_string()))?;
    Ok(config)
}

/// The file-name prefix of an instance's resources.
pub fn prefix(instance: &str) -> String {
    format!("sj_{instance}_")
}

/// Creates the node of `service` in `instance`. With `handle_signals`, iceoryx2 catches SIGINT
/// and SIGTERM and `WaitSet`s report them (the services' shutdown path).
pub fn node(
    instance: &str,
    service: ServiceId,
    handle_signals: bool,
) -> Result<Node<Ipc>, IpcError> {
    let config = instance_config(instance)?;
    let err = |detail: String| IpcError::Node {
        node: service.name().to_string(),
        detail,
    };
    let name = NodeName::new(service.name()).map_err(|e| err(format!("{e:?}")))?;
    // Held until the node exists (and counts as alive), so that no `remove_instance` can take
    // the instance's management segment away while this node joins it.
    let _joining = InstanceLock::acquire(instance, false)?;
    NodeBuilder::new()
        .name(&name)
        .config(&config)
        .signal_handling_mode(if handle_signals {
            SignalHandlingMode::HandleTerminationRequests
        } else {
            SignalHandlingMode::Disabled
        })
        .create::<Ipc>()
        .map_err(|e| err(format!("{e:?}")))
}

fn event<T: Topic>(
    node: &Node<Ipc>,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, IpcError> {
    let info = &T::INFO;
    node.service_builder(&service_name(info, info.event)?)
        .event()
        .max_notifiers(info.qos.max_publishers)
        .max_listeners(info.qos.max_subscribers)
        .open_or_create()
        .map_err(|e| port_error(info, "open the event service", e))
}

/// A topic's two services (the samples' and the wake-ups') held open with the table's QoS, and
/// no port on them: the link holds every topic that crosses hosts, so that each exists on its
/// host as the table makes it before the tunnel sees the other side's (a service the tunnel
/// mirrors first is made with iceoryx2's defaults, which the table's openers would then fail
/// to open: another buffer, another overflow).
pub struct Held {
    topic: &'static TopicInfo,
    _samples: Box<dyn core::any::Any>,
    events: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
}

impl core::fmt::Debug for Held {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Held")
            .field("topic", &self.topic.name)
            .finish()
    }
}

impl Held {
    /// A listener on the topic's wake-ups: it fires when anyone on this host sends on it.
    pub fn listener(&self) -> Result<Listener<Ipc>, IpcError> {
        self.events
            .listener_builder()
            .create()
            .map_err(|e| port_error(self.topic, "create a listener", e))
    }
}

/// Holds the topic named `name` (its service name, `softjig/plan`) open on `node`; `None` when
/// the table has no such topic.
pub fn hold(node: &Node<Ipc>, name: &str) -> Result<Option<Held>, IpcError> {
    struct Find<'a> {
        node: &'a Node<Ipc>,
        name: &'a str,
        found: Option<Result<Held, IpcError>>,
    }
    impl crate::topics::FixedTopicVisitor for Find<'_> {
        fn visit<T: Topic>(&mut self)
        where
            T::Payload: Sized + Copy + ZeroCopySend + crate::wire::WireLayout,
        {
            if self.found.is_none() && T::INFO.name == self.name {
                self.found = Some(held::<T>(self.node));
            }
        }
    }
    fn held<T: Topic>(node: &Node<Ipc>) -> Result<Held, IpcError>
    where
        T::Payload: Payload,
    {
        Ok(Held {
            topic: &T::INFO,
            _samples: Box::new(open_service::<T>(node)?),
            events: event::<T>(node)?,
        })
    }
    if name == Clouds::INFO.name {
        return held::<Clouds>(node).map(Some);
    }
    let mut find = Find {
        node,
        name,
        found: None,
    };
    crate::topics::visit_fixed(&mut find);
    find.found.transpose()
}

/// A publisher of topic `T` and the notifier that wakes its subscribers.
#[derive(Debug)]
pub struct Pub<T: Topic> {
    port: Publisher<Ipc, T::Payload, T::Header>,
    notifier: Notifier<Ipc>,
}

impl<T: Topic> Pub<T> {
    /// The raw iceoryx2 publisher, for loaning samples in place.
    pub fn port(&self) -> &Publisher<Ipc, T::Payload, T::Header> {
        &self.port
    }

    /// Connects to subscribers that appeared since the last send (a send does this too); lets a
    /// caller that knows a subscriber exists make sure the next sample reaches it.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.port
            .update_connections()
            .map_err(|e| port_error(&T::INFO, "connect to subscribers", e))
    }

    /// Wakes every subscriber's `WaitSet`; call after sending a loaned sample.
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| port_error(&T::INFO, "notify", e))
    }
}

impl<T: Topic> Pub<T>
where
    T::Payload: Sized + Copy + ZeroCopySend,
{
    /// Opens a publisher of a fixed-size topic.
    pub fn open(node: &Node<Ipc>) -> Result<Self, IpcError> {
        let info = &T::INFO;
        let strategy = match info.qos.overflow {
            Overflow::DropOldest => BackpressureStrategy::DiscardData,
            Overflow::Block => BackpressureStrategy::RetryUntilDelivered,
        };
        let port = open_service::<T>(node)?
            .publisher_builder()
            .backpressure_strategy(strategy)
            .create()
            .map_err(|e| port_error(info, "create a publisher", e))?;
        let notifier = event::<T>(node)?
            .notifier_builder()
            .create()
            .map_err(|e| port_error(info, "create a notifier", e))?;
        Ok(Self { port, notifier })
    }

    /// Copies `value` into shared memory, sends it and wakes the subscribers. Returns the number
    /// of subscribers it reached.
    pub fn send(&self, value: T::Payload) -> Result<usize, IpcError> {
        let reached = self
            .port
            .send_copy(value)
            .map_err(|e| port_error(&T::INFO, "send", e))?;
        self.notify()?;
        Ok(reached)
    }
}

/// The cloud publisher: slices of up to one full depth frame, written in place.
pub type CloudPub = Pub<Clouds>;

impl Pub<Clouds> {
    /// Opens the cloud publisher with room for one full frame per sample.
    pub fn open_clouds(node: &Node<Ipc>) -> Result<Self, IpcError> {
        let info = &Clouds::INFO;
        let port = open_service::<Clouds>(node)?
            .publisher_builder()
            .initial_max_slice_len(info.qos.max_slice_len)
            .allocation_strategy(AllocationStrategy::Static)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| port_error(info, "create a publisher", e))?;
        let notifier = event::<Clouds>(node)?
            .notifier_builder()
            .create()
            .map_err(|e| port_error(info, "create a notifier", e))?;
        Ok(Self { port, notifier })
    }

    /// Publishes a cloud of `len` points written in place by `fill(index)`, then the header
    /// that `header()` returns once the points are written (its `num_points` is set to `len`).
    /// More than one full frame is an error, not a crash. Returns the subscribers reached.
    pub fn publish_with(
        &self,
        len: usize,
        fill: impl FnMut(usize) -> CloudPoint,
        header: impl FnOnce() -> CloudHeader,
    ) -> Result<usize, IpcError> {
        if len > MAX_CLOUD_POINTS {
            return Err(IpcError::CloudTooLarge {
                points: len,
                max: MAX_CLOUD_POINTS,
            });
        }
        let info = &Clouds::INFO;
        let sample = self
            .port
            .loan_slice_uninit(len)
            .map_err(|e| port_error(info, "loan a cloud", e))?;
        let mut sample = sample.write_from_fn(fill);
        let mut h = header();
        h.num_points = len as u32;
        *sample.user_header_mut() = h;
        let reached = sample.send().map_err(|e| port_error(info, "send", e))?;
        self.notify()?;
        Ok(reached)
    }

    /// Publishes a copy of `points` (see [`publish_with`](Self::publish_with)).
    pub fn publish(&self, header: CloudHeader, points: &[CloudPoint]) -> Result<usize, IpcError> {
        self.publish_with(points.len(), |i| points[i], || header)
    }
}

/// A subscriber of topic `T` and the listener a `WaitSet` waits on.
#[derive(Debug)]
pub struct Sub<T: Topic> {
    port: Subscriber<Ipc, T::Payload, T::Header>,
    listener: Listener<Ipc>,
}

impl<T: Topic> Sub<T> {
    /// Opens a subscriber of `T` (fixed-size or slice topic).
    pub fn open(node: &Node<Ipc>) -> Result<Self, IpcError>
    where
        T::Payload: Payload,
    {
        Self::open_buffered(node, T::INFO.qos.buffer)
    }

    /// Opens the recorder's subscriber of `T`, with the topic's largest buffer
    /// ([`Qos::max_buffer`](crate::topics::Qos::max_buffer)).
    pub fn open_recording(node: &Node<Ipc>) -> Result<Self, IpcError>
    where
        T::Payload: Payload,
    {
        Self::open_buffered(node, T::INFO.qos.max_buffer())
    }

    fn open_buffered(node: &Node<Ipc>, buffer: usize) -> Result<Self, IpcError>
    where
        T::Payload: Payload,
    {
        let info = &T::INFO;
        let port = open_service::<T>(node)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| port_error(info, "create a subscriber", e))?;
        let listener = event::<T>(node)?
            .listener_builder()
            .create()
            .map_err(|e| port_error(info, "create a listener", e))?;
        Ok(Self { port, listener })
    }

    /// The raw iceoryx2 subscriber (`receive()` works for fixed-size and slice topics).
    pub fn port(&self) -> &Subscriber<Ipc, T::Payload, T::Header> {
        &self.port
    }

    /// The listener to attach to a `WaitSet`.
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// Consumes pending wake-ups, so the `WaitSet` does not fire again for them. Call before
    /// draining the samples (a sample sent in between then wakes the next wait).
    pub fn clear_events(&self) {
        // An error here means the event service is gone; the next receive reports it.
        let _ = self.listener.try_wait(|_| {});
    }
}

impl<T: Topic> Sub<T>
where
    T::Payload: Sized + Copy + ZeroCopySend,
{
    /// Takes the next sample, if any, by value.
    pub fn take(&self) -> Result<Option<T::Payload>, IpcError> {
        self.port
            .receive()
            .map(|s| s.map(|s| *s.payload()))
            .map_err(|e| port_error(&T::INFO, "receive", e))
    }

    /// Takes the next sample, if any, by value, with the id of the publisher that sent it (a
    /// `seq` counts per publisher: the recorder tells lost samples from a restarted one).
    pub fn take_with_origin(&self) -> Result<Option<(T::Payload, u128)>, IpcError> {
        self.port
            .receive()
            .map(|s| s.map(|s| (*s.payload(), s.origin().value())))
            .map_err(|e| port_error(&T::INFO, "receive", e))
    }
}

impl Sub<Clouds> {
    /// Takes the next cloud, if any, without copying it: the sample borrows shared memory.
    pub fn take_cloud(&self) -> Result<Option<Sample<Ipc, [CloudPoint], CloudHeader>>, IpcError> {
        self.port
            .receive()
            .map_err(|e| port_error(&Clouds::INFO, "receive", e))
    }
}

/// The nodes with a publisher and with a subscriber of `T`, as iceoryx2 node ids. Call it for a
/// service that exists ([`service_names`]): opening its factory adds no port, but would create a
/// missing one.
pub fn ports<T: Topic>(node: &Node<Ipc>) -> Result<(Vec<u128>, Vec<u128>), IpcError>
where
    T::Payload: Payload,
{
    let factory = open_service::<T>(node)?;
    let (mut pubs, mut subs) = (Vec::new(), Vec::new());
    use iceoryx2::service::port_factory::PortFactory as _;
    let dynamic = factory.dynamic_config();
    dynamic.list_publishers(|p| {
        pubs.push(p.node_id.value());
        CallbackProgression::Continue
    });
    dynamic.list_subscribers(|s| {
        subs.push(s.node_id.value());
        CallbackProgression::Continue
    });
    Ok((pubs, subs))
}

/// The names of the instance's live iceoryx2 services.
pub fn service_names(instance: &str) -> Result<Vec<String>, IpcError> {
    let config = instance_config(instance)?;
    let mut out = Vec::new();
    iceoryx2::service::ipc::Service::list(&config, |d| {
        out.push(d.static_details.name().to_string());
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Node {
        node: "(service list)".into(),
        detail: format!("{e:?}"),
    })?;
    Ok(out)
}

/// A node as the inspector shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's node id.
    pub id: u128,
    /// Its name (the process's, e.g. `planner`), empty when unknown.
    pub name: String,
    /// The process that made it, when known.
    pub pid: Option<i32>,
    /// `alive`, `dead` (its process died without removing it), `inaccessible` or `undefined`.
    pub state: &'static str,
}

/// Every node of the instance.
pub fn nodes(instance: &str) -> Result<Vec<NodeInfo>, IpcError> {
    let mut out = Vec::new();
    for_each_node(instance, |state| {
        let (id, name, state) = match &state {
            NodeState::Alive(v) => (*v.id(), node_name(v), "alive"),
            NodeState::Dead(v) => (*v.id(), node_name(v), "dead"),
            NodeState::Inaccessible(id) => (*id, String::new(), "inaccessible"),
            NodeState::Undefined(id) => (*id, String::new(), "undefined"),
        };
        out.push(NodeInfo {
            id: id.value(),
            name,
            pid: id.pid::<Ipc>().ok().map(|p| p.value()),
            state,
        });
    })?;
    out.sort_by(|a, b| a.name.cmp(&b.name).then(a.id.cmp(&b.id)));
    Ok(out)
}

/// Calls `f` with the state of every node of the instance (iceoryx2's `Node::list`).
fn for_each_node(instance: &str, mut f: impl FnMut(NodeState<Ipc>)) -> Result<(), IpcError> {
    let config = instance_config(instance)?;
    Node::<Ipc>::list(&config, |state| {
        f(state);
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Node {
        node: "(list)".into(),
        detail: format!("{e:?}"),
    })
}

fn node_name(view: &impl NodeView) -> String {
    view.details()
        .as_ref()
        .map(|d| d.name().to_string())
        .unwrap_or_default()
}

/// Removes the resources of every dead node of the instance (e.g. a process killed with
/// SIGKILL). Returns the names of the nodes cleaned up.
pub fn cleanup_dead_nodes(instance: &str) -> Result<Vec<String>, IpcError> {
    let mut dead = Vec::new();
    for_each_node(instance, |state| {
        if let NodeState::Dead(view) = state {
            let name = node_name(&view);
            if view.try_remove_stale_resources().is_ok() {
                dead.push(if name.is_empty() {
                    "(unnamed)".into()
                } else {
                    name
                });
            }
        }
    })?;
    Ok(dead)
}

/// The dead nodes of an instance (their process died without removing them, e.g. SIGKILL):
/// `(node id, node name)`, nothing removed. iceoryx2 sees a node dead as soon as the OS has
/// released its process's lock, so this is how a watcher learns of a death at once.
pub fn dead_nodes(instance: &str) -> Result<Vec<(String, String)>, IpcError> {
    Ok(nodes(instance)?
        .into_iter()
        .filter(|n| n.state == "dead")
        .map(|n| (n.id.to_string(), n.name))
        .collect())
}

/// Counts the live nodes of an instance.
pub fn alive_nodes(instance: &str) -> Result<usize, IpcError> {
    Ok(nodes(instance)?
        .iter()
        .filter(|n| n.state == "alive")
        .count())
}

/// Tears an instance down once its last process is gone: removes dead nodes' resources and then
/// iceoryx2's per-instance management segment (a node counter iceoryx2 keeps across runs).
/// Returns the dead nodes cleaned up. Does nothing while a node of the instance is alive.
///
/// **The rule.** Any process may call this (the launcher at the start and end of a run; every
/// service on its way out, so that one run by hand leaves nothing behind), because the check
/// "no node alive" and the removal happen under the instance's lifecycle lock held exclusively,
/// and [`node`] holds the same lock (shared) until its node exists. A service that starts while
/// the last one exits (a restart by policy, a second one run by hand) either joins before the
/// check, and then nothing is removed, or waits and joins a fresh segment after it.
pub fn remove_instance(instance: &str) -> Result<Vec<String>, IpcError> {
    remove_instance_observed(instance, || {})
}

/// [`remove_instance`], calling `in_window` while it holds the lock, between the "no node alive"
/// check and the removal: a seam for the test that starts a node in exactly that window.
#[doc(hidden)]
pub fn remove_instance_observed(
    instance: &str,
    in_window: impl FnOnce(),
) -> Result<Vec<String>, IpcError> {
    let lock = InstanceLock::acquire(instance, true)?;
    let dead = cleanup_dead_nodes(instance)?;
    if alive_nodes(instance)? == 0 {
        in_window();
        let config = instance_config(instance)?;
        // SAFETY: no node of this instance is alive (checked just above), and none can be
        // created until the lock is released: `node` takes it too.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&config) }.map_err(|e| {
            IpcError::Node {
                node: "(management segment)".into(),
                detail: format!("{e:?}"),
            }
        })?;
        remove_orphan_node_files(&config, instance);
        lock.remove_file();
    }
    Ok(dead)
}

/// A node killed in the middle of removing itself (a SIGKILL while it exits) can leave its
/// monitor files without the details iceoryx2's listing reads, so no cleanup of dead nodes
/// finds them. With no node of the instance alive and the lifecycle lock held, every file of
/// the instance left in iceoryx2's node folder goes, and the node's folder if it is empty.
fn remove_orphan_node_files(config: &Config, instance: &str) {
    let dir = PathBuf::from(config.global.node_dir().to_string());
    let prefix = prefix(instance);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(&prefix) else {
            continue;
        };
        let _ = std::fs::remove_file(entry.path());
        if let Some(id) = rest.split('.').next().filter(|id| !id.is_empty()) {
            // Only an empty folder is removed: a live node's (of another instance) never is.
            let _ = std::fs::remove_dir(dir.join(id));
        }
    }
}

/// The instance's lifecycle lock: an `flock` on `/dev/shm/sj_<instance>_lifecycle.lock`, shared
/// while a node is being created, exclusive while the instance is torn down. The file goes with
/// the management segment (unlinked under the exclusive lock); whoever locked a file that was
/// unlinked meanwhile opens the new one and locks again.
struct InstanceLock {
    file: std::fs::File,
    path: PathBuf,
}

/// Lock attempts that had to wait (a node created while the instance was being torn down); the
/// remove-during-start test watches it.
static LOCK_WAITS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How often a lifecycle lock had to wait in this process (for tests).
#[doc(hidden)]
pub fn lifecycle_lock_waits() -> usize {
    LOCK_WAITS.load(std::sync::atomic::Ordering::SeqCst)
}

impl InstanceLock {
    fn path(instance: &str) -> PathBuf {
        PathBuf::from("/dev/shm").join(format!("{}lifecycle.lock", prefix(instance)))
    }

    fn acquire(instance: &str, exclusive: bool) -> Result<Self, IpcError> {
        use std::os::fd::AsRawFd;
        use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
        let path = Self::path(instance);
        let err = |what: &str, e: std::io::Error| IpcError::Node {
            node: "(instance lock)".into(),
            detail: format!("{}: {what}: {e}", path.display()),
        };
        let mode = if exclusive {
            libc::LOCK_EX
        } else {
            libc::LOCK_SH
        };
        loop {
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .open(&path)
                .map_err(|e| err("open", e))?;
            let fd = file.as_raw_fd();
            // SAFETY: flock on a descriptor this function owns.
            if unsafe { libc::flock(fd, mode | libc::LOCK_NB) } != 0 {
                let e = std::io::Error::last_os_error();
                if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                    return Err(err("lock", e));
                }
                LOCK_WAITS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                // SAFETY: as above; blocks until the holder releases it.
                while unsafe { libc::flock(fd, mode) } != 0 {
                    let e = std::io::Error::last_os_error();
                    if e.kind() != std::io::ErrorKind::Interrupted {
                        return Err(err("lock", e));
                    }
                }
            }
            // Still the file at `path`? A remover may have unlinked it while we waited.
            let held = file.metadata().map_err(|e| err("stat", e))?;
            match std::fs::metadata(&path) {
                Ok(now) if now.ino() == held.ino() && now.dev() == held.dev() => {
                    return Ok(Self { file, path });
                }
                _ => continue,
            }
        }
    }

    /// Unlinks the lock file while the (exclusive) lock is held; it is released on drop.
    fn remove_file(&self) {
        let _ = &self.file;
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Where iceoryx2 keeps the files of an instance: `/dev/shm`, its root folder and the folders
/// two levels below it (a node's port and service tags sit in `nodes/<node id>/`).
fn resource_dirs(config: &Config) -> Vec<PathBuf> {
    let subdirs = |dir: &PathBuf| -> Vec<PathBuf> {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect()
    };
    let root = PathBuf::from(config.global.root_path().to_string());
    let mut dirs = vec![PathBuf::from("/dev/shm"), root.clone()];
    for dir in subdirs(&root) {
        dirs.extend(subdirs(&dir));
        dirs.push(dir);
    }
    dirs
}

/// Every file of the instance still on disk (shared memory, node and service files, sockets).
/// Empty after a clean shutdown.
pub fn leftovers(instance: &str) -> Result<Vec<PathBuf>, IpcError> {
    Ok(files_named(&instance_config(instance)?, &prefix(instance)))
}

/// Every file in iceoryx2's folders (of the default root) whose name starts with `start`, of
/// any instance: how the tests find what killed test binaries left.
pub fn files_starting_with(start: &str) -> Vec<PathBuf> {
    files_named(&Config::default(), start)
}

fn files_named(config: &Config, start: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for dir in resource_dirs(config) {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            if entry.file_name().to_string_lossy().starts_with(start) && !entry.path().is_dir() {
                found.push(entry.path());
            }
        }
    }
    found.sort();
    found
}

/// The name of an instance that belongs to one process, not to a cell (a test binary's, a
/// benchmark's): `<kind><pid>_<tag>`. [`sweep_dead`] removes those whose process is gone.
pub fn pid_instance(kind: &str, tag: &str) -> String {
    format!("{kind}{}_{tag}", std::process::id())
}

/// The pid in an instance name made by [`pid_instance`] with `kind`.
pub fn instance_pid(kind: &str, name: &str) -> Option<u32> {
    let (digits, _) = name.strip_prefix(kind)?.split_once('_')?;
    digits.parse().ok()
}

/// True while a process with `pid` runs: it exists and is not a zombie (an orphan that exited
/// stays one until PID 1 reaps it, which not every container's init does promptly).
pub fn process_runs(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission (EPERM: it exists).
    if unsafe { libc::kill(pid as i32, 0) } != 0
        && std::io::Error::last_os_error().raw_os_error() != Some(libc::EPERM)
    {
        return false;
    }
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // The state follows the parenthesised command name, which may itself contain spaces.
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next());
    state != Some('Z')
}

/// What [`sweep_dead`] did.
#[derive(Debug, Default)]
pub struct Swept {
    /// The instances removed.
    pub removed: Vec<String>,
    /// The stale pids that kept an instance, because a node in it is still alive.
    pub kept: std::collections::BTreeSet<u32>,
}

/// Removes what processes that died without their teardown (a SIGKILL, a Ctrl-C, a CI job cut
/// off) left of the instances named after them ([`pid_instance`] with `kind`), for the pids
/// `stale` says are gone. An instance goes through [`remove_instance`], which keeps one with a
/// node alive (an orphaned child of the dead process that still runs keeps its own); then,
/// for a pid none of whose instances has a node alive, whatever files of its instances are
/// left (`sj_<kind><pid>_*` in /dev/shm and iceoryx2's folders).
pub fn sweep_dead(kind: &str, stale: impl Fn(u32) -> bool) -> Swept {
    let start = format!("sj_{kind}");
    // A file's name without the `sj_` every instance's files start with.
    let name = |path: &PathBuf| {
        path.file_name()?
            .to_str()?
            .strip_prefix("sj_")
            .map(str::to_owned)
    };
    let mut instances = std::collections::BTreeSet::new();
    for path in files_starting_with(&start) {
        if let Some(instance) = name(&path)
            .and_then(|n| n.strip_suffix("_lifecycle.lock").map(str::to_owned))
            .filter(|i| instance_pid(kind, i).is_some_and(&stale))
        {
            instances.insert(instance);
        }
    }
    let mut swept = Swept::default();
    for instance in instances {
        let _ = remove_instance(&instance);
        if alive_nodes(&instance).unwrap_or(0) > 0 {
            swept.kept.extend(instance_pid(kind, &instance));
        } else {
            swept.removed.push(instance);
        }
    }
    for path in files_starting_with(&start) {
        let pid = name(&path).and_then(|n| instance_pid(kind, &n));
        if pid.is_some_and(|pid| stale(pid) && !swept.kept.contains(&pid)) {
            let _ = std::fs::remove_file(&path);
            // A node's folder goes once empty; another instance's node keeps its own.
            if let Some(dir) = path
                .parent()
                .filter(|d| d.parent().is_some_and(|p| p.ends_with("nodes")))
            {
                let _ = std::fs::remove_dir(dir);
            }
        }
    }
    swept
}

/// [`sweep_dead`] for the benchmarks' instances (`b<pid>_…`): each benchmark runs it before
/// it starts, and `cargo xtask bench` after each one ends (a Ctrl-C ends them unprepared).
pub fn sweep_dead_benchmarks() -> Swept {
    sweep_dead(BENCH, |pid| !process_runs(pid))
}

/// The [`pid_instance`] kind of a benchmark's instances.
pub const BENCH: &str = "b";

/// The [`pid_instance`] kind of a test's instances.
pub const TEST: &str = "t";

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn mgmt_segment(instance: &str) -> Vec<PathBuf> {
        leftovers(instance)
            .unwrap()
            .into_iter()
            .filter(|p| p.to_string_lossy().contains("global_mgmt"))
            .collect()
    }

    /// A node's monitor files left without their details (its process killed while it removed
    /// itself) go with the instance; an empty node folder with them, another's files stay.
    #[test]
    fn an_orphaned_node_monitor_goes_with_the_instance() {
        let instance = format!("orph{}", std::process::id());
        let config = instance_config(&instance).unwrap();
        let dir = PathBuf::from(config.global.node_dir().to_string());
        std::fs::create_dir_all(&dir).unwrap();
        let id = format!("9{}", std::process::id());
        let files: Vec<PathBuf> = [
            "node_monitor",
            "node_monitor_context",
            "node_monitor_owner_lock",
        ]
        .iter()
        .map(|s| dir.join(format!("{}{id}.{s}", prefix(&instance))))
        .collect();
        for f in &files {
            std::fs::write(f, b"").unwrap();
        }
        std::fs::create_dir_all(dir.join(&id)).unwrap();
        let other = dir.join(format!(
            "{}{id}.node_monitor",
            prefix(&format!("{instance}x"))
        ));
        std::fs::write(&other, b"").unwrap();
        remove_instance(&instance).unwrap();
        for f in &files {
            assert!(!f.exists(), "{} left", f.display());
        }
        assert!(!dir.join(&id).exists(), "the empty node folder is left");
        assert!(other.exists(), "another instance's file was removed");
        std::fs::remove_file(&other).unwrap();
    }

    /// The last process of an instance exits and removes the instance while a new one starts:
    /// the new one must end up alive in an instance that still has its management segment.
    #[test]
    fn a_node_started_while_the_instance_is_removed_keeps_its_domain() {
        let instance = format!("rmrace{}", std::process::id());
        // The exiting process: it was alive, it is gone.
        drop(node(&instance, ServiceId::Planner, false).unwrap());
        assert!(
            !mgmt_segment(&instance).is_empty(),
            "a node makes the segment"
        );
        let waits = lifecycle_lock_waits();
        let (joined_tx, joined) = std::sync::mpsc::channel();
        let (release, release_rx) = std::sync::mpsc::channel::<()>();
        let mut starter = None;
        let mut joined_in_window = false;
        remove_instance_observed(&instance, || {
            // The restart, exactly in the window between the check and the removal.
            let inst = instance.clone();
            starter = Some(std::thread::spawn(move || {
                let n = node(&inst, ServiceId::Planner, false).unwrap();
                joined_tx.send(()).unwrap();
                release_rx.recv().unwrap();
                drop(n);
            }));
            // It either joins now (no lock: the removal below would pull the segment from
            // under it) or waits on the lock until the removal is over.
            let t0 = Instant::now();
            while lifecycle_lock_waits() == waits {
                if joined.recv_timeout(Duration::from_millis(1)).is_ok() {
                    joined_in_window = true;
                    break;
                }
                assert!(
                    t0.elapsed() < Duration::from_secs(10),
                    "the starter never ran"
                );
            }
        })
        .unwrap();
        // The starter is alive now: it joined in the window, or joins right after the removal.
        if !joined_in_window {
            joined
                .recv_timeout(Duration::from_secs(10))
                .expect("the starter joined");
        }
        assert_eq!(alive_nodes(&instance).unwrap(), 1);
        assert!(
            !mgmt_segment(&instance).is_empty(),
            "a live node's instance lost its management segment: {:?}",
            leftovers(&instance).unwrap()
        );
        release.send(()).unwrap();
        starter.unwrap().join().unwrap();
        remove_instance(&instance).unwrap();
        assert_eq!(leftovers(&instance).unwrap(), Vec::<PathBuf>::new());
    }

    /// A stream overwrites its oldest samples, silently, once a subscriber's buffer is full:
    /// the recorder's subscriber holds a quarter of a second of the 1 kHz setpoints where a
    /// consumer's holds 16, and what it lost shows as a gap in `seq`.
    #[test]
    fn the_recorders_subscriber_has_room_for_a_quarter_second_of_setpoints() {
        use crate::topics::{RECORDER_BUFFER, RobotSetpoints};
        let instance = format!("recbuf{}", std::process::id());
        let n = node(&instance, ServiceId::Recorder, false).unwrap();
        let consumer = Sub::<RobotSetpoints>::open(&n).unwrap();
        let recorder = Sub::<RobotSetpoints>::open_recording(&n).unwrap();
        let publisher = Pub::<RobotSetpoints>::open(&n).unwrap();
        let sent = RECORDER_BUFFER as u64 + 40;
        for seq in 0..sent {
            let setpoint = crate::msg::RobotSetpoint {
                seq,
                stamp_ns: seq,
                tcp: crate::msg::Pose::identity(crate::msg::FrameId::World),
                velocity: [0.0; 6],
                acceleration: [0.0; 6],
                gripper: crate::msg::GripperCommand::KEEP,
            };
            publisher.send(setpoint).unwrap();
        }
        let seqs = |s: &Sub<RobotSetpoints>| {
            std::iter::from_fn(|| s.take().unwrap().map(|v| v.seq)).collect::<Vec<_>>()
        };
        assert_eq!(
            seqs(&recorder),
            (sent - RECORDER_BUFFER as u64..sent).collect::<Vec<_>>()
        );
        assert_eq!(seqs(&consumer), (sent - 16..sent).collect::<Vec<_>>());
        drop((consumer, recorder, publisher, n));
        remove_instance(&instance).unwrap();
        assert_eq!(leftovers(&instance).unwrap(), Vec::<PathBuf>::new());
    }
}
