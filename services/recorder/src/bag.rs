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
use std::io::BufWriter;
use std::path::{Path, PathBuf};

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
    /// Messages written.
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
    /// Clouds the camera numbered but the recorder never saw (gaps in `seq`).
    pub missed: u64,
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

/// An open bag.
pub struct BagWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: Vec<(u16, u32)>,
    /// Per channel, what was written and lost.
    pub stats: Vec<ChannelStats>,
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
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("softjig-recorder ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(CHUNK_BYTES))
            .create(BufWriter::new(file))
            .map_err(mc)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "softjig".into(),
                metadata: meta.clone(),
            })
            .map_err(mc)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            channels: Vec::new(),
            stats: Vec::new(),
            error: None,
            last_flush_ns: 0,
        })
    }

    /// Adds the channel of `topic`, whose messages have `layout`; returns its index.
    pub fn add_topic(&mut self, topic: &TopicInfo, layout: &WireType) -> Result<usize, BagError> {
        let mc = |source| BagError::Mcap {
            path: self.path.clone(),
            source,
        };
        let writer = self.writer.as_mut().ok_or_else(|| BagError::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the bag is closed"),
        })?;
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
    }

    /// The first write error, if the bag failed.
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn fail(&mut self, why: String) {
        tracing::error!(
            "bag {}: {why}; the bag ends here, the run goes on",
            self.path.display()
        );
        self.error.get_or_insert(why);
        // Its drop tries to write the summary once more, and ignores a failure.
        self.writer = None;
    }

    /// Writes the summary (statistics, indexes) and closes the file.
    pub fn finish(mut self) -> Result<Vec<ChannelStats>, String> {
        if let Some(mut w) = self.writer.take()
            && let Err(e) = w.finish()
        {
            self.error.get_or_insert(format!("finishing: {e}"));
        }
        match self.error {
            Some(e) => Err(format!("{}: {e}", self.path.display())),
            None => Ok(self.stats),
        }
    }
}
