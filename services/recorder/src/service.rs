//! The recorder process: every topic of the table, subscribed with its own buffers, into a bag.
//!
//! The main thread only takes samples and copies their bytes (padding zeroed); a writer thread
//! compresses and writes them. Between the two is a queue bounded in bytes ([`QUEUE_BYTES`]): when
//! the disk or the compressor falls behind, samples are dropped and counted, and no publisher
//! ever waits for the recorder longer than the recorder takes to copy a sample out.

use crate::bag::{BagWriter, ChannelStats};
use crate::clouds::{CloudFilter, CloudPolicy};
use crate::gaps::Gaps;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use softjig_shared::ipc::{self, Ipc, IpcError, Sub};
use softjig_shared::msg::{CloudPoint, ServiceId};
use softjig_shared::service::{CommonArgs, Runtime, RuntimeError, Shutdown};
use softjig_shared::time::monotonic_ns;
use softjig_shared::topics::{
    CavityGrades, Clouds, FixedTopicVisitor, GradeRequests, PlacementGrades, Sightings, TOPICS,
    Topic, visit_fixed,
};
use softjig_shared::wire::{self, Encoder, WireLayout};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, mpsc};

/// This process.
pub const SERVICE: ServiceId = ServiceId::Recorder;
/// How often the stream topics are taken: within the smallest of their buffers (16 samples of
/// the 1 kHz setpoints).
pub const STREAM_TICK: std::time::Duration = std::time::Duration::from_millis(5);
/// The most bytes waiting for the writer thread (about 13 full clouds).
pub const QUEUE_BYTES: usize = 64 << 20;
/// After SIGTERM, how long the writer keeps writing what is queued before it counts the rest
/// as dropped and finishes the file: well inside the launcher's stop timeout, so that a
/// recorder behind on a loaded host still finishes its bag instead of being killed.
pub const SHUTDOWN_BUDGET_NS: u64 = 2_000_000_000;

/// What to record, and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The bag's path.
    pub bag: PathBuf,
    /// Which clouds.
    pub clouds: CloudPolicy,
    /// Where to write the closing figures as JSON (the benchmark reads them).
    pub stats: Option<PathBuf>,
}

/// The recorder's closing figures (`--stats FILE`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Stats {
    /// From the recorder's start to its bag's finish, s.
    pub wall_s: f64,
    /// CPU time the recorder used (all threads, user + system), s.
    pub cpu_s: f64,
    /// `cpu_s / wall_s`, per cent of one core.
    pub cpu_percent: f64,
    /// Messages written.
    pub messages: u64,
    /// Samples dropped (queue full, or the bag failed).
    pub dropped: u64,
    /// Samples their publishers numbered that the recorder never saw (gaps in `seq`).
    pub missed: u64,
    /// Bytes of message data written, before compression.
    pub bytes_raw: u64,
    /// The bag's size on disk, bytes.
    pub file_bytes: u64,
    /// `file_bytes / wall_s`.
    pub file_bytes_per_s: f64,
    /// Per topic.
    pub topics: Vec<ChannelStats>,
    /// Why the bag ended early (a write error: the disk full, the file system gone); None
    /// for a bag written whole. The file then reads up to its last complete chunk.
    pub error: Option<String>,
}

/// This process's CPU time (user + system, every thread), s.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { core::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid, writable rusage.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// Counters the main thread keeps per channel and the writer thread merges into the bag's.
#[derive(Debug, Default)]
struct Counters {
    dropped: AtomicU64,
    skipped: AtomicU64,
    full_buffers: AtomicU64,
    missed: AtomicU64,
}

/// One sample on its way to the writer thread.
struct Item {
    channel: usize,
    log_ns: u64,
    publish_ns: u64,
    data: Vec<u8>,
}

/// What the main thread shares with the writer thread.
struct Queue {
    tx: mpsc::Sender<Item>,
    queued: Arc<AtomicUsize>,
    counters: Arc<Vec<Counters>>,
}

impl Queue {
    /// Hands `data` to the writer, or drops it (counted) when the queue is full. Only clouds
    /// (`bulky`) count against [`QUEUE_BYTES`]: a writer behind on 4.9 MB frames must not cost
    /// the small messages (a few hundred bytes each, bounded by the topics' rates).
    fn push(&self, channel: usize, log_ns: u64, publish_ns: u64, data: Vec<u8>, bulky: bool) {
        let len = data.len();
        if bulky && self.queued.load(Ordering::Relaxed) + len > QUEUE_BYTES {
            self.counters[channel]
                .dropped
                .fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.queued.fetch_add(len, Ordering::Relaxed);
        let item = Item {
            channel,
            log_ns,
            publish_ns,
            data,
        };
        if self.tx.send(item).is_err() {
            self.counters[channel]
                .dropped
                .fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// What one drain pass shares between the topics: grade requests open a window for clouds.
struct Pass<'a> {
    queue: &'a Queue,
    filter: &'a mut CloudFilter,
    now_ns: u64,
}

/// A subscribed topic.
trait Recorded {
    fn topic(&self) -> &'static str;
    fn listener(&self) -> &Listener<Ipc>;
    /// Takes every pending sample.
    fn drain(&self, pass: &mut Pass<'_>) -> Result<(), IpcError>;
}

/// A fixed-size topic.
struct Fixed<T: Topic> {
    sub: Sub<T>,
    channel: usize,
    encoder: Encoder,
    stamp: Option<usize>,
    request_id: Option<usize>,
    /// The offset of the payload's `seq`, for the topics that number their samples.
    seq: Option<usize>,
    gaps: std::cell::RefCell<Gaps>,
    buffer: usize,
}

/// The little-endian `u64` at `offset` of a message's bytes (a layout's `u64_field`).
pub fn u64_at(data: &[u8], offset: Option<usize>) -> Option<u64> {
    let o = offset?;
    Some(u64::from_le_bytes(data.get(o..o + 8)?.try_into().ok()?))
}

impl<T: Topic> Recorded for Fixed<T>
where
    T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
{
    fn topic(&self) -> &'static str {
        T::INFO.name
    }

    fn listener(&self) -> &Listener<Ipc> {
        self.sub.listener()
    }

    fn drain(&self, pass: &mut Pass<'_>) -> Result<(), IpcError> {
        self.sub.clear_events();
        let mut taken = 0;
        while let Some((value, origin)) = self.sub.take_with_origin()? {
            taken += 1;
            let mut data = Vec::with_capacity(core::mem::size_of::<T::Payload>());
            self.encoder.encode_into(&value, &mut data);
            if let Some(seq) = u64_at(&data, self.seq) {
                let skipped = self.gaps.borrow_mut().seen(origin, seq);
                if skipped > 0 {
                    pass.queue.counters[self.channel]
                        .missed
                        .fetch_add(skipped, Ordering::Relaxed);
                }
            }
            let name = T::INFO.name;
            if let Some(id) = u64_at(&data, self.request_id) {
                if name == GradeRequests::INFO.name {
                    pass.filter
                        .requested(id, u64_at(&data, self.stamp).unwrap_or(0));
                } else if [
                    CavityGrades::INFO.name,
                    PlacementGrades::INFO.name,
                    Sightings::INFO.name,
                ]
                .contains(&name)
                {
                    pass.filter.answered(id);
                }
            }
            let publish = u64_at(&data, self.stamp).unwrap_or(pass.now_ns);
            pass.queue
                .push(self.channel, pass.now_ns, publish, data, false);
        }
        if taken >= self.buffer {
            pass.queue.counters[self.channel]
                .full_buffers
                .fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    }
}

/// The cloud topic.
struct CloudTopic {
    sub: Sub<Clouds>,
    channel: usize,
    header: Encoder,
    points: Encoder,
    /// The last cloud `seq` per camera (a cell: drains take `&self`, the waitset holds the
    /// listeners).
    gaps: std::cell::RefCell<Gaps>,
}

impl Recorded for CloudTopic {
    fn topic(&self) -> &'static str {
        Clouds::INFO.name
    }

    fn listener(&self) -> &Listener<Ipc> {
        self.sub.listener()
    }

    fn drain(&self, pass: &mut Pass<'_>) -> Result<(), IpcError> {
        self.sub.clear_events();
        let counters = &pass.queue.counters[self.channel];
        while let Some(sample) = self.sub.take_cloud()? {
            let header = *sample.user_header();
            let skipped = self
                .gaps
                .borrow_mut()
                .seen(sample.origin().value(), header.seq);
            if skipped > 0 {
                counters.missed.fetch_add(skipped, Ordering::Relaxed);
            }
            if !pass.filter.keep(pass.now_ns, header.stamp_ns) {
                counters.skipped.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            let points: &[CloudPoint] = sample.payload();
            let mut data = Vec::with_capacity(
                core::mem::size_of_val(&header) + core::mem::size_of_val(points),
            );
            self.header.encode_into(&header, &mut data);
            self.points.encode_slice_into(points, &mut data);
            drop(sample);
            pass.queue
                .push(self.channel, pass.now_ns, header.stamp_ns, data, true);
        }
        Ok(())
    }
}

/// Opens a subscriber for every fixed-size topic and registers its channel.
struct Opener<'a> {
    node: &'a iceoryx2::node::Node<Ipc>,
    bag: &'a mut BagWriter,
    out: Vec<Box<dyn Recorded>>,
    error: Option<RuntimeError>,
}

impl FixedTopicVisitor for Opener<'_> {
    fn visit<T: Topic>(&mut self)
    where
        T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
    {
        if self.error.is_some() {
            return;
        }
        let layout = T::Payload::wire_type();
        let opened = Sub::<T>::open_recording(self.node)
            .map_err(RuntimeError::from)
            .and_then(|sub| {
                let channel = self
                    .bag
                    .add_topic(&T::INFO, &layout)
                    .map_err(|e| RuntimeError::Service(e.to_string()))?;
                Ok(Fixed::<T> {
                    sub,
                    channel,
                    encoder: Encoder::of::<T::Payload>(),
                    stamp: layout.u64_field("stamp_ns"),
                    request_id: layout.u64_field("request_id"),
                    seq: layout.u64_field("seq"),
                    gaps: std::cell::RefCell::new(Gaps::new(T::INFO.qos.max_publishers)),
                    buffer: T::INFO.qos.max_buffer(),
                })
            });
        match opened {
            Ok(f) => self.out.push(Box::new(f)),
            Err(e) => self.error = Some(e),
        }
    }
}

/// The metadata record of a bag.
fn metadata(rt: &Runtime, opts: &Options) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("instance".into(), rt.instance.clone()),
        ("topology".into(), rt.topology.name.clone()),
        (
            "started_unix_s".into(),
            softjig_shared::time::unix_secs().to_string(),
        ),
        ("started_monotonic_ns".into(), monotonic_ns().to_string()),
        ("clouds".into(), opts.clouds.to_string()),
        ("softjig_version".into(), env!("CARGO_PKG_VERSION").into()),
        (
            "times".into(),
            "log_time: when the recorder took the sample; publish_time: the message's stamp_ns \
             (else the log time); both CLOCK_MONOTONIC ns"
                .into(),
        ),
    ])
}

/// configure → record until SIGINT/SIGTERM → finish the bag.
pub fn run(args: &CommonArgs, opts: &Options) -> Result<Shutdown, RuntimeError> {
    let started = std::time::Instant::now();
    let rt = Runtime::configure(SERVICE, args)?;
    let mut bag = BagWriter::create(&opts.bag, &metadata(&rt, opts))
        .map_err(|e| RuntimeError::Service(format!("cannot open the bag: {e}")))?;
    let mut opener = Opener {
        node: &rt.node,
        bag: &mut bag,
        out: Vec::new(),
        error: None,
    };
    visit_fixed(&mut opener);
    let Opener { mut out, error, .. } = opener;
    if let Some(e) = error {
        return Err(e);
    }
    // The cloud topic last: a grade request taken in the same pass opens the window first.
    let cloud_channel = bag
        .add_topic(&Clouds::INFO, &wire::cloud_layout())
        .map_err(|e| RuntimeError::Service(e.to_string()))?;
    out.push(Box::new(CloudTopic {
        sub: Sub::<Clouds>::open_recording(&rt.node)?,
        channel: cloud_channel,
        header: Encoder::of::<softjig_shared::msg::CloudHeader>(),
        points: Encoder::of::<CloudPoint>(),
        gaps: std::cell::RefCell::new(Gaps::new(Clouds::INFO.qos.max_publishers)),
    }));
    debug_assert_eq!(out.len(), TOPICS.len());

    let counters: Arc<Vec<Counters>> =
        Arc::new((0..out.len()).map(|_| Counters::default()).collect());
    let queued = Arc::new(AtomicUsize::new(0));
    let status = Arc::new(Mutex::new(String::new()));
    let stopped_at = Arc::new(AtomicU64::new(0));
    let (tx, rx) = mpsc::channel::<Item>();
    let writer = {
        let (counters, queued, status, stopped_at) = (
            counters.clone(),
            queued.clone(),
            status.clone(),
            stopped_at.clone(),
        );
        std::thread::Builder::new()
            .name("bag-writer".into())
            .spawn(move || write_loop(bag, &rx, &counters, &queued, &status, &stopped_at))
            .map_err(|e| RuntimeError::Service(format!("writer thread: {e}")))?
    };
    let queue = Queue {
        tx,
        queued,
        counters,
    };
    rt.set_detail(&format!("recording {} topics", out.len()));

    let waitset = WaitSetBuilder::new()
        .create::<Ipc>()
        .map_err(ipc::waitset_error)?;
    let live = rt.attach(&waitset)?;
    let index_of = |name: &str| out.iter().position(|r| r.topic() == name).unwrap_or(0);
    let (cloud_index, requests_index) = (
        index_of(Clouds::INFO.name),
        index_of(GradeRequests::INFO.name),
    );
    // The streams (state topics that drop their oldest, with room for a tick of samples) are
    // taken every STREAM_TICK instead of on each sample: the 1 kHz setpoints alone woke the
    // recorder 1000 times a second. Commands, grades, plans and clouds wake it as they come.
    let streamed: Vec<bool> = out
        .iter()
        .map(|r| {
            TOPICS
                .iter()
                .any(|t| t.name == r.topic() && t.qos.is_stream())
        })
        .collect();
    let guards = out
        .iter()
        .zip(&streamed)
        .filter(|(_, s)| !**s)
        .map(|(r, _)| {
            waitset
                .attach_notification(r.listener())
                .map(|g| (r.topic(), g))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(ipc::waitset_error)?;
    let tick = waitset
        .attach_interval(STREAM_TICK)
        .map_err(ipc::waitset_error)?;
    let mut filter = CloudFilter::new(opts.clouds);
    let result = match live.start()? {
        Some(how) => Ok(how),
        None => ipc::process(&waitset, |id| {
            live.handle(&id)?;
            if live.is_beat(&id) {
                if let Ok(s) = status.lock() {
                    rt.set_detail(&s);
                }
                return Ok::<_, RuntimeError>(true);
            }
            let mut pass = Pass {
                queue: &queue,
                filter: &mut filter,
                now_ns: monotonic_ns(),
            };
            // Only the topic that woke us (a drain per topic per wake-up cost a quarter of a
            // core at the setpoints' 1 kHz); a cloud takes the pending grade requests first,
            // so that the request opens its window before the frame is judged.
            if id.has_event_from(&tick) {
                for (r, _) in out.iter().zip(&streamed).filter(|(_, s)| **s) {
                    r.drain(&mut pass)?;
                }
            } else if let Some((topic, _)) = guards.iter().find(|(_, g)| id.has_event_from(g)) {
                let i = index_of(topic);
                if i == cloud_index {
                    out[requests_index].drain(&mut pass)?;
                }
                out[i].drain(&mut pass)?;
            }
            Ok(true)
        })
        .map(Shutdown::from),
    };
    // What arrived before the stop is still recorded: a last pass over every topic.
    let mut pass = Pass {
        queue: &queue,
        filter: &mut filter,
        now_ns: monotonic_ns(),
    };
    for r in &out {
        if let Err(e) = r.drain(&mut pass) {
            tracing::warn!("the last pass: {e}");
        }
    }
    drop(tick);
    drop(guards);
    stopped_at.store(monotonic_ns(), Ordering::Relaxed);
    drop(queue);
    let finished = writer
        .join()
        .map_err(|_| RuntimeError::Service("the writer thread panicked".into()))?;
    // A failed bag still has its figures: how much was written before the error, and how
    // much was dropped after it.
    let (topics, error) = finished;
    match &error {
        None => report(&opts.bag, &topics),
        Some(e) => tracing::error!("the bag is short: {e}"),
    }
    if let Some(path) = &opts.stats {
        let wall_s = started.elapsed().as_secs_f64();
        let cpu_s = cpu_seconds();
        let file_bytes = std::fs::metadata(&opts.bag).map(|m| m.len()).unwrap_or(0);
        let stats = Stats {
            wall_s,
            cpu_s,
            cpu_percent: 100.0 * cpu_s / wall_s,
            messages: topics.iter().map(|t| t.messages).sum(),
            dropped: topics.iter().map(|t| t.dropped).sum(),
            missed: topics.iter().map(|t| t.missed).sum(),
            bytes_raw: topics.iter().map(|t| t.bytes).sum(),
            file_bytes,
            file_bytes_per_s: file_bytes as f64 / wall_s,
            topics,
            error,
        };
        let text = serde_json::to_string_pretty(&stats).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text) {
            tracing::error!("{}: {e}", path.display());
        }
    }
    result
}

/// The writer thread: writes what comes, then merges the counters and finishes the bag. Its
/// figures per topic, and the bag's error if it failed.
fn write_loop(
    mut bag: BagWriter,
    rx: &mpsc::Receiver<Item>,
    counters: &[Counters],
    queued: &AtomicUsize,
    status: &Mutex<String>,
    stopped_at: &AtomicU64,
) -> (Vec<ChannelStats>, Option<String>) {
    let mut last_status = 0u64;
    for item in rx {
        let stop = stopped_at.load(Ordering::Relaxed);
        if stop != 0 && monotonic_ns() > stop + SHUTDOWN_BUDGET_NS {
            counters[item.channel]
                .dropped
                .fetch_add(1, Ordering::Relaxed);
            continue;
        }
        bag.write(item.channel, item.log_ns, item.publish_ns, &item.data);
        queued.fetch_sub(item.data.len(), Ordering::Relaxed);
        if item.log_ns >= last_status + 1_000_000_000 {
            last_status = item.log_ns;
            let written: u64 = bag.stats.iter().map(|s| s.messages).sum();
            let total = |f: fn(&Counters) -> &AtomicU64| -> u64 {
                counters.iter().map(|c| f(c).load(Ordering::Relaxed)).sum()
            };
            let (dropped, missed) = (total(|c| &c.dropped), total(|c| &c.missed));
            if let Ok(mut s) = status.lock() {
                *s = match bag.error() {
                    Some(e) => format!("bag failed ({e}): the run goes on unrecorded"),
                    None => format!(
                        "recording to {}: {written} messages, {dropped} dropped, {missed} missed",
                        bag.path().display()
                    ),
                };
            }
        }
    }
    bag.flush(monotonic_ns());
    for (s, c) in bag.stats.iter_mut().zip(counters) {
        s.dropped += c.dropped.load(Ordering::Relaxed);
        s.skipped += c.skipped.load(Ordering::Relaxed);
        s.full_buffers += c.full_buffers.load(Ordering::Relaxed);
        s.missed += c.missed.load(Ordering::Relaxed);
    }
    bag.finish()
}

/// The closing summary in the recorder's log, one line per topic that saw anything.
fn report(path: &std::path::Path, stats: &[ChannelStats]) {
    let total: u64 = stats.iter().map(|s| s.messages).sum();
    let dropped: u64 = stats.iter().map(|s| s.dropped).sum();
    let missed: u64 = stats.iter().map(|s| s.missed).sum();
    let line = format!(
        "bag {} closed: {total} messages, {dropped} dropped, {missed} missed",
        path.display()
    );
    // A bag that lacks samples says so where a reader of the run's logs looks first.
    if dropped + missed > 0 {
        tracing::warn!("{line}");
    } else {
        tracing::info!("{line}");
    }
    for s in stats
        .iter()
        .filter(|s| s.messages + s.dropped + s.skipped + s.missed > 0)
    {
        tracing::info!(
            "  {}: {} messages, {} bytes, {} dropped, {} skipped by policy, {} full buffers, {} missed",
            s.topic,
            s.messages,
            s.bytes,
            s.dropped,
            s.skipped,
            s.full_buffers,
            s.missed
        );
    }
}

pub use softjig_shared::bag::layout_of;
