//! The replay process (`recorder play BAG`, what `cargo xtask replay` launches beside the
//! services it replays): feeds them the bag's topics by [`play::schedule`], collects what they
//! answer, compares it with the bag ([`play::compare`]) and exits 0 when identical, 1 when not.

use crate::bag::BagWriter;
use crate::info::BagMessage;
use crate::play::{self, Comparison, Speed, Step};
use crate::service::{SERVICE, layout_of};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, IpcError, Pub, Sub};
use softjig_shared::msg::{CloudHeader, CloudPoint, ServiceId};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::time::{monotonic_ns, sleep_until_ns};
use softjig_shared::topics::{Clouds, FixedTopicVisitor, Topic, TopicInfo, visit_fixed};
use softjig_shared::wire::{self, Encoder, WireLayout, WireType};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

/// What to replay.
#[derive(Debug, Clone)]
pub struct Options {
    /// The bag.
    pub bag: PathBuf,
    /// The services running live.
    pub only: Vec<ServiceId>,
    /// How fast.
    pub speed: Speed,
    /// Where to write what they published, as a bag.
    pub bag_out: Option<PathBuf>,
    /// Where to write the comparison as JSON.
    pub report: Option<PathBuf>,
    /// How long to wait for one answer.
    pub answer_timeout: Duration,
}

/// A topic the replay publishes.
trait Feed {
    fn publish(&self, data: &[u8]) -> Result<(), RuntimeError>;
}

/// A fixed topic's publisher.
struct FixedFeed<T: Topic>(Pub<T>);

impl<T: Topic> Feed for FixedFeed<T>
where
    T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
{
    fn publish(&self, data: &[u8]) -> Result<(), RuntimeError> {
        let value: T::Payload = wire::read(data).map_err(|e| bad(T::INFO.name, &e))?;
        self.0.send(value)?;
        Ok(())
    }
}

/// The cloud publisher and its header's layout.
struct CloudFeed(Pub<Clouds>, WireType);

impl Feed for CloudFeed {
    fn publish(&self, data: &[u8]) -> Result<(), RuntimeError> {
        let ty = &self.1;
        wire::validate(ty, data).map_err(|e| bad(Clouds::INFO.name, &e))?;
        // SAFETY: as for a fixed topic: `validate` checked the header's bytes.
        let header: CloudHeader = unsafe { core::ptr::read_unaligned(data.as_ptr().cast()) };
        let points = &data[ty.size()..];
        let n = header.num_points as usize;
        if points.len() != n * size_of::<CloudPoint>() {
            return Err(bad(
                Clouds::INFO.name,
                &format!("{n} points in {} bytes", points.len()),
            ));
        }
        let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        self.0.publish_with(
            n,
            |i| {
                let p = &points[i * 12..];
                CloudPoint {
                    xyz_m: [f(p), f(&p[4..]), f(&p[8..])],
                }
            },
            || header,
        )?;
        Ok(())
    }
}

fn bad(topic: &str, why: &str) -> RuntimeError {
    RuntimeError::Service(format!("the bag's {topic}: {why}"))
}

/// A topic the replay collects.
trait Collect {
    fn listener(&self) -> &Listener<Ipc>;
    fn take_all(&self, now_ns: u64, out: &mut Vec<BagMessage>) -> Result<(), IpcError>;
}

struct FixedCollect<T: Topic> {
    sub: Sub<T>,
    encoder: Encoder,
}

impl<T: Topic> Collect for FixedCollect<T>
where
    T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
{
    fn listener(&self) -> &Listener<Ipc> {
        self.sub.listener()
    }
    fn take_all(&self, now_ns: u64, out: &mut Vec<BagMessage>) -> Result<(), IpcError> {
        self.sub.clear_events();
        while let Some(v) = self.sub.take()? {
            let mut data = Vec::new();
            self.encoder.encode_into(&v, &mut data);
            out.push(BagMessage {
                topic: T::INFO.name.into(),
                log_ns: now_ns,
                publish_ns: now_ns,
                data,
            });
        }
        Ok(())
    }
}

/// Opens the feeds of `inputs` and the collectors of `outputs` (fixed-size topics; the cloud
/// is only ever an input).
struct Ports<'a> {
    node: &'a iceoryx2::node::Node<Ipc>,
    inputs: Vec<&'static TopicInfo>,
    outputs: Vec<&'static TopicInfo>,
    feeds: BTreeMap<&'static str, Box<dyn Feed>>,
    collects: Vec<Box<dyn Collect>>,
    error: Option<IpcError>,
}

impl FixedTopicVisitor for Ports<'_> {
    fn visit<T: Topic>(&mut self)
    where
        T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
    {
        if self.error.is_some() {
            return;
        }
        let name = T::INFO.name;
        if self.inputs.iter().any(|t| t.name == name) {
            match Pub::<T>::open(self.node) {
                Ok(p) => {
                    self.feeds.insert(name, Box::new(FixedFeed(p)));
                }
                Err(e) => self.error = Some(e),
            }
        }
        if self.outputs.iter().any(|t| t.name == name) {
            match Sub::<T>::open(self.node) {
                Ok(sub) => self.collects.push(Box::new(FixedCollect::<T> {
                    sub,
                    encoder: Encoder::of::<T::Payload>(),
                })),
                Err(e) => self.error = Some(e),
            }
        }
    }
}

/// The bag's messages on the topics the replay feeds and compares, checked against this
/// build's layouts: a bag whose schema of one differs from this build's is refused with the
/// topic's name.
fn load(path: &std::path::Path, topics: &[&TopicInfo]) -> Result<Vec<BagMessage>, String> {
    let (out, truncated) =
        softjig_shared::bag::load(path, |topic| topics.iter().any(|t| t.name == topic))?;
    if let Some(why) = truncated {
        tracing::warn!(
            "{}: not finished ({why}); replaying what it holds",
            path.display()
        );
    }
    Ok(out)
}

/// configure → feed the services → compare → exit 0 (identical) or 1.
pub fn run(args: &CommonArgs, opts: &Options) -> Result<Shutdown, RuntimeError> {
    let inputs = play::inputs(&opts.only);
    let outputs = play::outputs(&opts.only);
    let rt = Runtime::configure(SERVICE, args)?;
    let mut ports = Ports {
        node: &rt.node,
        inputs: inputs.clone(),
        outputs: outputs.clone(),
        feeds: BTreeMap::new(),
        collects: Vec::new(),
        error: None,
    };
    visit_fixed(&mut ports);
    if let Some(e) = ports.error {
        return Err(e.into());
    }
    let Ports {
        mut feeds,
        collects,
        ..
    } = ports;
    if inputs.iter().any(|t| t.name == Clouds::INFO.name) {
        feeds.insert(
            Clouds::INFO.name,
            Box::new(CloudFeed(
                Pub::open_clouds(&rt.node)?,
                CloudHeader::wire_type(),
            )),
        );
    }
    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let _guards = collects
        .iter()
        .map(|c| waitset.attach_notification(c.listener()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(ipc::waitset_error)?;
    // Ready (the first beat) before the bag is read: a bag of every cloud is gigabytes.
    if let Some(how) = live.start()? {
        return Ok(how);
    }
    let topics: Vec<&TopicInfo> = inputs.iter().chain(&outputs).copied().collect();
    let bag = load(&opts.bag, &topics).map_err(RuntimeError::Service)?;
    let steps = play::schedule(&bag, &opts.only, opts.speed);
    rt.set_detail(&format!(
        "replaying {} messages of {} to {}",
        steps.len(),
        opts.bag.display(),
        opts.only
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(", ")
    ));

    let mut replayed: Vec<BagMessage> = Vec::new();
    let collect = |replayed: &mut Vec<BagMessage>| -> Result<(), IpcError> {
        let now = monotonic_ns();
        for c in &collects {
            c.take_all(now, replayed)?;
        }
        Ok(())
    };
    // Waits (beating, answering status) until `done` holds or `timeout` passes.
    let wait_until = |replayed: &mut Vec<BagMessage>,
                      timeout: Duration,
                      done: &dyn Fn(&[BagMessage]) -> bool|
     -> Result<bool, RuntimeError> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            collect(replayed)?;
            if done(replayed) {
                return Ok(true);
            }
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() || rt.stop_requested().is_some() {
                return Ok(false);
            }
            let mut failure = None;
            waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        if let Err(e) = live.handle(&id) {
                            failure = Some(e);
                        }
                        CallbackProgression::Continue
                    },
                    left.min(Duration::from_millis(500)),
                )
                .map_err(ipc::waitset_error)?;
            if let Some(e) = failure {
                return Err(e.into());
            }
        }
    };
    let start = monotonic_ns();
    let mut clouds_fed = 0u64;
    let mut skipped: Vec<(u64, String)> = Vec::new();
    for (due, step) in &steps {
        if let Some(how) = rt.stop_requested() {
            return Ok(how);
        }
        match step {
            Step::Publish(i) => {
                if *due > 0 {
                    sleep_until_ns(start + due);
                }
                let m = &bag[*i];
                match feeds.get(m.topic.as_str()) {
                    Some(feed) => feed.publish(&m.data)?,
                    None => tracing::warn!("no feed for {}", m.topic),
                }
                clouds_fed += u64::from(m.topic == Clouds::INFO.name);
                collect(&mut replayed)?;
            }
            Step::Unreplayable { request_id, why } => {
                tracing::warn!("request {request_id} not replayed: {why}");
                skipped.push((*request_id, why.clone()));
            }
            Step::Await { request_id, topics } => {
                if !wait_until(
                    &mut replayed,
                    opts.answer_timeout,
                    &answered(topics, *request_id),
                )? {
                    tracing::warn!(
                        "no answer to request {request_id} within {:?}",
                        opts.answer_timeout
                    );
                }
            }
        }
    }
    // At a finite speed the answers come as they come: wait for those the bag has.
    let expected = play::compare(&bag, &[], &opts.only).compared - skipped.len();
    let outputs_named = outputs.iter().map(|t| t.name).collect::<Vec<_>>();
    let counted = |r: &[BagMessage]| {
        r.iter()
            .filter(|m| {
                outputs_named.contains(&m.topic.as_str())
                    && play::u64_field(&m.topic, "request_id", &m.data).is_some()
            })
            .count()
            >= expected
    };
    wait_until(&mut replayed, opts.answer_timeout, &counted)?;
    let mut comparison = play::compare_skipping(&bag, &replayed, &opts.only, &skipped);
    comparison.elapsed_s = (monotonic_ns() - start) as f64 * 1e-9;
    comparison.clouds_fed = clouds_fed;
    if let Some(out) = &opts.bag_out {
        write_bag(out, &replayed, &outputs).map_err(RuntimeError::Service)?;
    }
    report(&comparison, opts)?;
    if comparison.identical() {
        Ok(Shutdown::Finished)
    } else {
        Err(RuntimeError::Service(format!(
            "the replay differs from the bag in {} of {} answers",
            comparison.differences.len(),
            comparison.compared
        )))
    }
}

/// Whether the answer to request `id` on one of `topics` has come.
fn answered(topics: &'static [&'static str], id: u64) -> impl Fn(&[BagMessage]) -> bool {
    move |r: &[BagMessage]| {
        r.iter().any(|m| {
            topics.contains(&m.topic.as_str())
                && play::u64_field(&m.topic, "request_id", &m.data) == Some(id)
        })
    }
}

/// Writes the replay's answers as a bag.
fn write_bag(
    path: &std::path::Path,
    messages: &[BagMessage],
    topics: &[&TopicInfo],
) -> Result<(), String> {
    let meta = BTreeMap::from([("replay_of".to_string(), String::new())]);
    let mut bag = BagWriter::create(path, &meta).map_err(|e| e.to_string())?;
    let mut channels = BTreeMap::new();
    for t in topics {
        if let Some(layout) = layout_of(t.name) {
            channels.insert(
                t.name,
                bag.add_topic(t, &layout).map_err(|e| e.to_string())?,
            );
        }
    }
    for m in messages {
        if let Some(&c) = channels.get(m.topic.as_str()) {
            bag.write(c, m.log_ns, m.publish_ns, &m.data);
        }
    }
    bag.finish().1.map_or(Ok(()), Err)
}

/// The comparison in the log, and as JSON where asked.
fn report(c: &Comparison, opts: &Options) -> Result<(), RuntimeError> {
    tracing::info!(
        "replay of {}: {} answers compared, {} identical, {} differences",
        opts.bag.display(),
        c.compared,
        c.identical,
        c.differences.len()
    );
    for d in &c.differences {
        tracing::warn!(
            "  {} request {}: {}",
            d.topic,
            d.request_id,
            d.fields.join("; ")
        );
    }
    if let Some(path) = &opts.report {
        let text = serde_json::to_string_pretty(c).unwrap_or_default();
        std::fs::write(path, text)
            .map_err(|e| RuntimeError::Service(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}
