//! The MCAP bag: one channel per topic, the topic's wire layout as its schema
//! ([`softjig_shared::wire`]), the samples' bytes as messages.
//!
//! Times: `log_time` is when the recorder took the sample, `publish_time` the message's own
//! `stamp_ns` where it has one (else the log time); both `CLOCK_MONOTONIC` ns, the clock of
//! every stamp on the wire. The wall-clock start is in the `softjig` metadata record.
//!
//! Crash safety: the current chunk is closed and the file flushed every [`FLUSH_PERIOD_NS`], so
//! a SIGKILL loses at most that much; [`crate::info`] reads such a file up to its last complete
//! chunk. A write error (disk full) closes the bag and is kept for the recorder's status; the
//! samples after it are counted as lost, never silently.

use mcap::records::MessageHeader;
use softjig_shared::topics::TopicInfo;
use softjig_shared::wire::{MESSAGE_ENCODING, SCHEMA_ENCODING, WireType};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// How often the open chunk is closed and the file flushed, ns: what a killed recorder loses.
pub const FLUSH_PERIOD_NS: u64 = 1_000_000_000;
/// A chunk is closed once it holds this many bytes (before compression).
const CHUNK_BYTES: u64 = 4 << 20;
/// The MCAP profile: no registered one fits raw `#[repr(C)]` messages.
pub const PROFILE: &str = "softjig";

/// What the recorder counted for one topic.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ChannelStats {
    /// The iceoryx2 service name.
    pub topic: String,
    /// Messages written (for a failed bag: those in chunks that reached the disk).
    pub messages: u64,
    /// Bytes of message data written (before compression).
    pub bytes: u64,
    /// Samples the recorder took but did not write: its queue was full, or the bag had failed.
    pub dropped: u64,
    /// Samples the policy left out on purpose (clouds).
    pub skipped: u64,
    /// Drains that found the subscriber's buffer full: samples may have been overwritten
    /// before the recorder took them (the topic drops its oldest on overflow).
    pub full_buffers: u64,
    /// Samples their publisher numbered but the recorder never saw (gaps in `seq`, per
    /// publisher: setpoints, heartbeats, clouds); the bag lacks them.
    pub missed: u64,
}

/// The name of the metadata record a finished bag ends with: per topic, a JSON [`Losses`].
pub const LOSSES: &str = "softjig_losses";

/// What a topic's recording lacks, or left out on purpose, as the recorder counted it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Losses {
    /// See [`ChannelStats::dropped`].
    pub dropped: u64,
    /// See [`ChannelStats::missed`].
    pub missed: u64,
    /// See [`ChannelStats::full_buffers`].
    pub full_buffers: u64,
    /// See [`ChannelStats::skipped`].
    pub skipped: u64,
}

impl Losses {
    /// A channel's counts.
    pub fn of(s: &ChannelStats) -> Self {
        Self {
            dropped: s.dropped,
            missed: s.missed,
            full_buffers: s.full_buffers,
            skipped: s.skipped,
        }
    }

    /// Samples the bag lacks that the run had (skipped ones were left out on purpose).
    pub fn lost(&self) -> u64 {
        self.dropped + self.missed
    }

    fn to_json(self) -> String {
        serde_json::to_string(&self).unwrap_or_default()
    }
}

/// Why a bag could not be opened or written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file.
    #[error("{path}: {source}")]
    Io {
        /// The bag.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The MCAP writer.
    #[error("{path}: {source}")]
    Mcap {
        /// The bag.
        path: PathBuf,
        /// What failed.
        source: mcap::McapError,
    },
}

/// The bag's file as the MCAP writer sees it: after the first I/O error (a full disk, a
/// vanished file system) it takes every byte and every seek and discards them, and the error
/// is kept for the bag. Why: mcap 0.25 leaves its writer empty when a chunk's write fails,
/// and then panics at its next call or its drop (found with a full disk,
/// `info::tests::a_disk_full_mid_run_…`). Before an error its positions are the file's.
struct Disk {
    file: BufWriter<File>,
    /// The position the writer believes in, and the farthest it wrote, bytes.
    pos: u64,
    end: u64,
    error: Arc<OnceLock<String>>,
}

impl Disk {
    fn failed(&self) -> bool {
        self.error.get().is_some()
    }

    fn keep<T>(&self, r: std::io::Result<T>) {
        if let Err(e) = r {
            let _ = self.error.set(e.to_string());
        }
    }
}

impl Write for Disk {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if !self.failed() {
            let r = self.file.write_all(buf);
            self.keep(r);
        }
        self.pos += buf.len() as u64;
        self.end = self.end.max(self.pos);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if !self.failed() {
            let r = self.file.flush();
            self.keep(r);
        }
        Ok(())
    }
}

impl Seek for Disk {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(n) => Some(n),
            SeekFrom::Current(k) => self.pos.checked_add_signed(k),
            SeekFrom::End(k) => self.end.checked_add_signed(k),
        };
        let Some(target) = target else {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "a seek before the start of the bag",
            ));
        };
        if !self.failed() && target != self.pos {
            let r = self.file.seek(SeekFrom::Start(target));
            self.keep(r);
        }
        self.pos = target;
        Ok(target)
    }
}

/// An open bag.
pub struct BagWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<Disk>>,
    /// The file's first I/O error ([`Disk`]).
    disk_error: Arc<OnceLock<String>>,
    channels: Vec<(u16, u32)>,
    /// Per channel, what was written and lost.
    pub stats: Vec<ChannelStats>,
    /// Per channel, the messages and bytes written at the last flush that reached the disk:
    /// what a failed bag holds (the rest of its counts move to `dropped`).
    flushed: Vec<(u64, u64)>,
    error: Option<String>,
    last_flush_ns: u64,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("error", &self.error)
            .finish_non_exhaustive()
    }
}

impl BagWriter {
    /// Creates `path` (its folder too), and writes the `softjig` metadata record `meta`.
    pub fn create(path: &Path, meta: &BTreeMap<String, String>) -> Result<Self, BagError> {
        let io = |source| BagError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mc = |source| BagError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = File::create(path).map_err(io)?;
        let disk_error = Arc::new(OnceLock::new());
        let disk = Disk {
            file: BufWriter::new(file),
            pos: 0,
            end: 0,
            error: disk_error.clone(),
        };
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("softjig-recorder ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(CHUNK_BYTES))
            .create(disk)
            .map_err(mc)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "softjig".into(),
                metadata: meta.clone(),
            })
            .map_err(mc)?;
        let mut bag = Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            disk_error,
            channels: Vec::new(),
            stats: Vec::new(),
            flushed: Vec::new(),
            error: None,
            last_flush_ns: 0,
        };
        // A bag that exists reads as MCAP from the start. A disk already full fails it here,
        // as it would fail later: the recorder goes on without it and says why.
        bag.flush(0);
        Ok(bag)
    }

    /// Adds the channel of `topic`, whose messages have `layout`; returns its index.
    pub fn add_topic(&mut self, topic: &TopicInfo, layout: &WireType) -> Result<usize, BagError> {
        let mc = |source| BagError::Mcap {
            path: self.path.clone(),
            source,
        };
        let Some(writer) = self.writer.as_mut() else {
            // A failed bag still counts what it is handed for the channel, as dropped.
            self.channels.push((0, 0));
            self.flushed.push((0, 0));
            self.stats.push(ChannelStats {
                topic: topic.name.to_string(),
                ..ChannelStats::default()
            });
            return Ok(self.channels.len() - 1);
        };
        let schema = writer
            .add_schema(
                topic.payload,
                SCHEMA_ENCODING,
                layout.schema_json().as_bytes(),
            )
            .map_err(mc)?;
        let meta = BTreeMap::from([
            ("payload".to_string(), topic.payload.to_string()),
            ("header".to_string(), topic.header.to_string()),
            (
                "producers".to_string(),
                topic
                    .producers
                    .iter()
                    .map(|s| s.name())
                    .collect::<Vec<_>>()
                    .join(","),
            ),
        ]);
        let id = writer
            .add_channel(schema, topic.name, MESSAGE_ENCODING, &meta)
            .map_err(mc)?;
        self.channels.push((id, 0));
        self.flushed.push((0, 0));
        self.stats.push(ChannelStats {
            topic: topic.name.to_string(),
            ..ChannelStats::default()
        });
        Ok(self.channels.len() - 1)
    }

    /// Writes one message on channel `index`; a failed bag counts it as dropped.
    pub fn write(&mut self, index: usize, log_time_ns: u64, publish_time_ns: u64, data: &[u8]) {
        let (id, seq) = &mut self.channels[index];
        let stats = &mut self.stats[index];
        let Some(writer) = self.writer.as_mut() else {
            stats.dropped += 1;
            return;
        };
        *seq = seq.wrapping_add(1);
        let header = MessageHeader {
            channel_id: *id,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        let written = writer.write_to_known_channel(&header, data);
        match written {
            Ok(()) => {
                stats.messages += 1;
                stats.bytes += data.len() as u64;
            }
            Err(e) => {
                stats.dropped += 1;
                let why = format!("writing {}: {e}", stats.topic);
                self.fail(why);
            }
        }
        self.check_disk(Some(index));
        if log_time_ns >= self.last_flush_ns + FLUSH_PERIOD_NS {
            self.flush(log_time_ns);
        }
    }

    /// Closes the open chunk and flushes the file (also called every [`FLUSH_PERIOD_NS`]).
    pub fn flush(&mut self, now_ns: u64) {
        self.last_flush_ns = now_ns;
        if let Some(w) = self.writer.as_mut()
            && let Err(e) = w.flush()
        {
            self.fail(format!("flushing: {e}"));
        }
        self.check_disk(None);
        if self.writer.is_some() {
            for (f, s) in self.flushed.iter_mut().zip(&self.stats) {
                *f = (s.messages, s.bytes);
            }
        }
    }

    /// The first write error, if the bag failed.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Fails the bag once its file has had an I/O error ([`Disk`]), which the MCAP writer
    /// never sees: while writing a message on channel `writing`, or (`None`) flushing.
    fn check_disk(&mut self, writing: Option<usize>) {
        let Some(e) = self.disk_error.get().filter(|_| self.writer.is_some()) else {
            return;
        };
        let why = match writing {
            Some(i) => format!("writing {}: {e}", self.stats[i].topic),
            None => format!("flushing: {e}"),
        };
        self.fail(why);
    }

    fn fail(&mut self, why: String) {
        tracing::error!(
            "bag {}: {why}; the bag ends here, the run goes on",
            self.path.display()
        );
        if self.error.is_none() {
            self.unflushed_to_dropped();
        }
        self.error.get_or_insert(why);
        // Its drop writes the summary into the discarding [`Disk`].
        self.writer = None;
    }

    /// A failed bag holds only what its last good flush wrote: the messages since then count
    /// as dropped, not written.
    fn unflushed_to_dropped(&mut self) {
        for (s, &(messages, bytes)) in self.stats.iter_mut().zip(&self.flushed) {
            s.dropped += s.messages - messages;
            (s.messages, s.bytes) = (messages, bytes);
        }
    }

    /// Writes the summary (statistics, indexes) and closes the file: what was written and
    /// lost per channel, and the first error (the file's path and what failed) if the bag
    /// failed.
    pub fn finish(mut self) -> (Vec<ChannelStats>, Option<String>) {
        if let Some(mut w) = self.writer.take() {
            // What the bag lacks goes into the bag: a reader with only the file sees it.
            let losses = mcap::records::Metadata {
                name: LOSSES.into(),
                metadata: self
                    .stats
                    .iter()
                    .map(|s| (s.topic.clone(), Losses::of(s).to_json()))
                    .collect(),
            };
            let finished = w
                .write_metadata(&losses)
                .and_then(|()| w.finish())
                .err()
                .map(|e| format!("finishing: {e}"));
            // The summary sits in the buffer: only this flush writes it (a dropped buffer
            // would flush it too, and say nothing of a failure).
            let mut disk = w.into_inner();
            let _ = disk.flush();
            let disk = self.disk_error.get().map(|e| format!("finishing: {e}"));
            if let Some(why) = finished.or(disk)
                && self.error.is_none()
            {
                self.unflushed_to_dropped();
                self.error = Some(why);
            }
        }
        let error = (self.error.take()).map(|e| format!("{}: {e}", self.path.display()));
        (std::mem::take(&mut self.stats), error)
    }
}
